"""Kinematics and dynamics of the two arm models against the papers' printed formulas.

The paper formulas are written out again here from the raw TOML numbers (not from the model's
lumped coefficients), so a wrong coefficient in ``scara.py`` / ``cicese.py`` shows up.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib

import numpy as np
import pytest

from hil_common.models import KinematicsError, Rk4Integrator, TwoLinkArm, cicese, scara
from hil_common.robots import Robot, load_robot


def raw_parameters(robot: Robot) -> dict[str, float]:
    """The ``[parameters]`` table of the robot's TOML file, read directly."""
    with robot.path.open("rb") as handle:
        return tomllib.load(handle)["parameters"]


def random_states(seed: int, count: int) -> list[tuple[tuple[float, float], tuple[float, float]]]:
    """(q [rad], q̇ [rad/s]) pairs, q anywhere on the circle, |q̇| up to 5 rad/s."""
    rng = np.random.default_rng(seed)
    qs = rng.uniform(-math.pi, math.pi, size=(count, 2))
    dqs = rng.uniform(-5.0, 5.0, size=(count, 2))
    return [((float(q[0]), float(q[1])), (float(w[0]), float(w[1]))) for q, w in zip(qs, dqs)]


def as_array(m: tuple[tuple[float, float], tuple[float, float]]) -> np.ndarray:
    return np.array(m, dtype=float)


def frictionless(robot: Robot) -> TwoLinkArm:
    """The robot's arm rebuilt with every friction coefficient set to zero."""
    p = robot.params
    if isinstance(p, scara.ScaraParams):
        p0 = dataclasses.replace(p, mu1_nms_per_rad=0.0, mu2_nms_per_rad=0.0, coulomb_friction_nm=(0.0, 0.0))
        return scara.build(p0, robot.arm.elbow_sign)
    assert isinstance(p, cicese.CiceseParams)
    p0 = dataclasses.replace(p, fv1_nms_per_rad=0.0, fv2_nms_per_rad=0.0, fc1_nm=0.0, fc2_nm=0.0)
    return cicese.build(p0, robot.arm.elbow_sign)


# -- inertia, Coriolis, gravity against the printed formulas ------------------------------------


def test_scara_inertia_is_paper000_eq4() -> None:
    robot = load_robot("scara")
    t = raw_parameters(robot)
    m34 = t["m3_kg"] + t["m4_kg"]
    b2 = t["i2_kgm2"] + t["i3_kgm2"] + t["i4_kgm2"] + t["m2_kg"] * t["lc2_m"] ** 2 + m34 * t["l2_m"] ** 2
    b1 = (
        b2
        + t["i1_kgm2"]
        + (t["m2_kg"] + m34) * t["l1_m"] ** 2
        + t["m1_kg"] * t["lc1_m"] ** 2
        + t["j1_kgm2"] * t["kr"] ** 2
    )
    b3 = t["m2_kg"] * t["l1_m"] * t["lc2_m"] + m34 * t["l2_m"] * t["l1_m"]
    # Table 1 worked by hand: b1 = 3.15978, b2 = 0.8397964, b3 = 0.78135 kg·m² (j·kr² = 0.5 kg·m²).
    assert (b1, b2, b3) == pytest.approx((3.15978, 0.8397964, 0.78135), rel=1e-12)
    for q, _ in random_states(1, 20):
        cq2 = math.cos(q[1])
        printed = [
            [b1 + 2.0 * b3 * cq2, b2 + b3 * cq2],
            [b2 + b3 * cq2, b2 + t["j2_kgm2"] * t["kr"] ** 2],
        ]
        np.testing.assert_allclose(as_array(robot.arm.inertia(q)), printed, rtol=1e-14, atol=0)


def test_scara_coriolis_is_paper000_eq5() -> None:
    robot = load_robot("scara")
    t = raw_parameters(robot)
    c1 = t["m2_kg"] * t["l1_m"] * t["lc2_m"] + (t["m3_kg"] + t["m4_kg"]) * t["l2_m"] * t["l1_m"]
    for q, dq in random_states(2, 20):
        h = c1 * math.sin(q[1])
        printed = [[-h * dq[1], -h * (dq[0] + dq[1])], [h * dq[0], 0.0]]
        np.testing.assert_allclose(as_array(robot.arm.coriolis(q, dq)), printed, rtol=1e-13, atol=1e-15)


