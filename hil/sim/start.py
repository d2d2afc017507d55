"""Start states and the pre-run check of a trajectory against the arm's reachable workspace."""

from __future__ import annotations

import math

from hil.trajectories.base import OPERATIONAL, Trajectory, Vec2
from plant_emulator.models.two_link import KinematicsError, TwoLinkArm

#: How often the trajectory is checked before a run [s].
CHECK_STEP_S = 0.001


class TrajectoryError(ValueError):
    """The trajectory cannot be run on this arm (out of reach or near a singularity)."""


def start_state(arm: TwoLinkArm, trajectory: Trajectory, start: str) -> tuple[Vec2, Vec2]:
    """Initial (q [rad], q̇ [rad/s]), at rest.

    Parameters
    ----------
    start
        ``on-trajectory``: at the first point of the trajectory (inverse kinematics of x_d(0) in
        operational space, q_d(0) in joint space); ``hanging``: q = 0 (the CICESE arm hanging
        down); or ``Q1,Q2``: explicit joint angles [rad].
    """
    if start == "on-trajectory":
        first = trajectory.sample(0.0).pos
        q = arm.inverse_kinematics(first) if trajectory.space == OPERATIONAL else first
    elif start == "hanging":
        q = (0.0, 0.0)
    else:
        try:
            q1, q2 = (float(v) for v in start.split(","))
        except ValueError:
            raise ValueError(
                f"start must be on-trajectory, hanging or Q1,Q2 in radians; got {start!r}"
            ) from None
        q = (q1, q2)
    return (q[0], q[1]), (0.0, 0.0)


def check_reachable(arm: TwoLinkArm, trajectory: Trajectory, min_sin_q2: float, duration_s: float) -> None:
    """Refuse an operational-space trajectory that leaves the reachable annulus or comes near a
    singularity (|sin q2| < ``min_sin_q2`` on the elbow branch in use), naming time and point.

    Joint-space trajectories are checked for finite values only: a joint-space law never
    inverts the Jacobian.

    Raises
    ------
    TrajectoryError
    """
    steps = int(round(duration_s / CHECK_STEP_S))
    for k in range(steps + 1):
        t = k * CHECK_STEP_S
        ref = trajectory.sample(t)
        if not all(math.isfinite(v) for v in (*ref.pos, *ref.vel, *ref.acc)):
            raise TrajectoryError(f"trajectory {trajectory.name} is not finite at t = {t:.3f} s: {ref}")
        if trajectory.space != OPERATIONAL:
            continue
        try:
            q = arm.inverse_kinematics(ref.pos)
        except KinematicsError as error:
            raise TrajectoryError(f"trajectory {trajectory.name} at t = {t:.3f} s: {error}") from None
        if abs(math.sin(q[1])) < min_sin_q2:
            raise TrajectoryError(
                f"trajectory {trajectory.name} at t = {t:.3f} s passes near a singularity at "
                f"({ref.pos[0]:.4f}, {ref.pos[1]:.4f}) m: |sin q2| = {abs(math.sin(q[1])):.3f} "
                f"< {min_sin_q2}"
            )
