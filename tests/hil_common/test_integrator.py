"""The fixed-step RK4 integrator under zero-order-hold torque, against scipy's solve_ivp."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from hil_common.models import Rk4Integrator, TwoLinkArm
from hil_common.robots import Robot, load_robot

# Both arms meet the 1e-8 rad target with their configured substeps. The CICESE arm is the
# harder one: every zero crossing of a joint velocity runs through the Coulomb smoothing
# tanh(q̇ / v_c), and RK4 must resolve it. With v_c = 0.01 rad/s this needed 36–40 substeps
# per 2.5 ms period; with the configured v_c = 0.05 rad/s, 12 pass (8 give 1.3e-8) and 16 are set.
# Torque amplitudes [N·m] of the test profile: enough to swing each arm through about a radian.
TORQUE_AMPLITUDE_NM = {"scara": (60.0, 30.0), "cicese": (60.0, 8.0)}


def zoh_torque(robot: Robot, k: int) -> tuple[float, float]:
    """Torque held over control period k: two sines per joint sampled at t_k = k·T."""
    a1, a2 = TORQUE_AMPLITUDE_NM[robot.name]
    t = k * robot.control_period_s
    return (
        a1 * (math.sin(2 * math.pi * 1.5 * t) + 0.3 * math.sin(2 * math.pi * 7.0 * t)),
        a2 * (math.cos(2 * math.pi * 2.0 * t) + 0.3 * math.sin(2 * math.pi * 11.0 * t)),
    )


def reference_step(arm: TwoLinkArm, state: np.ndarray, tau: tuple[float, float], dt_s: float) -> np.ndarray:
    """One held-torque period by DOP853 at rtol = atol = 1e-12."""

    def rhs(_t: float, s: np.ndarray) -> list[float]:
        ddq = arm.forward_dynamics((s[0], s[1]), (s[2], s[3]), tau)
        return [s[2], s[3], ddq[0], ddq[1]]

    solution = solve_ivp(rhs, (0.0, dt_s), state, method="DOP853", rtol=1e-12, atol=1e-12)
    assert solution.success
    return solution.y[:, -1]


def start_state(robot: Robot) -> tuple[tuple[float, float], tuple[float, float]]:
    # SCARA: an elbow-right pose inside the workspace; CICESE: at rest hanging (SEED_NOTES 001-5).
    return ((0.3, -0.8) if robot.name == "scara" else (0.0, 0.0)), (0.0, 0.0)


def test_rk4_matches_solve_ivp_under_zero_order_hold(robot: Robot) -> None:
    substeps = robot.integrator_substeps
    period = robot.control_period_s
    integrator = Rk4Integrator(robot.arm, substeps)
    q, dq = start_state(robot)
    reference = np.array([*q, *dq], dtype=float)
    q_error, q_seen = 0.0, [np.array(q)]
    for k in range(round(1.0 / period)):
        tau = zoh_torque(robot, k)
        q, dq = integrator.step(q, dq, tau, period)
        reference = reference_step(robot.arm, reference, tau, period)
        q_error = max(q_error, abs(q[0] - reference[0]), abs(q[1] - reference[1]))
        q_seen.append(reference[:2].copy())
    travel = np.ptp(np.array(q_seen), axis=0)
    assert travel.min() > 0.6, f"the arm should move substantially, joint ranges {travel} rad"
    assert q_error <= 1e-8, f"max |q error| {q_error:.3e} rad with {substeps} substeps"


def test_rk4_is_fourth_order() -> None:
    """Halving the step divides the one-period error by ≈ 16 (smooth SCARA, large step)."""
    robot = load_robot("scara")
    q, dq, tau, dt = (0.3, -0.8), (3.0, -4.0), (100.0, -50.0), 0.02
    exact = reference_step(robot.arm, np.array([*q, *dq]), tau, dt)
    errors = []
    for substeps in (1, 2, 4, 8):
        q1, dq1 = Rk4Integrator(robot.arm, substeps).step(q, dq, tau, dt)
        errors.append(np.abs(np.array([*q1, *dq1]) - exact).max())
    assert errors[-1] > 1e-9  # well above the reference's own error
    for coarse, fine in zip(errors, errors[1:]):
        assert 14.0 < coarse / fine < 19.0  # measured 17.5, 16.7, 16.4


def test_substeps_are_equal_rk4_steps(robot: Robot) -> None:
    """step(dt, n substeps) is n steps of dt/n with one substep each."""
    q, dq, tau, dt, n = (0.4, -0.9), (1.0, 2.0), (5.0, -1.0), robot.control_period_s, 4
    split = Rk4Integrator(robot.arm, n).step(q, dq, tau, dt)
    single = Rk4Integrator(robot.arm, 1)
    qs, dqs = q, dq
    for _ in range(n):
        qs, dqs = single.step(qs, dqs, tau, dt / n)
    np.testing.assert_allclose(np.array(split).ravel(), np.array((qs, dqs)).ravel(), rtol=0, atol=1e-14)


def test_rest_at_an_equilibrium_stays_at_rest(robot: Robot) -> None:
    # SCARA: anywhere (no gravity); CICESE: hanging straight down.
    integrator = Rk4Integrator(robot.arm, robot.integrator_substeps)
    q, dq = ((0.3, -0.8) if robot.name == "scara" else (0.0, 0.0)), (0.0, 0.0)
    for _ in range(100):
        q, dq = integrator.step(q, dq, (0.0, 0.0), robot.control_period_s)
    assert q == pytest.approx((0.3, -0.8) if robot.name == "scara" else (0.0, 0.0), abs=1e-15)
    assert dq == pytest.approx((0.0, 0.0), abs=1e-15)


def test_substeps_must_be_positive() -> None:
    with pytest.raises(ValueError, match="substeps"):
        Rk4Integrator(load_robot("scara").arm, 0)
