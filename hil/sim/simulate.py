"""Offline closed-loop simulation: control law + arm model, no bus, exact state feedback.

Each control period: sample the reference, evaluate the law on the exact state, saturate at the
robot's torque limits (saturation is part of the plant), hold the torque over the period and
integrate the arm with RK4 substeps.
"""

from __future__ import annotations

import math
import time

import numpy as np

from hil.control.base import LAW_ERRORS, Controller
from hil.run.record import Run
from hil.run.start import TrajectoryError
from hil.trajectories.base import OPERATIONAL, Trajectory
from hil_common.models.integrator import Rk4Integrator
from hil_common.robots import Robot


class SimulationError(RuntimeError):
    """The simulation had to stop (non-finite input, or outside a fuzzy map); the message says
    where, and :attr:`cycle` is the cycle it stopped at (None where it names none)."""

    def __init__(self, message: str, cycle: int | None = None) -> None:
        super().__init__(message)
        self.cycle = cycle  # in the instance's __dict__: BaseException's pickle keeps it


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
    cycles = _cycles(controller, trajectory, duration_s, period_s)
    arm = robot.arm
    integrator = Rk4Integrator(arm, substeps)
    lim1, lim2 = robot.torque_limit_nm
    operational = trajectory.space == OPERATIONAL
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
            raise _stopped(t, k, error) from None
        compute = clock() - started
        if not math.isfinite(demand[0] + demand[1]):
            raise _stopped(t, k, f"law returned torque {demand}")
        tau1 = min(max(demand[0], -lim1), lim1)
        tau2 = min(max(demand[1], -lim2), lim2)
        saturated = tau1 != demand[0] or tau2 != demand[1]
        position = arm.forward_kinematics(q) if operational else q
        rows[k] = (t, *q, *dq, *ref.pos, *position, tau1, tau2, saturated, compute)
        q, dq = integrator.step(q, dq, (tau1, tau2), period_s)
    return Run.from_rows(rows)


def _cycles(controller: Controller, trajectory: Trajectory, duration_s: float, period_s: float) -> int:
    """The number of control periods in ``duration_s``, for a law and a reference in one space.

    Raises
    ------
    TrajectoryError
        When the trajectory's space is not the controller's, or the run is shorter than a period.
    """
    if controller.space != trajectory.space:
        raise TrajectoryError(
            f"controller {controller.name} works in {controller.space} space but trajectory "
            f"{trajectory.name} is in {trajectory.space} space"
        )
    cycles = int(round(duration_s / period_s))
    if cycles < 1:
        raise TrajectoryError(f"duration {duration_s} s is shorter than one control period ({period_s} s)")
    return cycles


def _stopped(t_s: float, cycle: int, why: object) -> SimulationError:
    """The error that stops a run at ``t_s`` [s], cycle ``cycle``, saying why."""
    return SimulationError(f"stopped at t = {t_s:.4f} s (cycle {cycle}): {why}", cycle)