def test_cicese_inertia_is_paper001_sec51() -> None:
    robot = load_robot("cicese")
    t = raw_parameters(robot)
    m1, m2, l1, lc1, lc2 = t["m1_kg"], t["m2_kg"], t["l1_m"], t["lc1_m"], t["lc2_m"]
    i1, i2 = t["i1_kgm2"], t["i2_kgm2"]
    for q, _ in random_states(3, 20):
        cq2 = math.cos(q[1])
        m11 = m1 * lc1**2 + m2 * (l1**2 + lc2**2 + 2.0 * l1 * lc2 * cq2) + i1 + i2
        m12 = m2 * (lc2**2 + l1 * lc2 * cq2) + i2
        m22 = m2 * lc2**2 + i2
        np.testing.assert_allclose(as_array(robot.arm.inertia(q)), [[m11, m12], [m12, m22]], rtol=1e-14, atol=0)


def cicese_printed_coriolis(t: dict[str, float], q, dq, c21_sign: float) -> np.ndarray:
    """Paper 001 Sec. 5.1's C(q, q̇); the paper prints c21_sign = −1 (SEED_NOTES 001-1)."""
    h = t["m2_kg"] * t["l1_m"] * t["lc2_m"] * math.sin(q[1])
    return np.array([[-h * dq[1], -h * (dq[0] + dq[1])], [c21_sign * h * dq[0], 0.0]])


def test_cicese_coriolis_is_paper001_with_corrected_c21() -> None:
    robot = load_robot("cicese")
    t = raw_parameters(robot)
    for q, dq in random_states(4, 20):
        expected = cicese_printed_coriolis(t, q, dq, c21_sign=+1.0)
        np.testing.assert_allclose(as_array(robot.arm.coriolis(q, dq)), expected, rtol=1e-13, atol=1e-15)


def test_scara_has_no_gravity() -> None:
    arm = load_robot("scara").arm
    for q, _ in random_states(5, 20):
        assert arm.gravity(q) == (0.0, 0.0)
        assert arm.potential_energy(q) == 0.0


def test_cicese_gravity_is_paper001_sec51() -> None:
    robot = load_robot("cicese")
    t = raw_parameters(robot)
    g, m1, m2, l1, lc1, lc2 = t["g_m_s2"], t["m1_kg"], t["m2_kg"], t["l1_m"], t["lc1_m"], t["lc2_m"]
    for q, _ in random_states(6, 20):
        g2 = m2 * lc2 * g * math.sin(q[0] + q[1])
        g1 = (m1 * lc1 + m2 * l1) * g * math.sin(q[0]) + g2
        np.testing.assert_allclose(robot.arm.gravity(q), [g1, g2], rtol=1e-12, atol=1e-12)
    # q = 0 hangs straight down: no gravity torque, and the end effector is at (0, −(l1 + l2)).
    assert robot.arm.gravity((0.0, 0.0)) == pytest.approx((0.0, 0.0), abs=1e-14)
    np.testing.assert_allclose(robot.arm.forward_kinematics((0.0, 0.0)), [0.0, -(l1 + t["l2_m"])], atol=1e-15)
    # Horizontal link 1 (q1 = π/2, q2 = 0): the full static torque (m1 lc1 + m2 l1 + m2 lc2) g.
    assert robot.arm.gravity((math.pi / 2, 0.0))[0] == pytest.approx((m1 * lc1 + m2 * l1 + m2 * lc2) * g, rel=1e-14)


def test_gravity_is_gradient_of_potential_energy(robot: Robot) -> None:
    arm, h = robot.arm, 1e-6
    for q, _ in random_states(7, 20):
        grad = [
            (arm.potential_energy((q[0] + h, q[1])) - arm.potential_energy((q[0] - h, q[1]))) / (2 * h),
            (arm.potential_energy((q[0], q[1] + h)) - arm.potential_energy((q[0], q[1] - h))) / (2 * h),
        ]
        np.testing.assert_allclose(arm.gravity(q), grad, rtol=0, atol=1e-7)


