"""Closed-loop simulation of a population: N controllers on one robot and one task, advanced
together.

Each control period, as in :func:`hil.sim.simulate.simulate` for one member: sample the
reference (here once for all cycles and members), evaluate the law on the exact state (for all
members of a law at once, through its population form, :mod:`hil.control.vectorised`),
saturate at the robot's torque limits, hold the torque over the period and integrate the arm
with RK4 substeps (numpy over the population, the scalar model's arithmetic). The figures of
:func:`hil.run.record.summarise` are accumulated as the run goes (no per-cycle series is
kept, so a population's memory does not grow with its length):

- maxima, sums and counts exactly as ``summarise`` forms them, the sums in time order rather
  than numpy's pairwise order (a relative difference of order 1e-13 over 20 000 cycles);
- the variance of the error norm by Welford's update (no cancellation).

A member that fails (a non-finite state, a non-finite torque, a singularity, a fuzzy map with
no rule firing) gets a result whose ``error`` says why in the words of ``simulate``'s
:class:`~hil.sim.simulate.SimulationError`, with ``cycle`` and ``time_s``; it leaves the
population and the others go on. Members whose law has no population form run as scalar
``simulate`` + ``summarise``, in ``workers`` forked processes.

``compute_us_median`` of a vectorised member is the median over cycles of the population law's
time divided by the number of members it evaluated: a member's share, not a scalar law's time.
"""

from __future__ import annotations

import math
import multiprocessing
import time
from dataclasses import dataclass
from functools import partial
from typing import Any, Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from hil.control.base import LAW_ERRORS, Controller, NonFiniteInputError
from hil.control.vectorised import BatchLaw, batch_form
from hil.control.vectorised.arm import PopulationArm, rk4_step
from hil.run import metrics
from hil.run.record import summarise
from hil.run.start import TrajectoryError
from hil.sim.simulate import SimulationError, simulate
from hil.trajectories.base import OPERATIONAL, Reference, Trajectory
from hil_common.robots import Robot

Array = NDArray[np.float64]
Result = dict[str, Any]


@dataclass(frozen=True)
class Task:
    """What every member shares: the plant, the reference at every cycle, the timing.

    Attributes
    ----------
    robot
        The plant and its torque limits.
    arm
        Its population model.
    references
        The reference at each control instant k·period_s.
    reference_pos
        (cycles, 2) their positions (x_d [m] or q_d [rad]).
    reference_finite
        (cycles,) whether each reference is finite.
    q0, dq0
        Initial state [rad], [rad/s].
    period_s, substeps, cycles
        Control period [s], RK4 substeps per period, number of periods.
    operational
        Whether the task is in operational space.
    """

    robot: Robot
    arm: PopulationArm
    references: list[Reference]
    reference_pos: Array
    reference_finite: NDArray[np.bool_]
    q0: tuple[float, float]
    dq0: tuple[float, float]
    period_s: float
    substeps: int
    cycles: int
    operational: bool

    @classmethod
    def build(
        cls,
        robot: Robot,
        trajectory: Trajectory,
        q0: Sequence[float],
        dq0: Sequence[float],
        duration_s: float,
        period_s: float,
        substeps: int,
    ) -> "Task":
        """Sample the trajectory at every control instant of the run, once."""
        cycles = int(round(duration_s / period_s))
        if cycles < 1:
            raise TrajectoryError(f"duration {duration_s} s is shorter than one control period ({period_s} s)")
        if substeps < 1:
            raise ValueError(f"substeps must be >= 1, got {substeps}")
        references = [trajectory.sample(k * period_s) for k in range(cycles)]
        flat = np.array([(*r.pos, *r.vel, *r.acc) for r in references], dtype=float)
        return cls(
            robot,
            PopulationArm(robot.arm),
            references,
            flat[:, :2].copy(),
            np.isfinite(flat).all(axis=1),
            (float(q0[0]), float(q0[1])),
            (float(dq0[0]), float(dq0[1])),
            period_s,
            substeps,
            cycles,
            trajectory.space == OPERATIONAL,
        )


