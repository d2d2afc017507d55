"""``hil bench safety``: what the supervisor's per-cycle checks cost the loop.

Two measurements of the same thing:

- the checks alone: one cycle's calls of :class:`hil.loop.limits.CycleGuard` (bus counters,
  rate anomaly, measurement, command) on a state inside every limit, timed in batches with
  :func:`time.perf_counter_ns`, per rig (the CICESE arm's plausibility check evaluates gravity);
- in the loop: the SCARA's 20-s task in lockstep over the in-process emulator, with the rig's
  ``[safety]`` and without it, alternating, ``repeats`` times each; the loop's busy time per
  cycle (median over the run), and the difference of the medians.
"""

from __future__ import annotations

import statistics
import time
from dataclasses import replace
from typing import Any

from drivers.rig import load_rig
from hil.loop.limits import CycleGuard
from hil_common.robots import load_robot

CALLS = 1000


def _guard_ns(rig_name: str, batches: int) -> dict[str, float]:
    rig = load_rig(rig_name)
    guard = CycleGuard(rig, load_robot(rig.robot).arm, rig_name == "cicese")
    q = (1.0, -1.2) if rig_name == "scara" else (1.0, 0.5)
    dq, tau, received, periods = (0.1, -0.2), (5.0, -3.0), [True, True], (1, 1)
    moving = [q[0], q[1]]
    means = []
    for _ in range(batches):
        start = time.perf_counter_ns()
        for k in range(CALLS):
            guard.frames(k, 0, 0, False)
            guard.rate_anomaly(k, 2 * k)
            guard.measured(moving, dq, received, q, periods, tau)
            guard.command(tau, tau, tau)
            moving[0] += 1.5e-5  # moving (a count per cycle): the frozen check's normal path
        means.append((time.perf_counter_ns() - start) / CALLS)
    means.sort()
    return {"median_ns": statistics.median(means), "p99_ns": means[int(0.99 * (len(means) - 1))]}


def _loop_busy_us(with_safety: bool) -> float:
    from hil.control import load_controller
    from hil.loop.session import RunPlan, run_in_process
    from hil.trajectories import load_trajectory

    rig = load_rig("scara")
    rig = rig if with_safety else replace(rig, safety=None)
    robot = load_robot(rig.robot)
    trajectory = load_trajectory(robot.trajectory)
    plan = RunPlan(
        rig,
        robot,
        load_controller(rig.controller, robot),
        trajectory,
        trajectory.duration_s,
        False,
        "on-trajectory",
        False,
    )
    result, _, _ = run_in_process(plan)
    return float(result["busy_us_p50"])


def benchmark_safety(batches: int, repeats: int) -> dict[str, Any]:
    """The checks' cost per cycle, alone and in the loop (see the module)."""
    alone = {rig: _guard_ns(rig, batches) for rig in ("scara", "cicese")}
    with_checks, without = [], []
    for _ in range(repeats):
        without.append(_loop_busy_us(False))
        with_checks.append(_loop_busy_us(True))
    return {
        "checks_alone": alone,
        "loop_busy_us_p50_without": without,
        "loop_busy_us_p50_with": with_checks,
        "loop_cost_us": statistics.median(with_checks) - statistics.median(without),
    }


def format_safety(results: dict[str, Any]) -> str:
    """A Markdown table of :func:`benchmark_safety`'s results."""
    lines = ["| measurement | SCARA | CICESE |", "|---|---|---|"]
    alone = results["checks_alone"]
    lines.append(
        f"| the checks of one cycle, median (p99) | {alone['scara']['median_ns'] / 1e3:.2f} µs "
        f"({alone['scara']['p99_ns'] / 1e3:.2f}) | {alone['cicese']['median_ns'] / 1e3:.2f} µs "
        f"({alone['cicese']['p99_ns'] / 1e3:.2f}) |"
    )
    without = ", ".join(f"{v:.1f}" for v in results["loop_busy_us_p50_without"])
    with_checks = ", ".join(f"{v:.1f}" for v in results["loop_busy_us_p50_with"])
    lines += [
        "",
        "| lockstep loop, SCARA 20-s task | busy µs per cycle (median of each run) |",
        "|---|---|",
        f"| without `[safety]` | {without} |",
        f"| with `[safety]` | {with_checks} |",
        f"| difference of the medians | {results['loop_cost_us']:+.1f} µs |",
    ]
    return "\n".join(lines)
