"""Evaluating candidates: controller file + overrides → closed-loop run → result dict.

Everything a worker needs travels in an :class:`EvalSpec` (plain strings, numbers and the
controller file's document: picklable, so a Dask worker or a local process rebuilds robot,
trajectory and controllers itself) and a list of candidates, each a list of parameter values.
:func:`evaluate_chunk` is the one function a worker runs.

Runs are the same closed loop as ``hil simulate`` (RK4 under zero-order hold, saturation at the
robot file's limits, the robot file's plant with viscous and Coulomb friction). For a population
of at least :data:`VECTORISE_FROM` members a chunk runs as one vectorised population of
:func:`hil.sim.batch.simulate_population` (each member equal to its scalar run to 1e-9
relative), unless an objective needs a figure only the scalar run gives (:data:`SCALAR_FIGURES`:
``max_error`` in joint space); otherwise members run one after another through
:func:`hil.sim.simulate.simulate`.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hil.control.base import Controller
from hil.control.registry import PairingError, controller_from_table
from hil.trajectories import load_trajectory
from hil.trajectories.base import JOINT, Trajectory
from hil.tune.space import SearchSpace, apply
from hil_common.config import ConfigError, Table
from hil_common.robots import Robot, load_robot

#: Result keys only :func:`scalar_run` adds (the batch simulator's results have the others).
SCALAR_FIGURES = ("max_joint_error_deg",)

#: Smallest population evaluated vectorised. Measured side by side on this 2-core host under load
#: (docs/tuning.md): CICESE, 24 members × 10 s: vectorised 0.7× the speed of scalar runs; 128 × 2 s:
#: 2.5× (sfc-ff) and 4× (pd-ff). numpy's per-call overhead only pays off over many members.
VECTORISE_FROM = 48


@dataclass(frozen=True)
class EvalSpec:
    """What every evaluation of one tuning run shares.

    Attributes
    ----------
    robot
        Robot name or absolute path of its file (workers load it themselves).
    controller_document
        The base controller file, parsed.
    controller_path
        Its absolute path (relative paths inside it, e.g. fuzzy maps, resolve against it).
    space
        What varies.
    trajectory
        Trajectory name or absolute path.
    duration_s, period_s
        Run length and control period [s].
    substeps
        RK4 substeps per period.
    start
        ``on-trajectory``, ``hanging`` or ``Q1,Q2`` [rad] (see :func:`hil.run.start.start_state`).
    scalar_figures
        Whether the objectives need :data:`SCALAR_FIGURES` (then members run as scalar simulations).
    vectorise
        Whether a chunk runs as one population of ``simulate_population`` (see
        :data:`VECTORISE_FROM`); decided once per tuning run, so every executor takes the same path.
    """

    robot: str
    controller_document: dict[str, Any]
    controller_path: str
    space: SearchSpace
    trajectory: str
    duration_s: float
    period_s: float
    substeps: int
    start: str
    scalar_figures: bool = False
    vectorise: bool = False


@functools.lru_cache(maxsize=8)
def setting(
    robot_name: str, trajectory_name: str, duration_s: float, start: str
) -> tuple[Robot, Trajectory, tuple[float, float], tuple[float, float]]:
    """Robot, trajectory and start state, loaded once per process (workers see many chunks)."""
    from hil.run.start import start_state

    robot = load_robot(robot_name)
    trajectory = load_trajectory(trajectory_name, duration_s)
    q0, dq0 = start_state(robot.arm, trajectory, start)
    return robot, trajectory, q0, dq0


def build_candidate(spec: EvalSpec, values: list[float], robot: Robot) -> Controller:
    """The controller of one candidate.

    Raises
    ------
    ConfigError, PairingError, ValueError
        When the overridden document is not a valid controller file (e.g. support points that no
        longer increase); the message names the key.
    """
    document = apply(spec.space, spec.controller_document, values)
    return controller_from_table(Table(document, spec.controller_path), robot)


def evaluate_chunk(spec: EvalSpec, candidates: list[list[float]]) -> list[dict[str, Any]]:
    """Evaluate candidates; one result dict per candidate, in order.

    Parameters
    ----------
    spec
        The shared setting.
    candidates
        Parameter values, one list per candidate in the order of ``spec.space.parameters``.

    Returns
    -------
    list of dict
        ``summarise()``'s figures plus ``torque_variation_nm`` (and ``max_joint_error_deg`` for a
        joint-space scalar run); ``{"error": "..."}`` for a candidate that could not be built or
        whose run stopped (it gets the penalty objective, the search goes on).
    """
    robot, trajectory, q0, dq0 = setting(spec.robot, spec.trajectory, spec.duration_s, spec.start)
    results: list[dict[str, Any] | None] = [None] * len(candidates)
    built: list[tuple[int, Controller]] = []
    for i, values in enumerate(candidates):
        try:
            built.append((i, build_candidate(spec, values, robot)))
        except (ConfigError, PairingError, ValueError) as error:
            results[i] = {"error": f"candidate refused: {error}"}
    controllers = [controller for _, controller in built]
    if spec.vectorise and not spec.scalar_figures and controllers:
        runs = batch_runs(spec, robot, trajectory, q0, dq0, controllers)
    else:
        runs = [scalar_run(spec, robot, trajectory, q0, dq0, c) for c in controllers]
    for (i, _), result in zip(built, runs, strict=True):
        results[i] = result
    return [r if r is not None else {"error": "not evaluated"} for r in results]


def batch_runs(
    spec: EvalSpec,
    robot: Robot,
    trajectory: Trajectory,
    q0: tuple[float, float],
    dq0: tuple[float, float],
    controllers: list[Controller],
) -> list[dict[str, Any]]:
    """The members as one population of :func:`hil.sim.batch.simulate_population` (numpy over the
    members; each equals its scalar run to 1e-9 relative); a stopped member keeps only its reason."""
    from hil.sim.batch import simulate_population

    results = simulate_population(
        robot, controllers, trajectory, q0, dq0, spec.duration_s, spec.period_s, spec.substeps
    )
    return [{"error": r["error"]} if r.get("error") else dict(r) for r in results]


def scalar_run(
    spec: EvalSpec,
    robot: Robot,
    trajectory: Trajectory,
    q0: tuple[float, float],
    dq0: tuple[float, float],
    controller: Controller,
) -> dict[str, Any]:
    """One member through ``simulate`` + ``summarise``, with the tuner's extra figures."""
    from hil.run.record import summarise
    from hil.sim.simulate import SimulationError, simulate

    try:
        run = simulate(robot, controller, trajectory, q0, dq0, spec.duration_s, spec.period_s, spec.substeps)
    except SimulationError as error:
        return {"error": str(error)}
    result = summarise(robot, controller, run, spec.period_s)
    result.update(torque_figures(run.torque_nm))
    if controller.space == JOINT:
        error_deg = np.degrees(np.abs(run.reference - run.position))
        result["max_joint_error_deg"] = [float(v) for v in error_deg.max(axis=0)]
    return result


def torque_figures(torque_nm: np.ndarray) -> dict[str, list[float]]:
    """``torque_variation_nm``: the total variation Σₖ|τₖ₊₁ − τₖ| of each joint's applied torque
    [N·m] over the run (the chatter a sectorial map's steep Z slope or a high gain makes).

    Parameters
    ----------
    torque_nm
        (N, 2) applied torques [N·m].
    """
    variation = np.sum(np.abs(np.diff(torque_nm, axis=0)), axis=0)
    return {"torque_variation_nm": [float(v) for v in variation]}


def absolute(name_or_path: str, kind: str) -> str:
    """A config given as a path made absolute (a worker's working directory may differ); a
    name passes through (every worker resolves it in its own ``configs/``)."""
    from hil_common.config import config_file

    path = config_file(kind, name_or_path)
    return str(Path(path).resolve())
