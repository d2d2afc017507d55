"""Each law against the matrix formula of its paper, written here with numpy."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hil.control import NonFiniteInputError, PairingError, load_controller
from hil.control.base import SingularConfigurationError
from hil.control.joint import DEG_PER_RAD
from hil.trajectories import Reference
from hil_common.robots import load_robot

RNG = np.random.default_rng(7)


def _random_operational_case(robot):
    """A state near the paper's workspace and a reference close to it."""
    angle = RNG.uniform(0.1, 1.4)
    radius = RNG.uniform(0.32, 0.47)
    q = robot.arm.inverse_kinematics((radius * math.cos(angle), radius * math.sin(angle)))
    q = (q[0] + RNG.normal(0, 0.01), q[1] + RNG.normal(0, 0.01))
    dq = tuple(RNG.normal(0, 0.5, 2))
    x = robot.arm.forward_kinematics(q)
    ref = Reference(
        tuple(np.add(x, RNG.normal(0, 0.005, 2))), tuple(RNG.normal(0, 0.1, 2)), tuple(RNG.normal(0, 1.0, 2))
    )
    return q, dq, ref


def _matrices(robot, q, dq):
    arm = robot.arm
    jac = np.array(arm.jacobian(q))
    x = np.array(arm.forward_kinematics(q))
    return jac, x, jac @ np.array(dq), np.array(arm.inertia(q))


def test_pd_is_eq8(scara):
    controller = load_controller("pd", scara)
    for _ in range(50):
        q, dq, ref = _random_operational_case(scara)
        jac, x, xdot, _ = _matrices(scara, q, dq)
        expected = jac.T @ (20000.0 * (np.array(ref.pos) - x) + 200.0 * (np.array(ref.vel) - xdot))
        tau, memory = controller.torque(q, dq, ref)
        assert memory is None
        np.testing.assert_allclose(tau, expected, rtol=1e-12, atol=1e-9)


def test_pd_mbt_is_eq11_with_seed_notes_xr(scara):
    controller = load_controller("pd-mbt", scara)
    kp, kd = 100.0, 200.0
    for _ in range(50):
        q, dq, ref = _random_operational_case(scara)
        jac, x, xdot, inertia = _matrices(scara, q, dq)
        e, de = np.array(ref.pos) - x, np.array(ref.vel) - xdot
        sigma = de + kp * e
        xr_dd = np.array(ref.acc) + kp * (np.array(ref.vel) - xdot)  # SEED_NOTES 000-3
        expected = jac.T @ (kd * sigma) + inertia @ np.linalg.solve(jac, xr_dd)
        tau, _ = controller.torque(q, dq, ref)
        np.testing.assert_allclose(tau, expected, rtol=1e-10, atol=1e-9)


def test_slotine_li_is_eq10_with_all_of_eq2s_terms(scara):
    """τ = Jᵀ (kd σ + B̄ ẍ_r + C̄ ẋ_r + F̄ ẋ_r) with the operational-space terms of Eq. (2)."""
    controller = load_controller("slotine-li", scara)
    arm = scara.arm
    kp, kd = 100.0, 200.0
    friction = np.diag(arm.coefficients.viscous_friction_nms_per_rad)
    for _ in range(50):
        q, dq, ref = _random_operational_case(scara)
        jac, x, xdot, inertia = _matrices(scara, q, dq)
        jinv = np.linalg.inv(jac)
        jdot = np.array(arm.jacobian_derivative(q, dq))
        coriolis = np.array(arm.coriolis(q, dq))
        b_bar = jinv.T @ inertia @ jinv
        c_bar = jinv.T @ (coriolis @ jinv - inertia @ jinv @ jdot @ jinv)
        f_bar = jinv.T @ friction @ jinv
        e, de = np.array(ref.pos) - x, np.array(ref.vel) - xdot
        xr_dot = np.array(ref.vel) + kp * e
        xr_dd = np.array(ref.acc) + kp * (np.array(ref.vel) - xdot)
        expected = jac.T @ (kd * (de + kp * e) + b_bar @ xr_dd + c_bar @ xr_dot + f_bar @ xr_dot)
        tau, _ = controller.torque(q, dq, ref)
        np.testing.assert_allclose(tau, expected, rtol=1e-9, atol=1e-8)


