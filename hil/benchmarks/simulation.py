"""``hil bench simulate``: wall time of complete offline runs of the papers' tasks."""

from __future__ import annotations

import statistics
import time
from typing import Any

from hil.control import load_controller
from hil.control.registry import PAPER_CONTROLLERS
from hil.run.start import start_state
from hil.sim.simulate import simulate
from hil.trajectories import load_trajectory
from hil_common.robots import load_robot


def benchmark_simulation(repeats: int = 3) -> dict[str, Any]:
    """Median wall time [s] of each paper pairing's full default run (20 s SCARA, 10 s CICESE)."""
    runs = {}
    for robot_name, names in PAPER_CONTROLLERS.items():
        robot = load_robot(robot_name)
        trajectory = load_trajectory(robot.trajectory)
        q0, dq0 = start_state(robot.arm, trajectory, robot.start)
        for name in names:
            controller = load_controller(name, robot)
            walls = []
            for _ in range(repeats):
                started = time.perf_counter()
                simulate(
                    robot,
                    controller,
                    trajectory,
                    q0,
                    dq0,
                    trajectory.duration_s,
                    robot.control_period_s,
                    robot.integrator_substeps,
                )
                walls.append(time.perf_counter() - started)
            runs[name] = {
                "robot": robot_name,
                "simulated_s": trajectory.duration_s,
                "cycles": round(trajectory.duration_s / robot.control_period_s),
                "substeps": robot.integrator_substeps,
                "wall_s_median": statistics.median(walls),
                "wall_s_max": max(walls),
            }
    return {"repeats": repeats, "runs": runs}


def format_simulation(results: dict[str, Any]) -> str:
    """A Markdown table of :func:`benchmark_simulation` results."""
    lines = [
        "| controller | robot | simulated s | cycles | RK4 substeps | wall s (median) | wall s (max) |",
        "|---|---|---:|---:|---:|---:|---:|",
    ]
    for name, r in results["runs"].items():
        lines.append(
            f"| {name} | {r['robot']} | {r['simulated_s']:.0f} | {r['cycles']} | {r['substeps']} | "
            f"{r['wall_s_median']:.3f} | {r['wall_s_max']:.3f} |"
        )
    return "\n".join(lines)