def stopped(t_s: float, cycle: int, why: str) -> str:
    """The words of ``simulate``'s SimulationError."""
    return f"stopped at t = {t_s:.4f} s (cycle {cycle}): {why}"


def failed_result(robot: Robot, controller: Controller, period_s: float, cycle: int | None, message: str) -> Result:
    """The result of a member that stopped: ``summarise``'s keys (figures None), then ``error``,
    ``cycle`` and ``time_s`` (None when not known)."""
    result = metrics.empty_result()
    result.update(
        robot=robot.name,
        controller=controller.name,
        period_s=period_s,
        duration_s=None if cycle is None else cycle * period_s,
    )
    result.update(error=message, cycle=cycle, time_s=None if cycle is None else cycle * period_s)
    return result


def explain(controller: Controller, q: Any, dq: Any, ref: Reference, t_s: float, cycle: int, batch_tau: Any) -> str:
    """Why a member's batch torque was not finite, from one evaluation of its scalar law."""
    q_, dq_ = (float(q[0]), float(q[1])), (float(dq[0]), float(dq[1]))
    try:
        demand, _ = controller.law(q_, dq_, ref, controller.params, controller.initial_memory())
    except LAW_ERRORS as error:
        return stopped(t_s, cycle, str(error))
    except Exception as error:  # a user law's own failure: say what it was
        return stopped(t_s, cycle, f"law {controller.name} raised {type(error).__name__}: {error}")
    if not math.isfinite(demand[0] + demand[1]):
        return stopped(t_s, cycle, f"law returned torque {demand}")
    batch = (float(batch_tau[0]), float(batch_tau[1]))
    return stopped(
        t_s, cycle, f"batch form of law {controller.name} returned torque {batch} (the scalar law gives {demand})"
    )


def take(tree: Any, keep: NDArray[np.intp]) -> Any:
    """A memory (or stacked parameters) restricted to the members ``keep``: arrays are indexed
    on their first axis, tuples, lists and dicts entry by entry, anything else kept."""
    if isinstance(tree, np.ndarray):
        return tree[keep]
    if isinstance(tree, (tuple, list)):
        return type(tree)(take(item, keep) for item in tree)
    if isinstance(tree, dict):
        return {key: take(value, keep) for key, value in tree.items()}
    return tree


class Figures:
    """The figures of ``summarise``, accumulated cycle by cycle for the active members.

    Parameters
    ----------
    members
        Number of members at the start.
    operational
        Operational-space figures (error norm [m]) or joint-space ones (per-joint RMS [deg]).
    """

    def __init__(self, members: int, operational: bool) -> None:
        self.operational = operational
        self.cycles = 0
        self.steady_cycles = 0
        shape = (members,) if operational else (2, members)
        self.error_max = np.zeros(members)
        self.squares = np.zeros(shape)
        self.steady_squares = np.zeros(shape)
        self.mean = np.zeros(members)
        self.m2 = np.zeros(members)
        self.peak = np.zeros((2, members))
        self.variation = np.zeros((2, members))
        self.previous: Array | None = None
        self.saturated = np.zeros(members, dtype=np.int64)

    def add(self, t_s: float, reference: Array, position: Array, tau: Array, saturated: NDArray[np.bool_]) -> None:
        """One control instant: reference (2,), position and applied torque (2, N), saturation (N,)."""
        self.cycles += 1
        if self.operational:
            # e = ‖x_d − x‖ (metrics.operational_errors); Welford's update of its mean and variance.
            norm = np.hypot(reference[0] - position[0], reference[1] - position[1])
            np.maximum(self.error_max, norm, out=self.error_max)
            self.squares += norm * norm
            delta = norm - self.mean
            self.mean += delta / self.cycles
            self.m2 += delta * (norm - self.mean)
        else:
            error_deg = np.degrees(reference[:, None] - position)
            squared = error_deg * error_deg
            self.squares += squared
            if t_s >= metrics.STEADY_STATE_FROM_S:
                self.steady_squares += squared
                self.steady_cycles += 1
        np.maximum(self.peak, np.abs(tau), out=self.peak)
        if self.previous is not None:
            self.variation += np.abs(tau - self.previous)  # total variation Σ|Δτ| per joint
        self.previous = tau
        self.saturated += saturated

    def take(self, keep: NDArray[np.intp]) -> None:
        """Keep the members ``keep`` only."""
        for name in ("error_max", "mean", "m2", "saturated"):
            setattr(self, name, getattr(self, name)[keep])
        for name in ("squares", "steady_squares"):
            setattr(self, name, getattr(self, name)[..., keep])
        self.peak, self.variation = self.peak[:, keep], self.variation[:, keep]
        if self.previous is not None:
            self.previous = self.previous[:, keep]

    def figures(self, j: int) -> Result:
        """Active member ``j``'s figures, in ``summarise``'s form."""
        n = self.cycles
        out: Result = {}
        if self.operational:
            out.update(
                max_error_m=float(self.error_max[j]),
                rms_error_m=float(np.sqrt(self.squares[j] / n)),
                var_error_m2=float(self.m2[j] / n),
            )
        else:
            out["rms_joint_error_deg"] = [float(v) for v in np.sqrt(self.squares[:, j] / n)]
            steady = self.steady_cycles
            out["rms_joint_error_ss_deg"] = (
                [float(v) for v in np.sqrt(self.steady_squares[:, j] / steady)] if steady else None
            )
        out.update(
            peak_torque_nm=[float(v) for v in self.peak[:, j]],
            torque_variation_nm=[float(v) for v in self.variation[:, j]],
            saturated_fraction=float(self.saturated[j] / n),
        )
        return out


