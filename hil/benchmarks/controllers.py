"""``hil bench controllers``: cost of one evaluation of every law, kinematics included.

Inputs are states near the paper's trajectory of each robot (so fuzzy maps are evaluated inside
their workspace). Laws are timed round-robin, batch by batch, in one process, so every ratio
compares numbers measured under the same conditions: per batch, the mean time per call over
all inputs; per law, the median and 99th percentile of those batch means.
"""

from __future__ import annotations

import dataclasses
import math
import random
import time
from typing import Any, Callable, Sequence

import numpy as np

from hil.benchmarks.opcount import count_operations, counting
from hil.control import Controller, load_controller
from hil.control.registry import PAPER_CONTROLLERS, controller_path
from hil.trajectories import OPERATIONAL, Reference, load_trajectory
from hil_common.config import load_toml
from hil_common.robots import load_robot


class DuplicateNameError(ValueError):
    """Two of the laws to time carry the same name (the CLI reports it as a usage error)."""


Case = tuple[tuple[float, float], tuple[float, float], Reference]


def sample_cases(robot_name: str, count: int, seed: int = 1) -> list[Case]:
    """States and references along the robot's paper trajectory, slightly off it."""
    robot = load_robot(robot_name)
    trajectory = load_trajectory(robot.trajectory)
    rng = random.Random(seed)
    cases = []
    for i in range(count):
        ref = trajectory.sample(trajectory.duration_s * (i + 0.5) / count)
        if trajectory.space == OPERATIONAL:
            q_d = robot.arm.inverse_kinematics(ref.pos)
        else:
            q_d = ref.pos
        q = (q_d[0] + rng.gauss(0.0, 0.005), q_d[1] + rng.gauss(0.0, 0.005))
        dq = (rng.gauss(0.0, 0.3), rng.gauss(0.0, 0.3))
        cases.append((q, dq, ref))
    return cases


def _batch_timer(controller: Controller, cases: list[Case]) -> Callable[[], float]:
    law, params = controller.law, controller.params
    memory = controller.initial_memory()  # None for the papers' laws; every case starts from it
    clock = time.perf_counter_ns

    def one_batch() -> float:
        started = clock()
        for q, dq, ref in cases:
            law(q, dq, ref, params, memory)
        return (clock() - started) / len(cases) / 1000.0

    return one_batch


def operation_counts(controller: Controller, case: Case) -> dict[str, int]:
    """Arithmetic operations of one evaluation on ``case`` (see :mod:`hil.benchmarks.opcount`).

    Generated fuzzy evaluators keep ``math`` in their own globals, which get the counting shim.
    """
    q, dq, ref = case
    counted_ref = Reference(counting(ref.pos), counting(ref.vel), counting(ref.acc))
    held = [v for v in vars(controller.params).values() if callable(v)]
    held += [f for v in vars(controller.params).values() if isinstance(v, tuple) for f in v if callable(f)]
    generated = [f.__globals__ for f in held if hasattr(f, "__globals__")]
    memory = controller.initial_memory()
    return count_operations(lambda: controller.torque(counting(q), counting(dq), counted_ref, memory), generated)


def exact_map_variant(controller: Controller) -> Controller:
    """``controller`` with its B·J⁻¹ map evaluated by fuzzy inference instead of a table."""
    from hil.fuzzy.maps import load_map

    path = load_toml(controller_path(controller.name)).table("maps").path_relative("bjinv")
    params = dataclasses.replace(controller.params, bjinv_map=load_map(path).evaluator())
    return dataclasses.replace(controller, name=f"{controller.name} (exact maps)", params=params)


def run_benchmark(batches: int = 300, cases_per_batch: int = 200, extra: Sequence[str] = ()) -> dict[str, Any]:
    """Time and count every paper law; return the results (µs per evaluation).

    ``pd-fm-accurate`` reads its B·J⁻¹ map from a precomputed table (its controller file says
    so); the same law with the fuzzy inference evaluated exactly is timed alongside.
    ``extra``: more controller files (a user law), timed on the cases of their robot after the
    papers' laws.
    """
    controllers: list[Controller] = []
    cases: dict[str, list[Case]] = {}
    for robot_name, names in PAPER_CONTROLLERS.items():
        robot = load_robot(robot_name)
        cases[robot_name] = sample_cases(robot_name, cases_per_batch)
        controllers += [load_controller(name, robot) for name in names]
    controllers.append(exact_map_variant(next(c for c in controllers if c.name == "pd-fm-accurate")))
    for name_or_path in extra:
        robot_name = load_toml(controller_path(name_or_path)).string("robot")
        if robot_name not in cases:
            cases[robot_name] = sample_cases(robot_name, cases_per_batch)
        controllers.append(load_controller(name_or_path, load_robot(robot_name)))
    if len({c.name for c in controllers}) != len(controllers):
        raise DuplicateNameError(f"two controllers are named alike: {', '.join(c.name for c in controllers)}")
    timers = {c.name: _batch_timer(c, cases[c.robot]) for c in controllers}
    for timer in timers.values():  # warm-up
        timer()
    samples: dict[str, list[float]] = {name: [] for name in timers}
    for _ in range(batches):
        for name, timer in timers.items():
            samples[name].append(timer())
    laws: dict[str, dict[str, Any]] = {}
    for controller in controllers:
        values = np.array(samples[controller.name])
        laws[controller.name] = {
            "robot": controller.robot,
            "median_us": float(np.median(values)),
            "p99_us": float(np.percentile(values, 99)),
            "operations": operation_counts(controller, cases[controller.robot][0]),
        }
    reference = laws["pd-mbt"]
    for entry in laws.values():
        entry["ratio_to_pd_mbt"] = entry["median_us"] / reference["median_us"]
        entry["operations_ratio_to_pd_mbt"] = entry["operations"]["total"] / reference["operations"]["total"]
    return {"batches": batches, "cases_per_batch": cases_per_batch, "laws": laws}


def format_results(results: dict[str, Any]) -> str:
    """A Markdown table of the results."""
    lines = [
        "| law | robot | median µs | p99 µs | ÷ pd-mbt (time) | operations | ÷ pd-mbt (ops) | of which pow / transcendental |",
        "|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    basic = {"add/sub", "mul", "div", "compare", "total"}
    for name, entry in results["laws"].items():
        ops = entry["operations"]
        transcendental = sum(v for k, v in ops.items() if k not in basic)
        lines.append(
            f"| {name} | {entry['robot']} | {entry['median_us']:.2f} | {entry['p99_us']:.2f} | "
            f"{entry['ratio_to_pd_mbt']:.2f} | {ops['total']} | {entry['operations_ratio_to_pd_mbt']:.2f} | "
            f"{transcendental} |"
        )
    return "\n".join(lines)


def is_finite_result(results: dict[str, Any]) -> bool:
    """Every median and p99 is a finite positive number."""
    return all(
        math.isfinite(e["median_us"]) and e["median_us"] > 0 and math.isfinite(e["p99_us"])
        for e in results["laws"].values()
    )
