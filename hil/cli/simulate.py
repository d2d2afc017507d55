"""``hil simulate``: the closed loop without a bus, at the paper's control period, exact state
feedback. Prints a table (or ``--json``), optionally a PNG (``--plot``); ``--compare`` runs every
controller available for the robot and sets the papers' figures alongside.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

from hil.cli.common import (
    ArgumentParser,
    UsageError,
    add_debug_flag,
    bounded_float,
    bounded_int,
    duration,
    output_file,
    run,
)
from hil.control import PairingError, available_controllers, load_controller
from hil.control.registry import PAPER_CONTROLLERS
from hil.run.record import summarise
from hil.run.start import StartError, TrajectoryError, check_reachable, check_start, start_state
from hil.service.commands import MAX_DURATION_S
from hil.sim.paper_figures import PAPER
from hil.sim.simulate import SimulationError, simulate
from hil.trajectories import OPERATIONAL, load_trajectory
from hil_common.robots import load_robot

#: Control periods ``--period`` accepts [s]: 100 µs (10 kHz, a rig file's shortest) to 100 ms.
PERIOD_RANGE_S = (1e-4, 0.1)
#: Most RK4 substeps per period ``--substeps`` accepts.
MAX_SUBSTEPS = 100
#: Most control periods one run may have (10 minutes at 1 kHz: every cycle's record is kept).
MAX_CYCLES = 600_000
#: What ``--plot`` may write (matplotlib picks the format from the suffix).
PLOT_SUFFIXES = (".png", ".pdf", ".svg")


def build_parser() -> argparse.ArgumentParser:
    """Arguments of ``hil simulate``."""
    parser = ArgumentParser(prog="hil simulate", description=__doc__)
    parser.add_argument("--robot", default="scara", help="robot name or file (default: scara)")
    parser.add_argument("--controller", help="controller name or file (default: the paper's proposed law)")
    parser.add_argument(
        "--compare",
        action="store_true",
        help="run every controller available for the robot (and --controller's, if given, after them)",
    )
    parser.add_argument("--trajectory", help="trajectory name or file (default: the robot's paper task)")
    parser.add_argument(
        "--duration",
        type=duration(),
        metavar="S",
        help=f"run length [s], in (0, {MAX_DURATION_S:g}] (default: the robot's)",
    )
    parser.add_argument(
        "--period",
        type=bounded_float(*PERIOD_RANGE_S, "s"),
        metavar="S",
        help=f"control period [s], in [{PERIOD_RANGE_S[0]:g}, {PERIOD_RANGE_S[1]:g}] (default: the paper's)",
    )
    parser.add_argument(
        "--substeps",
        type=bounded_int(1, MAX_SUBSTEPS),
        metavar="N",
        help=f"RK4 substeps per period, 1..{MAX_SUBSTEPS} (default: the robot's)",
    )
    parser.add_argument(
        "--start",
        help="on-trajectory | hanging | Q1,Q2 [rad], at rest (default: the robot's)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    parser.add_argument(
        "--plot",
        metavar="PNG|DIR",
        type=output_file(*PLOT_SUFFIXES, directory_ok=True),
        help="write a figure (path, errors, torques): a file ending in .png, .pdf or .svg in an "
        "existing directory, or a directory (simulate-ROBOT-CONTROLLER.png in it)",
    )
    add_debug_flag(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``hil simulate``; returns the exit status."""
    args = build_parser().parse_args(argv)
    return run(_simulate, args, "hil simulate", (PairingError, TrajectoryError, StartError))


def _simulate(args: argparse.Namespace) -> int:
    robot = load_robot(args.robot)
    trajectory = load_trajectory(args.trajectory or robot.trajectory, args.duration)
    duration = trajectory.duration_s
    period = robot.control_period_s if args.period is None else args.period
    substeps = robot.integrator_substeps if args.substeps is None else args.substeps
    if not (period > 0 and duration > 0 and substeps >= 1):
        raise UsageError("--period and --duration must be positive and --substeps at least 1")
    if duration < period:
        raise UsageError(f"--duration {duration} s is shorter than one control period ({period} s)")
    if duration / period > MAX_CYCLES:
        raise UsageError(
            f"--duration {duration:g} s at --period {period:g} s is {duration / period:.0f} cycles; "
            f"at most {MAX_CYCLES} (10 minutes at 1 kHz)"
        )
    start = args.start or robot.start
    if args.compare:
        names = available_controllers(robot.name)
        if args.controller and args.controller not in names:  # e.g. a user law next to the papers'
            names.append(args.controller)
    else:
        names = [args.controller or PAPER_CONTROLLERS.get(robot.name, ("pd",))[-1]]
    controllers = [load_controller(name, robot) for name in names]
    maps = [fuzzy_map for controller in controllers for fuzzy_map in controller.maps]
    check_reachable(robot.arm, trajectory, robot.min_abs_sin_q2, duration, maps)
    q0, dq0 = start_state(robot.arm, trajectory, start)
    check_start(robot.arm, trajectory, q0, robot.min_abs_sin_q2)
    qualities = map_qualities(robot, maps)

    results, runs = [], []
    for controller in controllers:
        begun = time.perf_counter()
        try:
            series = simulate(robot, controller, trajectory, q0, dq0, duration, period, substeps)
        except SimulationError as error:  # a user law that raised is one too, with its cycle
            print(f"hil simulate: {controller.name}: {error}", file=sys.stderr)
            return 1
        result = summarise(robot, controller, series, period)
        result.update(
            trajectory=trajectory.name,
            start=start,
            integrator_substeps=substeps,
            coulomb_friction_nm=list(robot.arm.coefficients.coulomb_friction_nm),
            map_psi_max={m.matrix: qualities[m.source].psi_max for m in controller.maps} or None,
            wall_s=time.perf_counter() - begun,
        )
        results.append(result)
        runs.append((controller.name, series))

    figure = None
    if args.plot:
        from hil.sim.plot import plot_runs

        title = f"{robot.description}: {', '.join(c.name for c in controllers)} ({trajectory.name}, start {start})"
        figure = plot_runs(
            runs, trajectory.space, plot_path(args.plot, robot.name, [c.name for c in controllers], args.compare), title
        )
    if args.json:
        payload: Any = results[0] if len(results) == 1 and not args.compare else {"runs": results}
        print(json.dumps(payload, indent=None))
    else:
        print(format_table(results, trajectory.space))
        for source, quality in qualities.items():
            print(map_note(source, quality))
        if figure is not None:
            print(f"figure: {figure}")
    return 0


