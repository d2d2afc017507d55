"""The approach to a trajectory's first point: limits respected, continuous velocity and
acceleration, both joints synchronised, exactly at the target and at rest at the end; the
operational-space form is the forward kinematics of the joint move."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.trajectories import load_trajectory
from hil.trajectories.approach import (
    ApproachError,
    JointApproach,
    OperationalApproach,
    approach_target,
    plan_approach,
    plan_joint_approach,
)
from hil_common.robots import load_robot

SPEED, ACCEL = (1.0, 1.5), (2.0, 4.0)


def sampled(move: JointApproach, step_s: float = 1e-4) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    t = np.arange(0.0, move.duration_s + 10 * step_s, step_s)
    refs = [move.sample(float(ti)) for ti in t]
    return t, np.array([r.pos for r in refs]), np.array([r.vel for r in refs]), np.array([r.acc for r in refs])


@pytest.mark.parametrize(
    ("start", "target"),
    [
        ((2.8, -2.4), (0.6936, -1.3523)),  # far, joint 1 speed-limited (a cruise)
        ((0.70, -1.30), (0.6936, -1.3523)),  # short: acceleration-limited, no cruise
        ((0.0, 0.0), (math.pi / 2, math.pi / 2)),  # the CICESE arm hanging, to q_d(0)
        ((1.0, 2.0), (1.0, -1.0)),
    ],  # one joint still
)
def test_limits_continuity_and_the_end(start, target):
    move = plan_joint_approach(start, target, SPEED, ACCEL)
    t, q, dq, ddq = sampled(move)
    for j in (0, 1):
        assert np.max(np.abs(dq[:, j])) <= SPEED[j] * (1 + 1e-12)
        assert np.max(np.abs(ddq[:, j])) <= ACCEL[j] * (1 + 1e-12)
    # one joint at its limit: the fastest move of this shape
    assert max(
        max(p / s for p, s in zip(move.peak_speed_rad_s, SPEED)),
        max(p / a for p, a in zip(move.peak_accel_rad_s2, ACCEL)),
    ) == pytest.approx(1.0)
    # velocity and acceleration continuous: steps over 0.1 ms bounded by the jerk π·A/T_a
    step = t[1] - t[0]
    assert np.max(np.abs(np.diff(dq, axis=0))) <= max(ACCEL) * step * 1.001
    jerk = math.pi * move.path_accel_per_s2 / move.ramp_s * max(abs(b - a) for a, b in zip(start, target))
    assert np.max(np.abs(np.diff(ddq, axis=0))) <= jerk * step * 1.001
    # the velocity is the derivative of the position (central differences)
    assert np.max(np.abs((q[2:] - q[:-2]) / (2 * step) - dq[1:-1])) < 1e-6
    # at rest at the start, exactly at the target and at rest from the end on
    assert move.sample(0.0) == (start, (0.0, 0.0), (0.0, 0.0))
    end = move.sample(move.duration_s)
    assert end.pos == target and end.vel == (0.0, 0.0) and end.acc == (0.0, 0.0)
    # synchronised: both joints on one straight line in joint space
    s = np.array([move.path(float(ti))[0] for ti in t])
    assert np.allclose(q, np.array(start) + np.outer(s, np.subtract(target, start)), atol=1e-12)
    assert np.all(np.diff(s) >= -1e-15)  # never back


def test_a_move_of_zero_length_is_empty():
    move = plan_joint_approach((0.5, -1.0), (0.5, -1.0), SPEED, ACCEL)
    assert move.duration_s == 0.0 and move.sample(0.0) == ((0.5, -1.0), (0.0, 0.0), (0.0, 0.0))


@pytest.mark.parametrize("bad", [(0.0, 1.0), (math.nan, 1.0), (-1.0, 1.0), (math.inf, 1.0)])
def test_limits_that_give_no_profile_are_refused(bad):
    with pytest.raises(ApproachError):
        plan_joint_approach((0.0, 0.0), (1.0, 1.0), bad, ACCEL)


@settings(max_examples=200, derandomize=True, database=None, deadline=None)
@given(
    st.tuples(*[st.floats(-4.0, 6.0)] * 4),
    st.tuples(*[st.floats(0.05, 5.0)] * 4),
)
def test_any_move_respects_its_limits_and_ends_at_the_target(angles, limits):
    start, target = angles[:2], angles[2:]
    speed, accel = limits[:2], limits[2:]
    move = plan_joint_approach(start, target, speed, accel)
    for j in (0, 1):
        assert move.peak_speed_rad_s[j] <= speed[j] * (1 + 1e-9)
        assert move.peak_accel_rad_s2[j] <= accel[j] * (1 + 1e-9)
    for fraction in (0.1, 0.3, 0.5, 0.7, 0.9):
        r = move.sample(fraction * move.duration_s)
        for j in (0, 1):
            assert abs(r.vel[j]) <= speed[j] * (1 + 1e-9) and abs(r.acc[j]) <= accel[j] * (1 + 1e-9)
    assert move.sample(move.duration_s).pos == target


def test_the_operational_form_is_the_kinematics_of_the_joint_move():
    robot = load_robot("scara")
    trajectory = load_trajectory(robot.trajectory)
    arm = robot.arm
    move = plan_approach(arm, trajectory, (2.8, -2.4), SPEED, ACCEL)
    assert isinstance(move, OperationalApproach)
    target = approach_target(arm, trajectory)
    assert target[1] < 0  # the elbow-right branch of paper 000 (SEED_NOTES 000-2)
    assert move.sample(move.duration_s).pos == pytest.approx(trajectory.sample(0.0).pos, abs=1e-12)
    step = 1e-5
    for t in (0.3, 1.0, 1.7, 2.5):
        x = [np.array(move.sample(t + d * step).pos) for d in (-1, 0, 1)]
        r = move.sample(t)
        q = move.joint.sample(t).pos
        assert r.pos == arm.forward_kinematics(q)
        assert np.allclose((x[2] - x[0]) / (2 * step), r.vel, atol=1e-7)
        assert np.allclose((x[2] - 2 * x[1] + x[0]) / step**2, r.acc, atol=1e-3)


def test_the_joint_space_target_is_q_d_of_zero():
    robot = load_robot("cicese")
    trajectory = load_trajectory(robot.trajectory)
    assert approach_target(robot.arm, trajectory) == trajectory.sample(0.0).pos
    assert isinstance(plan_approach(robot.arm, trajectory, (0.0, 0.0), SPEED, ACCEL), JointApproach)
