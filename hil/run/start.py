"""Start states, and the checks made before a run: the trajectory stays reachable, away from
singularities and inside the workspace of the fuzzy maps the controller reads."""

from __future__ import annotations

import math
from typing import Sequence

from hil.fuzzy.maps import FuzzyMatrixMap
from hil.trajectories.base import OPERATIONAL, Trajectory, Vec2
from hil_common.models.two_link import KinematicsError, TwoLinkArm

#: How often the trajectory is checked before a run [s].
CHECK_STEP_S = 0.001


class TrajectoryError(ValueError):
    """The trajectory or start cannot be run (out of reach, near a singularity, outside a map)."""


class StartError(ValueError):
    """A start state that cannot be parsed."""


def start_state(arm: TwoLinkArm, trajectory: Trajectory, start: str) -> tuple[Vec2, Vec2]:
    """Initial state at rest.

    Parameters
    ----------
    arm
        The arm (for the inverse kinematics of an operational-space start).
    trajectory
        The trajectory to start on.
    start
        ``on-trajectory``: at the first point of the trajectory (inverse kinematics of x_d(0) in
        operational space, q_d(0) in joint space); ``hanging``: q = 0 (the CICESE arm hanging
        down); or ``Q1,Q2``: explicit joint angles [rad].

    Returns
    -------
    q [rad], q̇ [rad/s]
        q̇ is zero.

    Raises
    ------
    StartError
        When ``start`` is none of the above.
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
            raise StartError(f"start must be on-trajectory, hanging or Q1,Q2 in radians; got {start!r}") from None
        if not (math.isfinite(q1) and math.isfinite(q2)):
            raise StartError(f"start angles must be finite; got {start!r}")
        q = (q1, q2)
    return (q[0], q[1]), (0.0, 0.0)


def check_start(arm: TwoLinkArm, trajectory: Trajectory, q0: Vec2, min_abs_sin_q2: float) -> None:
    """Refuse to start an operational-space run at or near a singularity (J⁻¹ undefined).

    Raises
    ------
    TrajectoryError
    """
    if trajectory.space == OPERATIONAL and abs(math.sin(q0[1])) < min_abs_sin_q2:
        raise TrajectoryError(
            f"start q = ({q0[0]:.4f}, {q0[1]:.4f}) rad is near a singularity: |sin q2| = "
            f"{abs(math.sin(q0[1])):.3f} < {min_abs_sin_q2}; operational-space laws need J⁻¹"
        )


def check_reachable(
    arm: TwoLinkArm,
    trajectory: Trajectory,
    min_abs_sin_q2: float,
    duration_s: float,
    maps: Sequence[FuzzyMatrixMap] = (),
) -> None:
    """Refuse an operational-space trajectory that leaves the reachable annulus, comes near a
    singularity (|sin q2| < ``min_abs_sin_q2`` on the elbow branch in use) or leaves the
    workspace of one of ``maps``; the message names the time and the point.

    Joint-space trajectories are checked for finite values only: a joint-space law never
    inverts the Jacobian.

    Parameters
    ----------
    arm
        The arm.
    trajectory
        The trajectory, sampled every :data:`CHECK_STEP_S` over ``duration_s`` [s].
    min_abs_sin_q2
        Singularity margin (|det J| = l1 l2 |sin q2|).
    duration_s
        How much of the trajectory will run [s].
    maps
        Fuzzy maps the controller reads; x_d must stay inside each one's workspace.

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
        where = f"trajectory {trajectory.name} at t = {t:.3f} s, ({ref.pos[0]:.4f}, {ref.pos[1]:.4f}) m"
        try:
            q = arm.inverse_kinematics(ref.pos)
        except KinematicsError as error:
            raise TrajectoryError(f"trajectory {trajectory.name} at t = {t:.3f} s: {error}") from None
        if abs(math.sin(q[1])) < min_abs_sin_q2:
            raise TrajectoryError(
                f"{where} passes near a singularity: |sin q2| = {abs(math.sin(q[1])):.3f} < {min_abs_sin_q2}"
            )
        angle, radius = math.atan2(ref.pos[1], ref.pos[0]), math.hypot(ref.pos[0], ref.pos[1])
        for fuzzy_map in maps:
            if not fuzzy_map.workspace.contains(angle, radius):
                ws = fuzzy_map.workspace
                raise TrajectoryError(
                    f"{where} leaves the workspace of the {fuzzy_map.matrix} map ({fuzzy_map.source}): "
                    f"angle {angle:.3f} rad, radius {radius:.4f} m outside {ws.angle_min_rad:.3f}..{ws.angle_max_rad:.3f} "
                    f"rad, {ws.radius_min_m:.3f}..{ws.radius_max_m:.3f} m"
                )