def plot_path(plot: str, robot: str, controllers: list[str], compare: bool) -> Path:
    """Where ``--plot`` writes: the file given, or ``simulate-ROBOT-CONTROLLER.png`` (``-compare``
    for ``--compare``) in the directory given."""
    path = Path(plot)
    if path.is_dir():
        return path / f"simulate-{robot}-{'compare' if compare else controllers[0]}.png"
    return path


def map_qualities(robot: Any, maps: list[Any]) -> dict[str, Any]:
    """Map source → its :class:`hil.fitting.quality.MapQuality` over its workspace, for the
    max ‖Ψ‖ of paper 000 Sec. 4 (SEED_NOTES 000-10: worth reporting when maps are loaded)."""
    from hil.fitting.quality import assess_map

    qualities = {}
    for fuzzy_map in maps:
        if fuzzy_map.source not in qualities:
            qualities[fuzzy_map.source] = assess_map(fuzzy_map, robot.arm)
    return qualities


def map_note(source: str, quality: Any) -> str:
    """One line on a map's stability precondition."""
    name = quality.psi_name
    verdict = (
        "holds" if quality.psi_max < 1.0 else f"FAILS on {100 * quality.psi_unstable_fraction:.1f} % of the workspace"
    )
    return f"map {quality.matrix} ({source}): max ||{name}|| = {quality.psi_max:.3f}; Sec. 4 precondition ||{name}|| < 1 {verdict}"


def _num(value: float | None, fmt: str) -> str:
    return "—" if value is None or (isinstance(value, float) and math.isnan(value)) else format(value, fmt)


def format_table(results: list[dict[str, Any]], space: str) -> str:
    """A plain-text table of results with the papers' figures alongside."""
    head = results[0]
    lines = [
        f"robot {head['robot']}, trajectory {head['trajectory']}, {head['duration_s']:.1f} s at "
        f"{head['period_s'] * 1e3:.2f} ms, start {head['start']}, {head['integrator_substeps']} RK4 substeps, "
        f"Coulomb friction {head['coulomb_friction_nm']} N·m",
    ]
    if space == OPERATIONAL:
        lines.append(
            f"{'controller':<16}{'max err m':>11}{'(paper)':>9}{'rms err m':>11}{'var m²':>10}"
            f"{'peak τ N·m':>16}{'(paper)':>8}{'sat %':>7}{'law µs':>8}{'wall s':>8}"
        )
        for r in results:
            paper = PAPER.get(r["controller"], {})
            peak = "/".join(f"{v:.1f}" for v in r["peak_torque_nm"])
            lines.append(
                f"{r['controller']:<16}{r['max_error_m']:>11.3e}{_num(paper.get('max_error_m'), '.1e'):>9}"
                f"{r['rms_error_m']:>11.3e}{r['var_error_m2']:>10.2e}{peak:>16}"
                f"{_num(paper.get('torque_nm'), '.0f'):>8}{100 * r['saturated_fraction']:>7.1f}"
                f"{r['compute_us_median']:>8.2f}{r['wall_s']:>8.2f}"
            )
        lines.append(
            "paper: simulated max error and torque magnitude of paper 000 Sec. 6.2 "
            "(the experimental rms/variance of Sec. 7 include encoder noise and are not comparable)"
        )
    else:
        lines.append(
            f"{'controller':<12}{'q̃1 deg':>9}{'(paper)':>9}{'q̃1 ss':>9}{'(paper)':>9}{'q̃2 deg':>9}"
            f"{'(paper)':>9}{'q̃2 ss':>9}{'(paper)':>9}{'peak τ N·m':>14}{'sat %':>7}{'law µs':>8}{'wall s':>8}"
        )
        for r in results:
            paper = PAPER.get(r["controller"], {})
            rms, ss = r["rms_joint_error_deg"], r["rms_joint_error_ss_deg"] or [None, None]
            p_rms = paper.get("rms_joint_error_deg") or [None, None]
            p_ss = paper.get("rms_joint_error_ss_deg") or [None, None]
            peak = "/".join(f"{v:.1f}" for v in r["peak_torque_nm"])
            lines.append(
                f"{r['controller']:<12}{rms[0]:>9.3f}{_num(p_rms[0], '.3f'):>9}{_num(ss[0], '.3f'):>9}"
                f"{_num(p_ss[0], '.3f'):>9}{rms[1]:>9.3f}{_num(p_rms[1], '.3f'):>9}{_num(ss[1], '.3f'):>9}"
                f"{_num(p_ss[1], '.3f'):>9}{peak:>14}"
                f"{100 * r['saturated_fraction']:>7.1f}{r['compute_us_median']:>8.2f}{r['wall_s']:>8.2f}"
            )
        lines.append("paper: experimental RMS errors of paper 001 Table 2 (ss: t ≥ 5 s)")
    return "\n".join(lines)