# -- Property C: Ṁ − 2C skew-symmetric -------------------------------------------------------------


def inertia_rate(arm: TwoLinkArm, q, dq, h: float = 1e-6) -> np.ndarray:
    """Ṁ by central difference along q̇: (M(q + h q̇) − M(q − h q̇)) / 2h."""
    plus = as_array(arm.inertia((q[0] + h * dq[0], q[1] + h * dq[1])))
    minus = as_array(arm.inertia((q[0] - h * dq[0], q[1] - h * dq[1])))
    return (plus - minus) / (2.0 * h)


def test_mdot_minus_2c_is_skew_symmetric(robot: Robot) -> None:
    arm = robot.arm
    rng = np.random.default_rng(8)
    worst = 0.0
    for q, dq in random_states(9, 50):
        n = inertia_rate(arm, q, dq) - 2.0 * as_array(arm.coriolis(q, dq))
        x = rng.normal(size=2)
        scale = 1.0 + np.abs(n).max()
        worst = max(worst, np.abs(n + n.T).max() / scale, abs(x @ n @ x) / scale)
    assert worst < 1e-8


def test_printed_c21_sign_of_paper001_breaks_skew_symmetry() -> None:
    """The corrected sign passes the check the printed minus sign fails (SEED_NOTES 001-1)."""
    robot = load_robot("cicese")
    t = raw_parameters(robot)
    q, dq = (0.4, 1.1), (2.0, -1.5)  # sin q2 and q̇1 well away from zero
    mdot = inertia_rate(robot.arm, q, dq)
    corrected = mdot - 2.0 * cicese_printed_coriolis(t, q, dq, c21_sign=+1.0)
    printed = mdot - 2.0 * cicese_printed_coriolis(t, q, dq, c21_sign=-1.0)
    assert np.abs(corrected + corrected.T).max() < 1e-8
    # With the printed sign, N12 + N21 = 4 m2 l1 lc2 sin(q2) q̇1 ≈ 1.13 here, and xᵀNx ≠ 0.
    asym = 4.0 * t["m2_kg"] * t["l1_m"] * t["lc2_m"] * math.sin(q[1]) * dq[0]
    assert (printed + printed.T)[0, 1] == pytest.approx(asym, rel=1e-6)
    assert abs(asym) > 1.0
    x = np.array([1.0, 1.0])
    assert abs(x @ printed @ x) > 1.0


# -- forward dynamics and energy -------------------------------------------------------------------


def test_forward_dynamics_solves_the_equation_of_motion(robot: Robot) -> None:
    """M q̈ + C q̇ + f(q̇) + g(q) = τ with q̈ from forward_dynamics, friction on."""
    arm = robot.arm
    rng = np.random.default_rng(10)
    for q, dq in random_states(11, 50):
        tau = tuple(float(v) for v in rng.uniform(-1.0, 1.0, size=2) * robot.torque_limit_nm)
        ddq = np.array(arm.forward_dynamics(q, dq, tau))
        lhs = as_array(arm.inertia(q)) @ ddq + as_array(arm.coriolis(q, dq)) @ np.array(dq)
        lhs += np.array(arm.friction(dq)) + np.array(arm.gravity(q))
        np.testing.assert_allclose(lhs, tau, rtol=0, atol=1e-9 * max(robot.torque_limit_nm))


def test_friction_is_viscous_plus_smoothed_coulomb(robot: Robot) -> None:
    c = robot.arm.coefficients
    for dq in [(0.0, 0.0), (1.0, -2.0), (-0.003, 0.02)]:
        expected = [
            c.viscous_friction_nms_per_rad[i] * dq[i]
            + c.coulomb_friction_nm[i] * math.tanh(dq[i] / c.coulomb_velocity_scale_rad_s)
            for i in range(2)
        ]
        np.testing.assert_allclose(robot.arm.friction(dq), expected, rtol=1e-15, atol=0)


def total_energy(arm: TwoLinkArm, q, dq) -> float:
    return arm.kinetic_energy(q, dq) + arm.potential_energy(q)


