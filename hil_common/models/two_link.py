"""Rigid two-link planar arm with revolute joints: the structure both robots share.

Both arms of this project (the Inter SCARA of paper 000 and the CICESE arm of paper 001) have
dynamics of the same algebraic form, with only the coefficients computed differently from their
physical parameters::

    M(q)    = [[a + 2 c cos q2,  b + c cos q2],
               [b + c cos q2,    d           ]]
    C(q,q̇)  = c sin q2 [[-q̇2, -(q̇1 + q̇2)],
                        [ q̇1,  0         ]]           (Christoffel symbols of the first kind)
    g(q)    = [g1 sin(q1 + θ0) + g2 sin(q1 + θ0 + q2) ... ]   (see :meth:`TwoLinkArm.gravity`)
    f(q̇)    = Fv q̇ + Fc tanh(q̇ / v_c)

With this C, Ṁ − 2C is skew-symmetric (Property C of paper 001), which is why the C21 sign of
paper 001 is taken as + (SEED_NOTES 001-1).

Kinematics: link angles are measured from a base direction θ0 (0 for the SCARA, whose x axis
is the zero of q1; −π/2 for the vertical CICESE arm, whose q = 0 hangs straight down)::

    x = l1 cos(q1 + θ0) + l2 cos(q1 + θ0 + q2)
    y = l1 sin(q1 + θ0) + l2 sin(q1 + θ0 + q2)

All vectors are 2-tuples of floats (SI units: rad, rad/s, N·m, m). The 2-DOF arithmetic is
written out in scalars: per call it is an order of magnitude faster than numpy on 2×2 arrays,
and the integrator and the control laws call it tens of thousands of times per simulated second.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

Vec2 = tuple[float, float]
Mat2 = tuple[tuple[float, float], tuple[float, float]]


class KinematicsError(ValueError):
    """A Cartesian point has no inverse-kinematics solution (out of reach)."""


@dataclass(frozen=True)
class TwoLinkCoefficients:
    """Lumped coefficients of the two-link dynamics (see the module docstring).

    Attributes
    ----------
    link_length_m
        (l1, l2) [m].
    base_angle_rad
        θ0 [rad], direction of q1 = 0 in the plane of motion.
    inertia_a_kgm2, inertia_b_kgm2, inertia_c_kgm2, inertia_d_kgm2
        Inertia coefficients a, b, c, d [kg·m²]; c also scales the Coriolis matrix.
    gravity_1_nm, gravity_2_nm
        Gravity torque amplitudes g1, g2 [N·m] (0 for a horizontal arm).
    viscous_friction_nms_per_rad
        Fv diagonal [N·m·s/rad].
    coulomb_friction_nm
        Fc diagonal [N·m].
    coulomb_velocity_scale_rad_s
        v_c [rad/s]: sgn(q̇) is smoothed as tanh(q̇ / v_c) so the ODE stays Lipschitz and the
        fixed-step integrator stable; v_c → 0 recovers the sign function of paper 001 Eq. (2).
    """

    link_length_m: Vec2
    base_angle_rad: float
    inertia_a_kgm2: float
    inertia_b_kgm2: float
    inertia_c_kgm2: float
    inertia_d_kgm2: float
    gravity_1_nm: float
    gravity_2_nm: float
    viscous_friction_nms_per_rad: Vec2
    coulomb_friction_nm: Vec2
    coulomb_velocity_scale_rad_s: float


class TwoLinkArm:
    """Kinematics and dynamics of a two-link planar arm.

    Every method is a pure function of its arguments and the frozen coefficients.

    Parameters
    ----------
    coefficients
        The lumped coefficients.
    elbow_sign
        Sign of q2 on the inverse-kinematics branch in use: −1 for elbow "right" (q2 < 0,
        the SCARA branch of SEED_NOTES 000-2), +1 for q2 > 0.
    """

    def __init__(self, coefficients: TwoLinkCoefficients, elbow_sign: int) -> None:
        if elbow_sign not in (-1, 1):
            raise ValueError(f"elbow_sign must be -1 or +1, got {elbow_sign}")
        self.coefficients = coefficients
        self.elbow_sign = elbow_sign
        # Unpacked once: attribute lookups dominate the cost of these small functions.
        self._l1, self._l2 = coefficients.link_length_m
        self._theta0 = coefficients.base_angle_rad
        self._a = coefficients.inertia_a_kgm2
        self._b = coefficients.inertia_b_kgm2
        self._c = coefficients.inertia_c_kgm2
        self._d = coefficients.inertia_d_kgm2
        self._g1 = coefficients.gravity_1_nm
        self._g2 = coefficients.gravity_2_nm
        self._fv1, self._fv2 = coefficients.viscous_friction_nms_per_rad
        self._fc1, self._fc2 = coefficients.coulomb_friction_nm
        self._vc = coefficients.coulomb_velocity_scale_rad_s

    # -- kinematics -------------------------------------------------------------------
    @property
    def link_length_m(self) -> Vec2:
        """(l1, l2) [m]."""
        return (self._l1, self._l2)

    def forward_kinematics(self, q: Vec2) -> Vec2:
        """End-effector position (x, y) [m] for joint angles q [rad]."""
        a1 = q[0] + self._theta0
        a12 = a1 + q[1]
        return (
            self._l1 * math.cos(a1) + self._l2 * math.cos(a12),
            self._l1 * math.sin(a1) + self._l2 * math.sin(a12),
        )

    def jacobian(self, q: Vec2) -> Mat2:
        """Analytic Jacobian J(q) = ∂x/∂q [m/rad], row-major ((J11, J12), (J21, J22))."""
        a1 = q[0] + self._theta0
        a12 = a1 + q[1]
        s12 = self._l2 * math.sin(a12)
        c12 = self._l2 * math.cos(a12)
        return ((-self._l1 * math.sin(a1) - s12, -s12), (self._l1 * math.cos(a1) + c12, c12))

    def jacobian_derivative(self, q: Vec2, dq: Vec2) -> Mat2:
        """Time derivative J̇(q, q̇) [m/(rad·s)]."""
        a1 = q[0] + self._theta0
        a12 = a1 + q[1]
        w12 = dq[0] + dq[1]
        c1 = self._l1 * math.cos(a1) * dq[0]
        s1 = self._l1 * math.sin(a1) * dq[0]
        c12 = self._l2 * math.cos(a12) * w12
        s12 = self._l2 * math.sin(a12) * w12
        return ((-c1 - c12, -c12), (-s1 - s12, -s12))

    def singularity_measure(self, q: Vec2) -> float:
        """Manipulability |det J| = l1 l2 |sin q2| [m²]; zero at the stretched and folded arm."""
        return abs(self._l1 * self._l2 * math.sin(q[1]))

    def inverse_kinematics(self, x: Vec2) -> Vec2:
        """Joint angles q [rad] reaching x [m] on this arm's elbow branch.

        Raises
        ------
        KinematicsError
            When x is out of the annulus |l1 − l2| ≤ |x| ≤ l1 + l2.
        """
        l1, l2 = self._l1, self._l2
        r2 = x[0] * x[0] + x[1] * x[1]
        cos_q2 = (r2 - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
        if not -1.0 <= cos_q2 <= 1.0:
            raise KinematicsError(
                f"point ({x[0]:.4f}, {x[1]:.4f}) m at radius {math.sqrt(r2):.4f} m is out of reach "
                f"({abs(l1 - l2):.3f}..{l1 + l2:.3f} m)"
            )
        q2 = self.elbow_sign * math.acos(cos_q2)
        q1 = math.atan2(x[1], x[0]) - math.atan2(l2 * math.sin(q2), l1 + l2 * math.cos(q2)) - self._theta0
        q1 = math.remainder(q1, math.tau)
        return (q1, q2)

    def cartesian_velocity(self, q: Vec2, dq: Vec2) -> Vec2:
        """ẋ = J(q) q̇ [m/s]."""
        (j11, j12), (j21, j22) = self.jacobian(q)
        return (j11 * dq[0] + j12 * dq[1], j21 * dq[0] + j22 * dq[1])

    # -- dynamics ---------------------------------------------------------------------
    def inertia(self, q: Vec2) -> Mat2:
        """Inertia matrix M(q) [kg·m²] (B(q) in paper 000)."""
        cc = self._c * math.cos(q[1])
        m12 = self._b + cc
        return ((self._a + 2.0 * cc, m12), (m12, self._d))

    def coriolis(self, q: Vec2, dq: Vec2) -> Mat2:
        """Coriolis/centrifugal matrix C(q, q̇) [kg·m²/s] (Christoffel form)."""
        h = self._c * math.sin(q[1])
        return ((-h * dq[1], -h * (dq[0] + dq[1])), (h * dq[0], 0.0))

    def gravity(self, q: Vec2) -> Vec2:
        """Gravity torque g(q) [N·m].

        With link angles measured from the base direction θ0, g1 = G1 cos(q1 + θ0) + G2
        cos(q1 + θ0 + q2) for gravity along −y. For the CICESE arm θ0 = −π/2 turns this into
        paper 001's (m1 lc1 + m2 l1) g sin q1 + m2 lc2 g sin(q1 + q2).
        """
        a1 = q[0] + self._theta0
        g12 = self._g2 * math.cos(a1 + q[1])
        return (self._g1 * math.cos(a1) + g12, g12)

    def friction(self, dq: Vec2) -> Vec2:
        """Friction torque f(q̇) = Fv q̇ + Fc tanh(q̇ / v_c) [N·m]."""
        vc = self._vc
        return (
            self._fv1 * dq[0] + self._fc1 * math.tanh(dq[0] / vc),
            self._fv2 * dq[1] + self._fc2 * math.tanh(dq[1] / vc),
        )

    def forward_dynamics(self, q: Vec2, dq: Vec2, tau: Vec2) -> Vec2:
        """Joint acceleration q̈ = M⁻¹ (τ − C q̇ − f(q̇) − g(q)) [rad/s²].

        Parameters
        ----------
        q, dq
            Joint angles [rad] and velocities [rad/s].
        tau
            Joint torques at the link side [N·m].
        """
        dq1, dq2 = dq
        cos_q2 = math.cos(q[1])
        h = self._c * math.sin(q[1])
        m11 = self._a + 2.0 * self._c * cos_q2
        m12 = self._b + self._c * cos_q2
        m22 = self._d
        a1 = q[0] + self._theta0
        g12 = self._g2 * math.cos(a1 + q[1])
        vc = self._vc
        # Right-hand side τ − C q̇ − f − g, with C q̇ = h (−2 q̇1 q̇2 − q̇2², q̇1²).
        r1 = (
            tau[0]
            + h * (2.0 * dq1 * dq2 + dq2 * dq2)
            - self._fv1 * dq1
            - self._fc1 * math.tanh(dq1 / vc)
            - self._g1 * math.cos(a1)
            - g12
        )
        r2 = tau[1] - h * dq1 * dq1 - self._fv2 * dq2 - self._fc2 * math.tanh(dq2 / vc) - g12
        det = m11 * m22 - m12 * m12
        return ((m22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det)

    def kinetic_energy(self, q: Vec2, dq: Vec2) -> float:
        """½ q̇ᵀ M(q) q̇ [J]."""
        (m11, m12), (_, m22) = self.inertia(q)
        return 0.5 * (m11 * dq[0] * dq[0] + 2.0 * m12 * dq[0] * dq[1] + m22 * dq[1] * dq[1])

    def potential_energy(self, q: Vec2) -> float:
        """Gravitational potential energy [J], the integral of g(q) (zero at the base direction)."""
        a1 = q[0] + self._theta0
        return self._g1 * math.sin(a1) + self._g2 * math.sin(a1 + q[1])
