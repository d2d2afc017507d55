"""The two-link arm of :mod:`hil_common.models.two_link` over a population: every function
takes arrays of shape (N,) (one entry per member) and returns arrays of the same shape.

Each formula is the scalar method's, written in the same order of operations, so that a member's
numbers equal the scalar model's to the last bit wherever numpy's elementary functions equal
``math``'s (``sin``, ``cos``, ``atan2``, ``sqrt`` and ``**`` do on this project's machines;
``tanh`` and ``hypot`` may differ in the last bit, which a closed loop keeps at that level).

Terms whose coefficient is zero in the model (gravity of the horizontal SCARA, Coulomb friction
of a robot file that sets it to 0) are left out: ``x - 0.0·y`` is ``x``, and leaving them out
saves a transcendental call per term and per RK4 stage.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from hil_common.models.two_link import TwoLinkArm

Array = NDArray[np.float64]
#: A 2×2 matrix of (N,) arrays, row-major.
Matrix = tuple[tuple[Array, Array], tuple[Array, Array]]


class PopulationArm:
    """Kinematics and dynamics of one :class:`TwoLinkArm` evaluated for N states at once.

    Parameters
    ----------
    arm
        The scalar model; its coefficients are read once.
    """

    def __init__(self, arm: TwoLinkArm) -> None:
        co = arm.coefficients
        self.arm = arm
        self.l1, self.l2 = co.link_length_m
        self.theta0 = co.base_angle_rad
        self.a, self.b, self.c, self.d = co.inertia_a_kgm2, co.inertia_b_kgm2, co.inertia_c_kgm2, co.inertia_d_kgm2
        self.two_c = 2.0 * co.inertia_c_kgm2  # the scalar model's `2.0 * self._c` (exact: a power of two)
        self.g1, self.g2 = co.gravity_1_nm, co.gravity_2_nm
        self.fv1, self.fv2 = co.viscous_friction_nms_per_rad
        self.fc1, self.fc2 = co.coulomb_friction_nm
        self.vc = co.coulomb_velocity_scale_rad_s
        self.gravity_on = self.g1 != 0.0 or self.g2 != 0.0

    def same_model(self, arm: TwoLinkArm) -> bool:
        """Whether ``arm`` has this arm's coefficients and elbow branch."""
        return arm is self.arm or (arm.coefficients == self.arm.coefficients and arm.elbow_sign == self.arm.elbow_sign)

    # -- kinematics ---------------------------------------------------------------------------
    def forward_kinematics(self, q1: Array, q2: Array) -> tuple[Array, Array]:
        """End-effector (x, y) [m] of joint angles [rad]."""
        a1 = q1 + self.theta0
        a12 = a1 + q2
        return (self.l1 * np.cos(a1) + self.l2 * np.cos(a12), self.l1 * np.sin(a1) + self.l2 * np.sin(a12))

    def jacobian(self, q1: Array, q2: Array) -> Matrix:
        """J(q) [m/rad], as :meth:`TwoLinkArm.jacobian`."""
        a1 = q1 + self.theta0
        a12 = a1 + q2
        s12 = self.l2 * np.sin(a12)
        c12 = self.l2 * np.cos(a12)
        return ((-self.l1 * np.sin(a1) - s12, -s12), (self.l1 * np.cos(a1) + c12, c12))

    def jacobian_derivative(self, q1: Array, q2: Array, dq1: Array, dq2: Array) -> Matrix:
        """J̇(q, q̇) [m/(rad·s)], as :meth:`TwoLinkArm.jacobian_derivative`."""
        a1 = q1 + self.theta0
        a12 = a1 + q2
        w12 = dq1 + dq2
        c1 = self.l1 * np.cos(a1) * dq1
        s1 = self.l1 * np.sin(a1) * dq1
        c12 = self.l2 * np.cos(a12) * w12
        s12 = self.l2 * np.sin(a12) * w12
        return ((-c1 - c12, -c12), (-s1 - s12, -s12))

    # -- dynamics -----------------------------------------------------------------------------
    def inertia(self, q2: Array) -> tuple[Array, Array, float]:
        """(M11, M12, M22) [kg·m²] of M(q), as :meth:`TwoLinkArm.inertia` (M22 is constant)."""
        cc = self.c * np.cos(q2)
        return self.a + 2.0 * cc, self.b + cc, self.d

    def coriolis(self, q2: Array, dq1: Array, dq2: Array) -> tuple[Array, Array, Array]:
        """(C11, C12, C21) [kg·m²/s] of C(q, q̇) (C22 = 0), as :meth:`TwoLinkArm.coriolis`."""
        h = self.c * np.sin(q2)
        return -h * dq2, -h * (dq1 + dq2), h * dq1

    def friction(self, dq1: Array, dq2: Array) -> tuple[Array, Array]:
        """f(q̇) = Fv q̇ + Fc tanh(q̇ / v_c) [N·m]."""
        f1 = self.fv1 * dq1
        f2 = self.fv2 * dq2
        if self.fc1 != 0.0:
            f1 = f1 + self.fc1 * np.tanh(dq1 / self.vc)
        if self.fc2 != 0.0:
            f2 = f2 + self.fc2 * np.tanh(dq2 / self.vc)
        return f1, f2

    def derivative(self, y: Array, tau: Array, out: Array) -> Array:
        """ẏ of the state y = (q1, q2, q̇1, q̇2): (q̇, q̈) with q̈ = M⁻¹ (τ − C q̇ − f(q̇) − g(q)) [rad/s²],
        as :meth:`TwoLinkArm.forward_dynamics`.

        Parameters
        ----------
        y
            (4, N): joint angles [rad] and velocities [rad/s], state on axis 0.
        tau
            (2, N) joint torques [N·m].
        out
            (4, N) array ẏ is written to; returned.
        """
        q2, dq1, dq2 = y[1], y[2], y[3]
        out[:2] = y[2:]
        cos_q2 = np.cos(q2)
        h = self.c * np.sin(q2)
        m11 = self.a + self.two_c * cos_q2
        m12 = self.b + self.c * cos_q2
        m22 = self.d
        # Right-hand side τ − C q̇ − f − g, with C q̇ = h (−2 q̇1 q̇2 − q̇2², q̇1²).
        r1 = tau[0] + h * (2.0 * dq1 * dq2 + dq2 * dq2) - self.fv1 * dq1
        r2 = tau[1] - h * dq1 * dq1 - self.fv2 * dq2
        if self.fc1 != 0.0:
            r1 -= self.fc1 * np.tanh(dq1 / self.vc)
        if self.fc2 != 0.0:
            r2 -= self.fc2 * np.tanh(dq2 / self.vc)
        if self.gravity_on:
            a1 = y[0] + self.theta0
            g12 = self.g2 * np.cos(a1 + q2)
            r1 -= self.g1 * np.cos(a1)
            r1 -= g12
            r2 -= g12
        det = m11 * m22 - m12 * m12
        np.divide(m22 * r1 - m12 * r2, det, out=out[2])
        np.divide(m11 * r2 - m12 * r1, det, out=out[3])
        return out


def rk4_step(arm: PopulationArm, y: Array, tau: Array, dt_s: float, substeps: int) -> Array:
    """Integrate ``dt_s`` under constant τ with ``substeps`` RK4 steps, as
    :meth:`hil_common.models.integrator.Rk4Integrator.step` does for one member.

    Parameters
    ----------
    arm
        The plant.
    y
        (4, N) state (q1, q2 [rad], q̇1, q̇2 [rad/s]) at the start.
    tau
        (2, N) held torques [N·m].
    dt_s
        The control period [s].
    substeps
        RK4 steps per period.

    Returns
    -------
    (4, N) state at the end of the period (a new array).
    """
    h = dt_s / substeps
    half = 0.5 * h
    sixth = h / 6.0
    f = arm.derivative
    k1, k2, k3, k4 = (np.empty_like(y) for _ in range(4))
    for _ in range(substeps):
        # The classical RK4 tableau on (q, q̇) at once: the stage slopes of q are the stage
        # velocities (q̇, v_b, v_c, v_d of the scalar integrator), those of q̇ its accelerations.
        f(y, tau, k1)
        f(y + half * k1, tau, k2)
        f(y + half * k2, tau, k3)
        f(y + h * k3, tau, k4)
        y = y + sixth * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return y