def test_kinetic_energy_is_half_qdot_m_qdot(robot: Robot) -> None:
    for q, dq in random_states(12, 20):
        w = np.array(dq)
        assert robot.arm.kinetic_energy(q, dq) == pytest.approx(0.5 * w @ as_array(robot.arm.inertia(q)) @ w, rel=1e-13)


def test_energy_is_conserved_without_friction_or_torque(robot: Robot) -> None:
    """Over 1 s of free motion (fast: |q̇| up to ~4 rad/s) the total energy drifts < 1e-10 of KE(0)."""
    arm = frictionless(robot)
    integrator = Rk4Integrator(arm, robot.integrator_substeps)
    period = robot.control_period_s
    q, dq = (0.5, -1.2), (2.0, -3.0)
    e0, ke0 = total_energy(arm, q, dq), arm.kinetic_energy(q, dq)
    q_start, drift = q, 0.0
    for _ in range(round(1.0 / period)):
        q, dq = integrator.step(q, dq, (0.0, 0.0), period)
        drift = max(drift, abs(total_energy(arm, q, dq) - e0))
    assert max(abs(q[0] - q_start[0]), abs(q[1] - q_start[1])) > 1.0  # it really moved
    assert drift / ke0 < 1e-10


def test_power_balance_without_friction(robot: Robot) -> None:
    """E(1 s) − E(0) = ∫ q̇ᵀτ dt; with τ held per period that integral is Σ τ_kᵀ (q_{k+1} − q_k)."""
    arm = frictionless(robot)
    integrator = Rk4Integrator(arm, robot.integrator_substeps)
    period = robot.control_period_s
    amp = 0.1 * np.array(robot.torque_limit_nm)
    q, dq = (0.3, -1.2), (0.0, 0.0)
    e0, work = total_energy(arm, q, dq), 0.0
    for k in range(round(1.0 / period)):
        t = k * period
        tau = (float(amp[0] * math.sin(2 * math.pi * 1.5 * t)), float(amp[1] * math.cos(2 * math.pi * 2.0 * t)))
        q_next, dq = integrator.step(q, dq, tau, period)
        work += tau[0] * (q_next[0] - q[0]) + tau[1] * (q_next[1] - q[1])
        q = q_next
    delta_e = total_energy(arm, q, dq) - e0
    assert abs(work) > 1.0  # the torque did real work [J]
    assert delta_e == pytest.approx(work, rel=1e-10)


# -- kinematics ----------------------------------------------------------------------------------


def workspace_points(robot: Robot) -> list[tuple[float, float]]:
    """SCARA: paper 000's workspace (first quadrant, radius 0.295–0.495 m); CICESE: its whole
    reachable disc short of the singular rim, all four quadrants."""
    if robot.name == "scara":
        radii, angles = np.linspace(0.295, 0.495, 11), np.linspace(0.0, math.pi / 2, 19)
    else:
        l1, l2 = robot.arm.link_length_m
        radii = np.linspace(0.05, 0.98 * (l1 + l2), 11)
        angles = np.linspace(-math.pi, math.pi, 37)
    return [(float(r * math.cos(a)), float(r * math.sin(a))) for r in radii for a in angles]


def test_forward_of_inverse_kinematics_is_identity(robot: Robot) -> None:
    arm = robot.arm
    for x in workspace_points(robot):
        q = arm.inverse_kinematics(x)
        assert q[1] * arm.elbow_sign > 0.0  # on the configured elbow branch
        np.testing.assert_allclose(arm.forward_kinematics(q), x, rtol=0, atol=1e-12)


def test_scara_branch_is_elbow_right() -> None:
    arm = load_robot("scara").arm
    assert arm.elbow_sign == -1
    assert arm.inverse_kinematics((0.3, 0.2))[1] < 0.0


def test_inverse_of_forward_kinematics_is_identity_on_branch(robot: Robot) -> None:
    arm = robot.arm
    for q, _ in random_states(13, 50):
        q2 = arm.elbow_sign * (0.05 + abs(q[1]) * 0.95)  # keep off the singular q2 = 0, π
        q2 = math.copysign(min(abs(q2), math.pi - 0.05), q2)
        back = arm.inverse_kinematics(arm.forward_kinematics((q[0], q2)))
        assert math.remainder(back[0] - q[0], math.tau) == pytest.approx(0.0, abs=1e-9)
        assert back[1] == pytest.approx(q2, abs=1e-9)