class Population:
    """The members of one population form, advanced cycle by cycle.

    Parameters
    ----------
    form
        The law's population form.
    controllers
        The members (one law), in order.
    indices
        Their positions in the caller's list.
    task
        What they share.
    """

    def __init__(self, form: BatchLaw, controllers: Sequence[Controller], indices: Sequence[int], task: Task) -> None:
        self.form = form
        self.controllers = list(controllers)
        self.indices = list(indices)
        self.task = task
        n = len(self.controllers)
        self.params = form.stack([c.params for c in self.controllers])
        initial = getattr(form, "initial_memory", None)
        self.memory = initial(self.params) if initial is not None else None
        # (4, N) state q1, q2 [rad], q̇1, q̇2 [rad/s], member on axis 1
        self.y = np.repeat(np.array([*task.q0, *task.dq0], dtype=float)[:, None], n, axis=1)
        self.limit = np.array(task.robot.torque_limit_nm, dtype=float)
        self.figures = Figures(n, task.operational)
        self.compute_ns: list[float] = []
        self.results: dict[int, Result] = {}

    def run(self) -> dict[int, Result]:
        """All cycles (or until every member has failed); caller index → result."""
        with np.errstate(all="ignore"):  # a failing member's inf/NaN is reported, not warned about
            for k in range(self.task.cycles):
                if not self.controllers or not self.cycle(k):
                    break
        compute_us = float(np.median(self.compute_ns) / 1000.0) if self.compute_ns else None
        task = self.task
        for j, (index, controller) in enumerate(zip(self.indices, self.controllers)):
            result = metrics.empty_result()
            result.update(self.figures.figures(j))
            result.update(
                robot=task.robot.name,
                controller=controller.name,
                duration_s=float(self.figures.cycles * task.period_s),
                period_s=task.period_s,
                compute_us_median=compute_us,
            )
            self.results[index] = result
        return self.results

    def cycle(self, k: int) -> bool:
        """Control instant ``k``; False when no member is left."""
        task = self.task
        t = k * task.period_s
        ref = task.references[k]
        y = self.y
        bad = ~np.isfinite(y[0] + y[1] + y[2] + y[3]) | (not task.reference_finite[k])
        if bad.any():
            self.fail(
                bad,
                k,
                [
                    stopped(t, k, str(NonFiniteInputError(self._pair(y, 0, j), self._pair(y, 2, j), ref)))
                    for j in np.flatnonzero(bad)
                ],
            )
            if not self.controllers:
                return False
            y = self.y
        started = time.perf_counter_ns()
        try:
            demand, memory = self.form.law(y[:2].T, y[2:].T, ref, self.params, self.memory)
            demand = np.asarray(demand, dtype=float)
        except Exception as error:  # a population form must not raise; if it does, no member can go on
            why = stopped(t, k, f"batch form of law raised {type(error).__name__}: {error}")
            self.fail(np.ones(len(self.controllers), dtype=bool), k, [why] * len(self.controllers))
            return False
        compute = time.perf_counter_ns() - started
        if demand.shape != (len(self.controllers), 2):
            why = stopped(
                t,
                k,
                f"batch form of law returned torque of shape {demand.shape}, expected ({len(self.controllers)}, 2)",
            )
            self.fail(np.ones(len(self.controllers), dtype=bool), k, [why] * len(self.controllers))
            return False
        self.memory = memory
        bad = ~np.isfinite(demand[:, 0] + demand[:, 1])
        if bad.any():
            rows = np.flatnonzero(bad)
            whys = [explain(self.controllers[j], y[:2, j], y[2:, j], ref, t, k, demand[j]) for j in rows]
            demand = demand[self.fail(bad, k, whys)]
            if not self.controllers:
                return False
        self.compute_ns.append(compute / len(demand))
        self.advance(t, k, demand)
        return True

    def advance(self, t: float, k: int, demand: Array) -> None:
        """Saturate, record the figures of instant ``k`` and integrate one period."""
        task = self.task
        tau = np.minimum(np.maximum(demand, -self.limit), self.limit).T.copy()  # (2, N): saturation is the plant's
        saturated = (tau[0] != demand[:, 0]) | (tau[1] != demand[:, 1])
        y = self.y
        position = np.stack(task.arm.forward_kinematics(y[0], y[1])) if task.operational else y[:2]
        self.figures.add(t, task.reference_pos[k], position, tau, saturated)
        self.y = rk4_step(task.arm, y, tau, task.period_s, task.substeps)

    @staticmethod
    def _pair(y: Array, row: int, j: Any) -> tuple[float, float]:
        return (float(y[row, j]), float(y[row + 1, j]))

    def fail(self, bad: NDArray[np.bool_], k: int, whys: Sequence[str]) -> NDArray[np.intp]:
        """Drop the members ``bad`` (with the reasons ``whys``, in order); returns the kept rows."""
        for j, why in zip(np.flatnonzero(bad), whys):
            controller = self.controllers[j]
            self.results[self.indices[j]] = failed_result(self.task.robot, controller, self.task.period_s, k, why)
        keep = np.flatnonzero(~bad)
        self.controllers = [self.controllers[j] for j in keep]
        self.indices = [self.indices[j] for j in keep]
        self.y = self.y[:, keep]
        self.figures.take(keep)
        self.memory = take(self.memory, keep)
        if self.controllers:
            select = getattr(self.form, "select", None)
            self.params = (
                select(self.params, keep)
                if select is not None
                else self.form.stack([c.params for c in self.controllers])
            )
        return keep


