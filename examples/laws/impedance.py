"""Operational-space impedance control by inverse dynamics, written only against ``hil.laws``.

The law makes the end effector behave as a mass–spring–damper about the reference: with the
Cartesian error x̃ = x_d − x it asks for the acceleration of the target impedance

    m_d (ẍ_d − ẍ) + d x̃̇ + k x̃ = 0   ⇒   a = ẍ_d + (d x̃̇ + k x̃) / m_d        [m/s²]

(m_d [kg], d [N·s/m], k [N/m], the same on both Cartesian axes), maps it to the joints through
ẍ = J q̈ + J̇ q̇, and cancels the arm's dynamics with the robot file's model:

    q̈* = J⁻¹ (a − J̇ q̇),        τ = M(q) q̈* + C(q, q̇) q̇ + f(q̇) + g(q).

Unlike paper 000's PD+MBT (the inertia term only, as printed; SEED_NOTES 000-3) every term of
the model is used, so with an exact model the error obeys the impedance exactly; the SCARA's
plane is horizontal (g = 0). Near a singularity J⁻¹ does not exist: the law raises, and the loop
stops safely. With ζ = 1 and ω = √(k/m_d): d = 2 m_d ω.

Controller file: ``impedance-scara.toml`` next to this one.
"""

from __future__ import annotations

import math

from hil.laws import Parameter, Params, Reference, Vec2, law

#: |det J| [m²] below which the law refuses to invert the Jacobian (the SCARA's is ~0.06 on its task).
SINGULAR_DET_M2 = 1e-6


@law(
    space="operational",
    parameters=[
        Parameter("stiffness_n_per_m", "N/m", 0.0, 1e7, description="target stiffness k"),
        Parameter("damping_ns_per_m", "N·s/m", 0.0, 1e5, description="target damping d"),
        Parameter("mass_kg", "kg", 1e-3, 1e3, default=1.0, description="target apparent mass m_d"),
    ],
    description="impedance by inverse dynamics (examples/laws)",
)
def impedance(q: Vec2, dq: Vec2, ref: Reference, params: Params, memory: None) -> tuple[Vec2, None]:
    """One evaluation: joint torques [N·m]; no memory."""
    robot = params.robot
    k, d, m = params.stiffness_n_per_m, params.damping_ns_per_m, params.mass_kg
    x = robot.forward_kinematics(q)
    (j11, j12), (j21, j22) = robot.jacobian(q)
    xdot = (j11 * dq[0] + j12 * dq[1], j21 * dq[0] + j22 * dq[1])
    # the target impedance's acceleration, per Cartesian axis
    ax = ref.acc[0] + (d * (ref.vel[0] - xdot[0]) + k * (ref.pos[0] - x[0])) / m
    ay = ref.acc[1] + (d * (ref.vel[1] - xdot[1]) + k * (ref.pos[1] - x[1])) / m
    # minus J̇ q̇: what the joints' motion already contributes to ẍ
    (h11, h12), (h21, h22) = robot.jacobian_derivative(q, dq)
    bx = ax - (h11 * dq[0] + h12 * dq[1])
    by = ay - (h21 * dq[0] + h22 * dq[1])
    det = j11 * j22 - j12 * j21
    if not math.fabs(det) > SINGULAR_DET_M2:
        raise ValueError(f"Jacobian singular: det J = {det:.3g} m² at q = ({q[0]:.4f}, {q[1]:.4f}) rad")
    qa1 = (j22 * bx - j12 * by) / det
    qa2 = (j11 * by - j21 * bx) / det
    (m11, m12), (m21, m22) = robot.inertia(q)
    (c11, c12), (c21, c22) = robot.coriolis(q, dq)
    f1, f2 = robot.friction(dq)
    g1, g2 = robot.gravity(q)
    return (
        m11 * qa1 + m12 * qa2 + c11 * dq[0] + c12 * dq[1] + f1 + g1,
        m21 * qa1 + m22 * qa2 + c21 * dq[0] + c22 * dq[1] + f2 + g2,
    ), memory
