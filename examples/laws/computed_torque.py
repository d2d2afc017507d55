"""Joint-space computed torque with integral action, written only against ``hil.laws``.

The law inverts the robot file's model (M, C, g and friction of ``params.robot``) so that,
were the model exact and nothing saturated, every joint's error e = q_d − q would obey

    ë + kv ė + kp e + ki ∫e dt = 0,

a third-order linear system per joint whose poles the three gains place: with a triple pole at
−ω [1/s], kv = 3ω, kp = 3ω², ki = ω³. The torque is

    τ = M(q) (q̈_d + kv ė + kp e + ki z) + C(q, q̇) q̇ + g(q) + f(q̇),     ż = e,

with z the law's memory (one integrator per joint, [rad·s]), clamped at ±z_max. A start far
from the trajectory (the CICESE arm hanging at q = 0, 90° from q_d(0) on both joints, with
±150 / ±15 N·m to get there) would otherwise wind it up, and kp e alone would drive the joints
past the rig's velocity limits (8 / 12 rad/s): the error in the feedback is clamped at ±e_max,
so far from q_d a joint closes in at about kp e_max / kv [rad/s] and z grows slowly. The integrator steps at the robot file's
control period. The integral term is what the exact model does not need; it is here for the
model error a real arm has (paper 001 leaves its Coulomb friction unknown, SEED_NOTES 001-2).

Controller file: ``computed-torque-cicese.toml`` next to this one.
"""

from __future__ import annotations

from hil.laws import Law, Parameter, Params, Reference, RobotModel, Vec2

PARAMETERS = (
    Parameter("kp_per_s2", "1/s²", 0.0, 1e6, per_joint=True, description="position gain kp (ω² of the error dynamics)"),
    Parameter("kv_per_s", "1/s", 0.0, 1e4, per_joint=True, description="velocity gain kv"),
    Parameter("ki_per_s3", "1/s³", 0.0, 1e8, default=(0.0, 0.0), per_joint=True, description="integral gain ki"),
    Parameter(
        "windup_rad_s",
        "rad·s",
        0.0,
        10.0,
        default=(0.05, 0.05),
        per_joint=True,
        description="clamp |z| ≤ z_max of each integrator",
    ),
    Parameter(
        "error_limit_rad",
        "rad",
        1e-6,
        10.0,
        default=(10.0, 10.0),
        per_joint=True,
        description="clamp |e| ≤ e_max in the feedback (far from q_d the joint closes in at about kp e_max / kv)",
    ),
)


def _clamp(value: float, limit: float) -> float:
    return min(max(value, -limit), limit)


def step(q: Vec2, dq: Vec2, ref: Reference, params: Params, memory: Vec2) -> tuple[Vec2, Vec2]:
    """One evaluation: joint torques [N·m] and the integrators [rad·s] for the next cycle."""
    robot: RobotModel = params.robot
    kp, kv, ki, windup = params.kp_per_s2, params.kv_per_s, params.ki_per_s3, params.windup_rad_s
    e_max = params.error_limit_rad
    e1, e2 = _clamp(ref.pos[0] - q[0], e_max[0]), _clamp(ref.pos[1] - q[1], e_max[1])
    de1, de2 = ref.vel[0] - dq[0], ref.vel[1] - dq[1]
    z1, z2 = memory
    # the acceleration the error dynamics ask for
    a1 = ref.acc[0] + kv[0] * de1 + kp[0] * e1 + ki[0] * z1
    a2 = ref.acc[1] + kv[1] * de2 + kp[1] * e2 + ki[1] * z2
    (m11, m12), (m21, m22) = robot.inertia(q)
    (c11, c12), (c21, c22) = robot.coriolis(q, dq)
    g1, g2 = robot.gravity(q)
    f1, f2 = robot.friction(dq)
    tau = (
        m11 * a1 + m12 * a2 + c11 * dq[0] + c12 * dq[1] + g1 + f1,
        m21 * a1 + m22 * a2 + c21 * dq[0] + c22 * dq[1] + g2 + f2,
    )
    period = robot.control_period_s
    return tau, (_clamp(z1 + e1 * period, windup[0]), _clamp(z2 + e2 * period, windup[1]))


def computed_torque(robot: RobotModel) -> Law:
    """The law's definition (the factory the controller file names)."""
    return Law(
        space="joint",
        parameters=PARAMETERS,
        step=step,
        initial_memory=(0.0, 0.0),
        description="computed torque + integral action (examples/laws)",
    )
