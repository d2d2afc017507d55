"""``hil bench lockstep``: the closed loop over a CAN bus in lockstep, against ``hil simulate``.

Two questions, answered in one run:

- speed: wall time of the SCARA's 20-s task with emulator and controller in one process over
  python-can's virtual bus (every frame encoded, sent, received and checked), as a multiple
  of real time;
- fidelity: for every controller of each robot, the paper figures of ``hil simulate`` next to
  lockstep with ideal sensors (which must agree to < 1 %) and with the rig's real encoders and
  velocity estimator (paper 000 Sec. 7's simulation-versus-experiment gap).
"""

from __future__ import annotations

import math
import statistics
import time
from typing import Any, Sequence

from hil.control import available_controllers
from hil.loop.session import plan_run, resolve_rig, run_in_process
from hil.run.record import summarise
from hil.run.start import start_state
from hil.sim.simulate import simulate
from hil_common.robots import load_robot

#: Figures compared between simulation and lockstep, per space.
FIGURES = {
    "operational": ("max_error_m", "rms_error_m", "var_error_m2", "peak_torque_nm"),
    "joint": ("rms_joint_error_deg", "rms_joint_error_ss_deg", "peak_torque_nm"),
}


def lockstep_speed(rig_name: str = "scara", controller: str | None = None, repeats: int = 3) -> dict[str, Any]:
    """Median wall time of the rig's default task in lockstep, in one process."""
    plan = plan_run(resolve_rig(rig_name, realtime=False), controller)
    walls = []
    for _ in range(repeats):
        started = time.perf_counter()
        result, _, _ = run_in_process(plan)
        walls.append(time.perf_counter() - started)
        if result["stop_reason"]:
            raise RuntimeError(f"lockstep run stopped: {result['stop_reason']}")
    median = statistics.median(walls)
    return {
        "rig": rig_name,
        "controller": plan.controller.name,
        "simulated_s": plan.duration_s,
        "cycles": result["cycles"],
        "wall_s_median": median,
        "wall_s_max": max(walls),
        "realtime_factor": plan.duration_s / median,
        "cycle_us_median": 1e6 * median / result["cycles"],
        "rss_mb_end": result["rss_mb_end"],
        "protocol": plan.rig.drive.protocol,
        "figures": {key: result[key] for key in FIGURES[plan.controller.space] if key in result},
    }


#: The SCARA's rig on each drive protocol, for the per-protocol speed and figures.
PROTOCOL_RIGS = ("scara", "scara-cia402", "scara-odrive")


def protocol_speeds(repeats: int = 3) -> list[dict[str, Any]]:
    """:func:`lockstep_speed` of the SCARA task on each protocol's rig, one after the other in
    one run (so that their ratios hold on a machine whose speed varies between sessions)."""
    return [lockstep_speed(rig, repeats=repeats) for rig in PROTOCOL_RIGS]


def relative_differences(
    reference: dict[str, Any], other: dict[str, Any], figures: tuple[str, ...]
) -> dict[str, list[float]]:
    """Per figure (and per joint for list figures), (other − reference) / |reference|."""
    differences = {}
    for key in figures:
        ref, value = reference[key], other[key]
        refs = ref if isinstance(ref, list) else [ref]
        values = value if isinstance(value, list) else [value]
        differences[key] = [(v - r) / abs(r) if r else math.nan for r, v in zip(refs, values)]
    return differences