# -- scalar members and population chunks, in worker processes ---------------------------------

#: Populations below twice this size are not split between worker processes.
MIN_CHUNK = 32

Job = Callable[[], dict[int, Result]]
#: The jobs of the running call, read by forked workers (they need not be pickled).
_JOBS: list[Job] = []


def scalar_result(robot: Robot, controller: Controller, trajectory: Trajectory, run_args: tuple[Any, ...]) -> Result:
    """One member by ``simulate`` + ``summarise``, or its failure as :func:`failed_result`."""
    period_s = run_args[3]
    try:
        run = simulate(robot, controller, trajectory, *run_args)
    except SimulationError as error:
        return failed_result(robot, controller, period_s, error.cycle, str(error))
    except TrajectoryError:
        raise
    except Exception as error:  # a user law's own failure must not stop the others
        return failed_result(
            robot, controller, period_s, None, f"law {controller.name} raised {type(error).__name__}: {error}"
        )
    return summarise(robot, controller, run, period_s)


def _population_job(form: BatchLaw, controllers: list[Controller], indices: list[int], task: Task) -> dict[int, Result]:
    return Population(form, controllers, indices, task).run()


def _scalar_job(
    index: int, robot: Robot, controller: Controller, trajectory: Trajectory, run_args: tuple[Any, ...]
) -> dict[int, Result]:
    return {index: scalar_result(robot, controller, trajectory, run_args)}


