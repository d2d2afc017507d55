"""Fixed-step integration of the arm under a zero-order-hold torque.

The controller holds its torque constant over each control period (a DAC or a drive's current
loop does the same), so one control period is integrated as an ODE with constant τ, split into
``substeps`` classical Runge–Kutta (RK4) steps.
"""

from __future__ import annotations

from hil_common.models.two_link import TwoLinkArm, Vec2

ArmState = tuple[Vec2, Vec2]


class Rk4Integrator:
    """Advance (q, q̇) of a :class:`TwoLinkArm` by RK4 substeps under constant torque.

    Parameters
    ----------
    arm
        The arm whose ``forward_dynamics`` is integrated.
    substeps
        RK4 steps per call of :meth:`step` (≥ 1).
    """

    def __init__(self, arm: TwoLinkArm, substeps: int) -> None:
        if substeps < 1:
            raise ValueError(f"substeps must be >= 1, got {substeps}")
        self.arm = arm
        self.substeps = substeps

    def step(self, q: Vec2, dq: Vec2, tau: Vec2, dt_s: float) -> ArmState:
        """Integrate ``dt_s`` seconds with τ held constant.

        Parameters
        ----------
        q, dq
            Joint angles [rad] and velocities [rad/s] at the start.
        tau
            Joint torque [N·m], constant over the step.
        dt_s
            Duration [s].

        Returns
        -------
        (q, dq) at the end of the step.
        """
        f = self.arm.forward_dynamics
        h = dt_s / self.substeps
        half = 0.5 * h
        sixth = h / 6.0
        q1, q2 = q
        w1, w2 = dq
        for _ in range(self.substeps):
            # Stage velocities v and accelerations k of the classical RK4 tableau.
            k1 = f((q1, q2), (w1, w2), tau)
            vb1, vb2 = w1 + half * k1[0], w2 + half * k1[1]
            k2 = f((q1 + half * w1, q2 + half * w2), (vb1, vb2), tau)
            vc1, vc2 = w1 + half * k2[0], w2 + half * k2[1]
            k3 = f((q1 + half * vb1, q2 + half * vb2), (vc1, vc2), tau)
            vd1, vd2 = w1 + h * k3[0], w2 + h * k3[1]
            k4 = f((q1 + h * vc1, q2 + h * vc2), (vd1, vd2), tau)
            q1 += sixth * (w1 + 2.0 * vb1 + 2.0 * vc1 + vd1)
            q2 += sixth * (w2 + 2.0 * vb2 + 2.0 * vc2 + vd2)
            w1 += sixth * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
            w2 += sixth * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
        return (q1, q2), (w1, w2)