@pytest.mark.parametrize("reach_factor", [1.001, 1.5])
def test_inverse_kinematics_out_of_reach_raises(robot: Robot, reach_factor: float) -> None:
    l1, l2 = robot.arm.link_length_m
    r = reach_factor * (l1 + l2)
    with pytest.raises(KinematicsError, match="out of reach"):
        robot.arm.inverse_kinematics((r * math.cos(0.7), r * math.sin(0.7)))


def test_inverse_kinematics_inside_inner_radius_raises() -> None:
    """Unequal links leave a hole of radius |l1 − l2| around the base."""
    c = load_robot("scara").arm.coefficients
    arm = TwoLinkArm(dataclasses.replace(c, link_length_m=(0.3, 0.2)), elbow_sign=-1)
    with pytest.raises(KinematicsError):
        arm.inverse_kinematics((0.05, 0.0))


def test_jacobian_matches_finite_difference_of_fk(robot: Robot) -> None:
    arm, h = robot.arm, 1e-6
    for q, _ in random_states(14, 30):
        columns = []
        for j in range(2):
            e = (h, 0.0) if j == 0 else (0.0, h)
            plus = arm.forward_kinematics((q[0] + e[0], q[1] + e[1]))
            minus = arm.forward_kinematics((q[0] - e[0], q[1] - e[1]))
            columns.append([(plus[i] - minus[i]) / (2 * h) for i in range(2)])
        np.testing.assert_allclose(as_array(arm.jacobian(q)), np.array(columns).T, rtol=0, atol=1e-9)


def test_jacobian_of_paper000_eq6() -> None:
    arm = load_robot("scara").arm
    q = (0.7, -1.3)
    l1, l2 = 0.25, 0.25
    printed = [
        [-l1 * math.sin(q[0]) - l2 * math.sin(q[0] + q[1]), -l2 * math.sin(q[0] + q[1])],
        [l1 * math.cos(q[0]) + l2 * math.cos(q[0] + q[1]), l2 * math.cos(q[0] + q[1])],
    ]
    np.testing.assert_allclose(as_array(arm.jacobian(q)), printed, rtol=1e-15, atol=1e-16)


def test_jacobian_derivative_matches_finite_difference(robot: Robot) -> None:
    arm, h = robot.arm, 1e-6
    for q, dq in random_states(15, 30):
        plus = as_array(arm.jacobian((q[0] + h * dq[0], q[1] + h * dq[1])))
        minus = as_array(arm.jacobian((q[0] - h * dq[0], q[1] - h * dq[1])))
        np.testing.assert_allclose(as_array(arm.jacobian_derivative(q, dq)), (plus - minus) / (2 * h), atol=1e-8)


def test_cartesian_velocity_is_j_qdot(robot: Robot) -> None:
    arm = robot.arm
    for q, dq in random_states(16, 20):
        np.testing.assert_allclose(arm.cartesian_velocity(q, dq), as_array(arm.jacobian(q)) @ np.array(dq), atol=1e-15)


def test_singularity_measure_is_abs_det_j(robot: Robot) -> None:
    arm = robot.arm
    l1, l2 = arm.link_length_m
    for q, _ in random_states(17, 30):
        det = np.linalg.det(as_array(arm.jacobian(q)))
        assert arm.singularity_measure(q) == pytest.approx(abs(det), rel=1e-9, abs=1e-15)
    for q1 in (-2.0, 0.0, 0.9):
        assert arm.singularity_measure((q1, 0.0)) == 0.0  # stretched
        assert arm.singularity_measure((q1, math.pi)) == pytest.approx(0.0, abs=1e-16)  # folded
    assert arm.singularity_measure((0.3, math.pi / 2)) == pytest.approx(l1 * l2, rel=1e-15)


def test_elbow_sign_must_be_plus_or_minus_one() -> None:
    with pytest.raises(ValueError, match="elbow_sign"):
        TwoLinkArm(load_robot("scara").arm.coefficients, elbow_sign=0)
