"""The move to a trajectory's first point from wherever the arm is: a joint-space approach.

A real controller does not start a trajectory from a pose far from its first point (the error
is then a step, and the law's first torque is a blow at the torque limit). It first moves the
arm there: a straight line in joint space from the measured pose q0 to the target q1 (q_d(0),
or the inverse kinematics of x_d(0) for an operational-space trajectory, on the elbow branch
of the arm: q2 < 0 on the SCARA, SEED_NOTES 000-2), synchronised so that both joints start
and arrive together.

The path parameter s(t) ∈ [0, 1] follows a trapezoidal velocity profile whose acceleration
phases are raised cosines, a(t) = (A/2)(1 − cos(2π t/T_a)): velocity *and* acceleration are
continuous and zero at both ends, the jerk is bounded by π·A/T_a, and the profile is the
fastest of its shape under the limits: the peak path velocity V and acceleration A are the
largest that keep every joint within its speed and acceleration limit (|Δq_j|·V ≤ v_j,
|Δq_j|·A ≤ a_j). With T_a = 2V/A a ramp covers V·T_a/2 of the path; when the two ramps would
cover more than the whole path, V drops to √(A/2) and there is no cruise.

Straight lines in joint space keep a box of joint limits (the supervisor's position limits)
and, on a two-link arm whose q2 moves monotonically within (−π, 0) or (0, π), the end
effector's distance from the base (it depends on q2 alone) between its values at the ends.

This module is pure: math only, plus the arm's kinematics for the operational-space form.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

from hil.trajectories.base import OPERATIONAL, Reference, Trajectory, Vec2
from hil_common.models.two_link import TwoLinkArm


class ApproachError(ValueError):
    """Limits that cannot give a profile (not finite, not positive)."""


@dataclass(frozen=True)
class JointApproach:
    """A synchronised, speed- and acceleration-limited joint-space move from rest to rest.

    Attributes
    ----------
    start_rad, target_rad
        q0 and q1 [rad], per joint.
    ramp_s
        Length T_a of each acceleration phase [s] (0 for a move of zero length).
    cruise_s
        Length of the constant-velocity phase between them [s].
    path_speed_per_s
        Peak path velocity V [1/s]: joint j peaks at |Δq_j|·V [rad/s].
    path_accel_per_s2
        Peak path acceleration A [1/s²]: joint j peaks at |Δq_j|·A [rad/s²].
    """

    start_rad: Vec2
    target_rad: Vec2
    ramp_s: float
    cruise_s: float
    path_speed_per_s: float
    path_accel_per_s2: float

    @property
    def duration_s(self) -> float:
        """Length of the move [s]."""
        return 2.0 * self.ramp_s + self.cruise_s

    @property
    def peak_speed_rad_s(self) -> Vec2:
        """The largest joint speeds of the move [rad/s], per joint."""
        v = self.path_speed_per_s
        return (abs(self.target_rad[0] - self.start_rad[0]) * v, abs(self.target_rad[1] - self.start_rad[1]) * v)

    @property
    def peak_accel_rad_s2(self) -> Vec2:
        """The largest joint accelerations of the move [rad/s²], per joint."""
        a = self.path_accel_per_s2
        return (abs(self.target_rad[0] - self.start_rad[0]) * a, abs(self.target_rad[1] - self.start_rad[1]) * a)

    def path(self, t_s: float) -> tuple[float, float, float]:
        """s, ṡ [1/s], s̈ [1/s²] of the path parameter at ``t_s`` [s] (clamped to the move)."""
        ramp, total = self.ramp_s, self.duration_s
        if t_s <= 0.0 or total <= 0.0:
            return 0.0, 0.0, 0.0
        if t_s >= total:
            return 1.0, 0.0, 0.0
        if t_s < ramp:
            return self._ramp(t_s)
        if t_s <= ramp + self.cruise_s:
            v = self.path_speed_per_s
            return 0.5 * v * ramp + v * (t_s - ramp), v, 0.0
        s, ds, dds = self._ramp(total - t_s)  # the deceleration mirrors the acceleration
        return 1.0 - s, ds, -dds

    def _ramp(self, t_s: float) -> tuple[float, float, float]:
        a, w = self.path_accel_per_s2, 2.0 * math.pi / self.ramp_s
        c = math.cos(w * t_s)
        return (
            0.5 * a * (0.5 * t_s * t_s + (c - 1.0) / (w * w)),
            0.5 * a * (t_s - math.sin(w * t_s) / w),
            0.5 * a * (1.0 - c),
        )

    def sample(self, t_s: float) -> Reference:
        """q, q̇ [rad/s], q̈ [rad/s²] of the move at ``t_s`` [s]: q0 at rest before it starts,
        exactly q1 at rest from its end on."""
        if t_s >= self.duration_s:
            return Reference(self.target_rad, (0.0, 0.0), (0.0, 0.0))
        s, ds, dds = self.path(t_s)
        q0, q1 = self.start_rad, self.target_rad
        d1, d2 = q1[0] - q0[0], q1[1] - q0[1]
        return Reference((q0[0] + d1 * s, q0[1] + d2 * s), (d1 * ds, d2 * ds), (d1 * dds, d2 * dds))


def plan_joint_approach(
    start_rad: Sequence[float],
    target_rad: Sequence[float],
    max_speed_rad_s: Sequence[float],
    max_accel_rad_s2: Sequence[float],
) -> JointApproach:
    """The fastest raised-cosine trapezoidal move from ``start_rad`` to ``target_rad``.

    Parameters
    ----------
    start_rad, target_rad
        (2,) q0 and q1 [rad].
    max_speed_rad_s, max_accel_rad_s2
        (2,) per-joint limits [rad/s], [rad/s²], positive.

    Raises
    ------
    ApproachError
        A limit or angle that is not finite, or a limit not positive.
    """
    q0, q1 = (float(start_rad[0]), float(start_rad[1])), (float(target_rad[0]), float(target_rad[1]))
    limits = (*max_speed_rad_s, *max_accel_rad_s2)
    if not all(math.isfinite(v) for v in (*q0, *q1)):
        raise ApproachError(f"approach from {q0} to {q1} rad: angles must be finite")
    if not all(math.isfinite(v) and v > 0.0 for v in limits):
        raise ApproachError(f"approach limits must be finite and positive, got {list(limits)}")
    deltas = (abs(q1[0] - q0[0]), abs(q1[1] - q0[1]))
    if max(deltas) == 0.0:
        return JointApproach(q0, q1, 0.0, 0.0, 0.0, 0.0)
    speed = min(max_speed_rad_s[j] / deltas[j] for j in (0, 1) if deltas[j] > 0.0)
    accel = min(max_accel_rad_s2[j] / deltas[j] for j in (0, 1) if deltas[j] > 0.0)
    if 2.0 * speed * speed / accel >= 1.0:  # the two ramps alone would overshoot: no cruise
        speed = math.sqrt(0.5 * accel)
        cruise = 0.0
    else:
        cruise = (1.0 - 2.0 * speed * speed / accel) / speed
    return JointApproach(q0, q1, 2.0 * speed / accel, cruise, speed, accel)


@dataclass(frozen=True)
class OperationalApproach:
    """A joint-space approach seen by an operational-space law: x = FK(q(t)), ẋ = J·q̇,
    ẍ = J·q̈ + J̇·q̇.

    Attributes
    ----------
    joint
        The joint-space move.
    arm
        The arm's kinematics.
    """

    joint: JointApproach
    arm: TwoLinkArm

    @property
    def duration_s(self) -> float:
        """Length of the move [s]."""
        return self.joint.duration_s

    def sample(self, t_s: float) -> Reference:
        """x [m], ẋ [m/s], ẍ [m/s²] at ``t_s`` [s]."""
        q, dq, ddq = self.joint.sample(t_s)
        jac = self.arm.jacobian(q)
        jdot = self.arm.jacobian_derivative(q, dq)
        vel = (jac[0][0] * dq[0] + jac[0][1] * dq[1], jac[1][0] * dq[0] + jac[1][1] * dq[1])
        acc = (
            jac[0][0] * ddq[0] + jac[0][1] * ddq[1] + jdot[0][0] * dq[0] + jdot[0][1] * dq[1],
            jac[1][0] * ddq[0] + jac[1][1] * ddq[1] + jdot[1][0] * dq[0] + jdot[1][1] * dq[1],
        )
        return Reference(self.arm.forward_kinematics(q), vel, acc)


def approach_target(arm: TwoLinkArm, trajectory: Trajectory) -> Vec2:
    """The joint angles of the trajectory's first point [rad]: q_d(0), or the inverse
    kinematics of x_d(0) on the arm's elbow branch.

    Raises
    ------
    KinematicsError
        x_d(0) out of reach.
    """
    first = trajectory.sample(0.0).pos
    q = arm.inverse_kinematics(first) if trajectory.space == OPERATIONAL else first
    return (float(q[0]), float(q[1]))


def plan_approach(
    arm: TwoLinkArm,
    trajectory: Trajectory,
    start_rad: Sequence[float],
    max_speed_rad_s: Sequence[float],
    max_accel_rad_s2: Sequence[float],
) -> JointApproach | OperationalApproach:
    """The approach from ``start_rad`` to the first point of ``trajectory``, in the
    trajectory's space (:class:`JointApproach` or :class:`OperationalApproach`).

    Raises
    ------
    ApproachError, KinematicsError
    """
    joint = plan_joint_approach(start_rad, approach_target(arm, trajectory), max_speed_rad_s, max_accel_rad_s2)
    return OperationalApproach(joint, arm) if trajectory.space == OPERATIONAL else joint