def _run_job(index: int) -> dict[int, Result]:
    return _JOBS[index]()


def run_jobs(jobs: list[Job], workers: int) -> list[dict[int, Result]]:
    """Run ``jobs`` in order: in this process for one worker or one job, else in ``workers``
    processes forked from this one (Linux ``fork``: controllers, user laws included, are
    inherited, not pickled; only the results travel back)."""
    global _JOBS
    if workers <= 1 or len(jobs) <= 1:
        return [job() for job in jobs]
    _JOBS = jobs
    try:
        with multiprocessing.get_context("fork").Pool(min(workers, len(jobs))) as pool:
            return pool.map(_run_job, range(len(jobs)), chunksize=1)
    finally:
        _JOBS = []


def _chunks(indices: list[int], workers: int) -> list[list[int]]:
    """A population split into ``workers`` contiguous parts (one part when it is small)."""
    parts = min(workers, max(1, len(indices) // MIN_CHUNK))
    return [[int(i) for i in part] for part in np.array_split(np.array(indices), parts)]


# -- the population -----------------------------------------------------------------------------


def simulate_population(
    robot: Robot,
    controllers: Sequence[Controller],
    trajectory: Trajectory,
    q0: Sequence[float],
    dq0: Sequence[float],
    duration_s: float,
    period_s: float,
    substeps: int,
    *,
    workers: int = 1,
) -> list[Result]:
    """Run every controller's closed loop on ``robot`` from the same start, as ``simulate`` would.

    Parameters
    ----------
    robot
        The plant: arm model and torque limits.
    controllers
        The members; any mix of laws of the trajectory's space. Members of one population form
        (one law) are advanced together.
    trajectory
        The reference.
    q0, dq0
        Initial joint angles [rad] and velocities [rad/s].
    duration_s, period_s, substeps
        Simulated time [s], control period [s] and RK4 substeps per period, as for ``simulate``.
    workers
        Processes to use (1: this process): a population of one law of at least
        2 × :data:`MIN_CHUNK` members is split between them, and members without a population
        form run one by one in them.

    Returns
    -------
    list of dict
        One result per member, in order: ``summarise``'s keys and figures, or for a member that
        stopped, those keys with figures None and ``error``, ``cycle``, ``time_s``.

    Raises
    ------
    TrajectoryError
        When a controller's space is not the trajectory's, or the run is shorter than a period.
    ValueError
        When ``workers`` < 1, or members of one law cannot share a population (different arms).
    """
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    for controller in controllers:
        if controller.space != trajectory.space:
            raise TrajectoryError(
                f"controller {controller.name} works in {controller.space} space but trajectory "
                f"{trajectory.name} is in {trajectory.space} space"
            )
    task = Task.build(robot, trajectory, q0, dq0, duration_s, period_s, substeps)
    groups: dict[int, tuple[BatchLaw, list[int]]] = {}
    scalar: list[int] = []
    for index, controller in enumerate(controllers):
        form = batch_form(controller)
        if form is None:
            scalar.append(index)
        else:
            groups.setdefault(id(form), (form, []))[1].append(index)
    run_args = (task.q0, task.dq0, duration_s, period_s, substeps)
    jobs: list[Job] = []
    for form, indices in groups.values():
        for part in _chunks(indices, workers):
            jobs.append(partial(_population_job, form, [controllers[i] for i in part], part, task))
    for i in scalar:
        jobs.append(partial(_scalar_job, i, robot, controllers[i], trajectory, run_args))
    results: dict[int, Result] = {}
    for done in run_jobs(jobs, workers):
        results.update(done)
    return [results[i] for i in range(len(controllers))]
