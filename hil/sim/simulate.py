"""Offline closed-loop simulation: control law + arm model, no bus, exact state feedback.

Each control period: sample the reference, evaluate the law on the exact state, saturate at the
robot's torque limits (saturation is part of the plant), hold the torque over the period and
integrate the arm with RK4 substeps.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from hil.control.base import LAW_ERRORS, Controller
from hil.sim import metrics
from hil.sim.start import TrajectoryError
from hil.trajectories.base import OPERATIONAL, Trajectory
from plant_emulator.models.integrator import Rk4Integrator
from plant_emulator.robots import Robot


class SimulationError(RuntimeError):
    """The simulation had to stop (non-finite input, or outside a fuzzy map); the message says where."""


@dataclass
class Run:
    """Time series of one run, one row per control instant.

    Attributes
    ----------
    time_s
        (N,) control instants [s].
    q_rad, dq_rad_s
        (N, 2) joint state.
    reference
        (N, 2) desired position: x_d [m] for an operational-space run, q_d [rad] for a
        joint-space run.
    position
        (N, 2) actual position in the same space and unit as ``reference``.
    torque_nm
        (N, 2) applied (saturated) torque.
    saturated
        (N,) whether any joint's demand exceeded its limit.
    compute_ns
        (N,) time to evaluate the law [ns].
    """

    time_s: np.ndarray
    q_rad: np.ndarray
    dq_rad_s: np.ndarray
    reference: np.ndarray
    position: np.ndarray
    torque_nm: np.ndarray
    saturated: np.ndarray
    compute_ns: np.ndarray

    #: Columns of the row layout of :meth:`from_rows`.
    COLUMNS = 13

    @classmethod
    def from_rows(cls, rows: np.ndarray) -> "Run":
        """A run from an (N, 13) array of rows (t, q1, q2, dq1, dq2, ref1, ref2, pos1, pos2,
        tau1, tau2, saturated, compute_ns), as the simulator and the controller loop keep them."""
        return cls(
            time_s=rows[:, 0],
            q_rad=rows[:, 1:3],
            dq_rad_s=rows[:, 3:5],
            reference=rows[:, 5:7],
            position=rows[:, 7:9],
            torque_nm=rows[:, 9:11],
            saturated=rows[:, 11].astype(bool),
            compute_ns=rows[:, 12],
        )


def simulate(
    robot: Robot,
    controller: Controller,
    trajectory: Trajectory,
    q0: tuple[float, float],
    dq0: tuple[float, float],
    duration_s: float,
    period_s: float,
    substeps: int,
) -> Run:
    """Run the closed loop for ``duration_s`` at ``period_s`` from (q0, dq0).

    Parameters
    ----------
    robot
        The plant: arm model and torque limits.
    controller
        The law and its parameters.
    trajectory
        The reference, in the controller's space.
    q0, dq0
        Initial joint angles [rad] and velocities [rad/s].
    duration_s
        Simulated time [s]; at least one control period.
    period_s
        Control period [s]; the torque is held over it.
    substeps
        RK4 substeps per period.

    Returns
    -------
    Run
        One row per control instant.

    Raises
    ------
    TrajectoryError
        When the trajectory's space is not the controller's, or the run is shorter than a period.
    SimulationError
        When the law receives a non-finite state or reference, meets a singularity, a fuzzy
        map is evaluated where none of its rules fires, a user law fails (raises, returns no two
        torques: :class:`hil.laws.LawError`), or the law returns a non-finite torque;
        the message gives the time and cycle.
    """
    if controller.space != trajectory.space:
        raise TrajectoryError(
            f"controller {controller.name} works in {controller.space} space but trajectory "
            f"{trajectory.name} is in {trajectory.space} space"
        )
    arm = robot.arm
    integrator = Rk4Integrator(arm, substeps)
    lim1, lim2 = robot.torque_limit_nm
    operational = trajectory.space == OPERATIONAL
    cycles = int(round(duration_s / period_s))
    if cycles < 1:
        raise TrajectoryError(f"duration {duration_s} s is shorter than one control period ({period_s} s)")
    rows = np.empty((cycles, Run.COLUMNS))  # t, q(2), dq(2), ref(2), pos(2), tau(2), saturated, compute_ns
    q, dq = q0, dq0
    memory = controller.initial_memory()
    law, params = controller.law, controller.params
    clock = time.perf_counter_ns
    for k in range(cycles):
        t = k * period_s
        ref = trajectory.sample(t)
        started = clock()
        try:
            demand, memory = law(q, dq, ref, params, memory)
        except LAW_ERRORS as error:  # a user law's LawError too: it raised, or gave no two torques
            raise SimulationError(f"stopped at t = {t:.4f} s (cycle {k}): {error}") from None
        compute = clock() - started
        if not math.isfinite(demand[0] + demand[1]):
            raise SimulationError(f"stopped at t = {t:.4f} s (cycle {k}): law returned torque {demand}")
        tau1 = min(max(demand[0], -lim1), lim1)
        tau2 = min(max(demand[1], -lim2), lim2)
        position = arm.forward_kinematics(q) if operational else q
        rows[k] = (
            t, q[0], q[1], dq[0], dq[1], ref.pos[0], ref.pos[1], position[0], position[1],
            tau1, tau2, tau1 != demand[0] or tau2 != demand[1], compute,
        )
        q, dq = integrator.step(q, dq, (tau1, tau2), period_s)
    return Run.from_rows(rows)


def summarise(robot: Robot, controller: Controller, run: Run, period_s: float) -> dict[str, Any]:
    """The result dict of a run (:data:`hil.sim.metrics.RESULT_KEYS` first, then extras).

    Parameters
    ----------
    robot, controller
        What ran.
    run
        Its time series.
    period_s
        Its control period [s].
    """
    result = metrics.empty_result()
    error = run.reference - run.position
    if controller.space == OPERATIONAL:
        result.update(metrics.operational_errors(error))
    else:
        result.update(metrics.joint_errors(run.time_s, error))
    result.update(
        robot=robot.name,
        controller=controller.name,
        duration_s=float(len(run.time_s) * period_s),
        period_s=period_s,
        peak_torque_nm=[float(v) for v in np.max(np.abs(run.torque_nm), axis=0)],
        saturated_fraction=float(np.mean(run.saturated)),
        compute_us_median=float(np.median(run.compute_ns) / 1000.0),
        torque_variation_nm=metrics.torque_variation(run.torque_nm),
    )
    return result