@pytest.mark.parametrize("name", ["pd-fm-accurate", "pd-fm-lowcost"])
def test_pd_fm_is_close_to_pd_mbt_inside_the_workspace(scara, name):
    """Eq. (12) replaces Jᵀ and B·J⁻¹ by maps: on the workspace it must stay near Eq. (11)."""
    fuzzy = load_controller(name, scara)
    exact = load_controller("pd-mbt", scara)
    gaps, scales = [], []
    for _ in range(200):
        q, dq, ref = _random_operational_case(scara)
        tau_fm, _ = fuzzy.torque(q, dq, ref)
        tau_mbt, _ = exact.torque(q, dq, ref)
        gaps.append(np.subtract(tau_fm, tau_mbt))
        scales.append(np.abs(tau_mbt))
    relative = np.linalg.norm(gaps) / np.linalg.norm(scales)
    limit = 0.1 if name == "pd-fm-accurate" else 0.4
    assert relative < limit, f"{name}: torque differs from pd-mbt by {relative:.1%}"


def test_pd_ff_is_eq11(cicese):
    controller = load_controller("pd-ff", cicese)
    arm = cicese.arm
    kp, kv = np.diag([70.7137, 41.7283]), np.diag([11.1162, 4.377])
    fv = np.diag([2.288, 0.175])
    for _ in range(50):
        q, dq = tuple(RNG.uniform(-3, 3, 2)), tuple(RNG.normal(0, 2, 2))
        ref = Reference(tuple(RNG.uniform(-3, 3, 2)), tuple(RNG.normal(0, 2, 2)), tuple(RNG.normal(0, 5, 2)))
        qd, vd, ad = (np.array(v) for v in ref)
        expected = (
            kp @ (qd - q)
            + kv @ (vd - dq)
            + np.array(arm.inertia(ref.pos)) @ ad
            + np.array(arm.coriolis(ref.pos, ref.vel)) @ vd
            + np.array(arm.gravity(ref.pos))
            + fv @ vd
        )
        tau, _ = controller.torque(q, dq, ref)
        np.testing.assert_allclose(tau, expected, rtol=1e-12, atol=1e-9)


def test_sfc_ff_feeds_degrees_to_the_sectorial_map(cicese):
    """At zero velocity error and a small position error, φ is Y1/P1 per degree (bilinear core)."""
    controller = load_controller("sfc-ff", cicese)
    pdff = load_controller("pd-ff", cicese)
    ref = Reference((1.0, 0.5), (0.0, 0.0), (0.0, 0.0))
    small_deg = 1.0
    q = (1.0 - small_deg / DEG_PER_RAD, 0.5 - small_deg / DEG_PER_RAD)
    tau_sfc, _ = controller.torque(q, (0.0, 0.0), ref)
    tau_ff = np.subtract(
        pdff.torque(q, (0.0, 0.0), ref)[0], [70.7137 * small_deg / DEG_PER_RAD, 41.7283 * small_deg / DEG_PER_RAD]
    )
    np.testing.assert_allclose(np.subtract(tau_sfc, tau_ff), [82.29 / 6.518, 15.0 / 5.982], rtol=1e-9)


@pytest.mark.parametrize("name", ["pd-mbt", "slotine-li"])
def test_laws_that_invert_the_jacobian_refuse_a_singular_arm(scara, name):
    controller = load_controller(name, scara)
    ref = Reference((0.5, 0.0), (0.0, 0.0), (0.0, 0.0))
    with pytest.raises(SingularConfigurationError):
        controller.torque((0.0, 0.0), (0.0, 0.0), ref)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("name", ["pd", "pd-mbt", "pd-fm-lowcost"])
def test_non_finite_state_raises_typed_error(scara, name, bad):
    controller = load_controller(name, scara)
    q, dq, ref = _random_operational_case(scara)
    with pytest.raises(NonFiniteInputError):
        controller.torque((q[0], bad), dq, ref)
    with pytest.raises(NonFiniteInputError):
        controller.torque(q, dq, Reference(ref.pos, ref.vel, (bad, 0.0)))


@pytest.mark.parametrize("name", ["pd-ff", "sfc-ff"])
def test_non_finite_reference_raises_typed_error_joint(cicese, name):
    controller = load_controller(name, cicese)
    with pytest.raises(NonFiniteInputError):
        controller.torque((0.0, 0.0), (0.0, math.nan), Reference((0.0, 0.0), (0.0, 0.0), (0.0, 0.0)))


@pytest.mark.parametrize(
    "robot_name, controller_name, hint",
    [
        ("cicese", "pd", "kp_n_per_m"),
        ("cicese", "pd-fm-lowcost", "hil fit-maps"),
        ("scara", "sfc-ff", "[sfc]"),
        ("scara", "pd-ff", "kp_nm_per_rad"),
    ],
)
def test_pairing_without_gains_or_maps_is_refused_with_a_way_out(robot_name, controller_name, hint):
    robot = load_robot(robot_name)
    with pytest.raises(PairingError) as caught:
        load_controller(controller_name, robot)
    message = str(caught.value)
    assert robot_name in message and hint in message


def test_unknown_controller_lists_the_available_ones(scara):
    with pytest.raises(PairingError, match="pd-mbt"):
        load_controller("no-such-law", scara)