def fidelity(rig_name: str, controllers: Sequence[str] | None = None) -> list[dict[str, Any]]:
    """For each of ``controllers`` (default: every controller file of the rig's robot, the
    papers' first, then tuned and other files): simulate, lockstep ideal, lockstep rig sensors."""
    rows = []
    rig = resolve_rig(rig_name, realtime=False)
    names = available_controllers(load_robot(rig.robot).name) if controllers is None else controllers
    for name in names:
        plan = plan_run(rig, name)
        q0, dq0 = start_state(plan.robot.arm, plan.trajectory, plan.start)
        series = simulate(
            plan.robot,
            plan.controller,
            plan.trajectory,
            q0,
            dq0,
            plan.duration_s,
            rig.period_s,
            plan.robot.integrator_substeps,
        )
        simulated = summarise(plan.robot, plan.controller, series, rig.period_s)
        ideal, _, _ = run_in_process(plan_run(rig, name, ideal_sensors=True))
        real, _, _ = run_in_process(plan)
        figures = FIGURES[plan.controller.space]
        rows.append(
            {
                "rig": rig_name,
                "controller": name,
                "space": plan.controller.space,
                "simulate": {key: simulated[key] for key in figures},
                "ideal": {key: ideal[key] for key in figures},
                "rig_sensors": {key: real[key] for key in figures},
                "ideal_vs_simulate": relative_differences(simulated, ideal, figures),
                "rig_vs_simulate": relative_differences(simulated, real, figures),
                "stop_reasons": [ideal["stop_reason"], real["stop_reason"]],
            }
        )
    return rows


def benchmark_lockstep(repeats: int = 3) -> dict[str, Any]:
    """Speed of the SCARA task and fidelity on both rigs."""
    return {
        "speed": lockstep_speed("scara", repeats=repeats),
        "protocols": protocol_speeds(repeats),
        "fidelity": fidelity("scara") + fidelity("cicese"),
    }


def _fmt(value: Any) -> str:
    if isinstance(value, list):
        return "/".join(_fmt(v) for v in value)
    return "—" if value is None else f"{value:.4g}"


def _pct(values: list[float]) -> str:
    return "/".join("—" if math.isnan(v) else f"{100 * v:+.2f} %" for v in values)


def format_lockstep(results: dict[str, Any]) -> str:
    """Markdown tables of :func:`benchmark_lockstep` results."""
    s = results["speed"]
    lines = [
        f"Speed: {s['rig']} `{s['controller']}`, {s['simulated_s']:.0f}-s task, {s['cycles']} cycles in one process "
        f"over python-can's virtual bus: median wall {s['wall_s_median']:.3f} s (max {s['wall_s_max']:.3f}), "
        f"**{s['realtime_factor']:.1f}× real time**, {s['cycle_us_median']:.1f} µs per cycle, RSS {s['rss_mb_end']:.0f} MB.",
        "",
    ]
    if results.get("protocols"):
        base = results["protocols"][0]
        lines += [
            "Per drive protocol, the same task and law with the rig's encoders (figures of the lockstep run):",
            "",
            "| rig | protocol | × real time | µs per cycle | wall vs hil-drive | max error m | rms error m | peak τ N·m |",
            "|---|---|---:|---:|---:|---:|---:|---:|",
        ]
        for row in results["protocols"]:
            f = row["figures"]
            lines.append(
                f"| {row['rig']} | {row['protocol']} | {row['realtime_factor']:.1f} | {row['cycle_us_median']:.1f} | "
                f"{row['wall_s_median'] / base['wall_s_median']:.2f} | {_fmt(f.get('max_error_m'))} | "
                f"{_fmt(f.get('rms_error_m'))} | {_fmt(f.get('peak_torque_nm'))} |"
            )
        lines.append("")
    lines += [
        "| rig | controller | figure | simulate | lockstep ideal | Δ ideal | lockstep rig sensors | Δ rig |",
        "|---|---|---|---:|---:|---:|---:|---:|",
    ]
    for row in results["fidelity"]:
        for key in row["simulate"]:
            lines.append(
                f"| {row['rig']} | {row['controller']} | {key} | {_fmt(row['simulate'][key])} | {_fmt(row['ideal'][key])} | "
                f"{_pct(row['ideal_vs_simulate'][key])} | {_fmt(row['rig_sensors'][key])} | {_pct(row['rig_vs_simulate'][key])} |"
            )
    return "\n".join(lines)
