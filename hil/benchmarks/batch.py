"""``hil bench batch``: closed-loop runs per minute of the papers' tasks, population-vectorised
(:func:`hil.sim.batch.simulate_population`) against scalar (:func:`hil.sim.simulate.simulate`),
measured side by side in one run.

For each paper controller, a population of :data:`POPULATION` candidates of its law (gains, or
the SFC's support points and singletons, spread ±20 % around the file's, as a tuner's
generation would be) runs the robot's whole task in one process and split between two
processes (``workers=2``); the file's controller runs the same task as a scalar simulation, in
one process. Repeats alternate the three; a figure is the median over the repeats. Runs per
minute are members × 60 s / wall time.
"""

from __future__ import annotations

import dataclasses
import statistics
import time
from typing import Any

import numpy as np

from hil.control import Controller, load_controller
from hil.control.joint import SfcFeedforwardParams
from hil.control.registry import PAPER_CONTROLLERS, controller_path
from hil.fuzzy.sectorial import load_sectorial
from hil.run.record import summarise
from hil.run.start import start_state
from hil.sim.batch import simulate_population
from hil.sim.simulate import simulate
from hil.trajectories import load_trajectory
from hil_common.config import load_toml
from hil_common.robots import load_robot

#: Members of each benchmarked population.
POPULATION = 1024
#: Runs per minute the SCARA task is to reach vectorised (issue 14), on this 2-core machine.
TARGET_RUNS_PER_MIN = 1000.0
#: Relative spread of the candidates' parameters around the file's.
SPREAD = 0.2
#: Gain fields of the laws' parameters, scaled per candidate.
GAINS = ("kp_n_per_m", "kd_ns_per_m", "kp_per_s", "kp_nm_per_rad", "kv_nms_per_rad")


def _scaled(value: Any, factor: float) -> Any:
    return tuple(v * factor for v in value) if isinstance(value, tuple) else value * factor


def candidates(controller: Controller, count: int) -> list[Controller]:
    """``count`` variants of ``controller`` with parameters scaled by factors spread over ±SPREAD."""
    factors = np.linspace(1.0 - SPREAD, 1.0 + SPREAD, count).tolist()
    if isinstance(controller.params, SfcFeedforwardParams):
        sfcs = load_sectorial(load_toml(controller_path(controller.name)).table("sfc"))
        out = []
        for f in factors:
            phis = [
                dataclasses.replace(
                    s, error_support_deg=_scaled(s.error_support_deg, f), output_nm=_scaled(s.output_nm, f)
                ).compile()
                for s in sfcs
            ]
            params = dataclasses.replace(controller.params, phi=(phis[0], phis[1]))
            out.append(dataclasses.replace(controller, params=params))
        return out
    names = [g for g in GAINS if hasattr(controller.params, g)]
    return [
        dataclasses.replace(
            controller,
            params=dataclasses.replace(
                controller.params, **{g: _scaled(getattr(controller.params, g), f) for g in names}
            ),
        )
        for f in factors
    ]


def _timed(function: Any, *args: Any, **kwargs: Any) -> float:
    started = time.perf_counter()
    function(*args, **kwargs)
    return time.perf_counter() - started


def _scalar_run(robot: Any, controller: Any, trajectory: Any, q0: Any, dq0: Any, timing: Any) -> None:
    """One member's run as the scalar path does it: simulate, then summarise."""
    summarise(robot, controller, simulate(robot, controller, trajectory, q0, dq0, *timing), timing[1])


def benchmark_batch(repeats: int = 3, population: int = POPULATION, duration_s: float | None = None) -> dict[str, Any]:
    """Runs per minute of every paper controller's task, vectorised and scalar.

    Parameters
    ----------
    repeats
        Alternating repeats of (vectorised in 1 process, in 2 processes, scalar).
    population
        Members per vectorised population.
    duration_s
        Simulated time [s]; default the robot's whole task (20 s SCARA, 10 s CICESE).
    """
    runs: dict[str, Any] = {}
    for robot_name, names in PAPER_CONTROLLERS.items():
        robot = load_robot(robot_name)
        trajectory = load_trajectory(robot.trajectory)
        duration = trajectory.duration_s if duration_s is None else duration_s
        q0, dq0 = start_state(robot.arm, trajectory, robot.start)
        timing = (duration, robot.control_period_s, robot.integrator_substeps)
        for name in names:
            controller = load_controller(name, robot)
            members = candidates(controller, population)
            walls: dict[str, list[float]] = {"vectorised_1": [], "vectorised_2": [], "scalar": []}
            for _ in range(repeats):
                for workers in (1, 2):
                    walls[f"vectorised_{workers}"].append(
                        _timed(simulate_population, robot, members, trajectory, q0, dq0, *timing, workers=workers)
                    )
                walls["scalar"].append(_timed(_scalar_run, robot, controller, trajectory, q0, dq0, timing))
            medians = {key: statistics.median(values) for key, values in walls.items()}
            runs[name] = {
                "robot": robot_name,
                "simulated_s": duration,
                "cycles": round(duration / robot.control_period_s),
                "substeps": robot.integrator_substeps,
                "population": population,
                "wall_s_median": medians,
                "runs_per_min": {
                    "vectorised_1_process": 60.0 * population / medians["vectorised_1"],
                    "vectorised_2_processes": 60.0 * population / medians["vectorised_2"],
                    "scalar_1_process": 60.0 / medians["scalar"],
                },
            }
    return {"repeats": repeats, "population": population, "target_runs_per_min": TARGET_RUNS_PER_MIN, "runs": runs}


def format_batch(results: dict[str, Any]) -> str:
    """A Markdown table of :func:`benchmark_batch` results, and the SCARA target's verdict."""
    lines = [
        "| controller | robot | simulated s | cycles | RK4 substeps | population | vectorised runs/min (1 process) "
        "| vectorised runs/min (2 processes) | scalar runs/min (1 process) | vectorised ÷ scalar (1 process) |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name, r in results["runs"].items():
        rate = r["runs_per_min"]
        lines.append(
            f"| {name} | {r['robot']} | {r['simulated_s']:g} | {r['cycles']} | {r['substeps']} | {r['population']} | "
            f"{rate['vectorised_1_process']:.0f} | {rate['vectorised_2_processes']:.0f} | {rate['scalar_1_process']:.0f} | "
            f"{rate['vectorised_1_process'] / rate['scalar_1_process']:.1f} |"
        )
    scara = [r for r in results["runs"].values() if r["robot"] == "scara"]
    if scara:
        slowest = min(
            max(r["runs_per_min"]["vectorised_1_process"], r["runs_per_min"]["vectorised_2_processes"]) for r in scara
        )
        target = results["target_runs_per_min"]
        verdict = "met" if slowest >= target else "NOT met"
        lines.append("")
        lines.append(
            f"SCARA task, slowest law at its best process count: {slowest:.0f} runs/min; target "
            f"≥ {target:.0f} runs/min {verdict}."
        )
    return "\n".join(lines)
