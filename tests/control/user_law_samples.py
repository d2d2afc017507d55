"""Laws for the user-law tests, written only against ``hil.laws`` (this directory is put on
``sys.path`` by the tests that use them).

``pd`` is paper 000's Eq. (8) with the arithmetic of :func:`hil.control.operational.pd_law`, so
that it gives the built-in ``pd``'s torques to the last bit; ``misbehaving`` is the same law
turning bad from cycle ``fail_at_cycle`` on (its memory counts its evaluations): ``how`` 1
raises, 2 returns three torques, 3 returns NaN, 4 takes 3 ms per evaluation, 5 raises on its
first evaluation only (the start state).
"""

from __future__ import annotations

import math
import time

from hil.laws import Law, Parameter, law

GAINS = [
    Parameter("kp_n_per_m", "N/m", 0.0, 1e6, description="stiffness"),
    Parameter("kd_ns_per_m", "N·s/m", 0.0, 1e4, default=200.0, description="damping"),
]


def _pd(q, dq, ref, params):
    (j11, j12), (j21, j22) = params.robot.jacobian(q)
    x = (j21, -j11)  # as hil.control.operational._measure: J11 = -y, J21 = x
    xdot = (j11 * dq[0] + j12 * dq[1], j21 * dq[0] + j22 * dq[1])
    fx = params.kp_n_per_m * (ref.pos[0] - x[0]) + params.kd_ns_per_m * (ref.vel[0] - xdot[0])
    fy = params.kp_n_per_m * (ref.pos[1] - x[1]) + params.kd_ns_per_m * (ref.vel[1] - xdot[1])
    return (j11 * fx + j21 * fy, j12 * fx + j22 * fy)


@law(space="operational", parameters=GAINS)
def pd(q, dq, ref, params, memory):
    """Paper 000 Eq. (8) as a user law."""
    return _pd(q, dq, ref, params), (memory or 0) + 1


MISBEHAVIOUR = GAINS + [
    Parameter("fail_at_cycle", "cycles", 0.0, 1e9, default=1e9),
    Parameter("how", "", 0.0, 5.0, default=0.0),
]


@law(space="operational", parameters=MISBEHAVIOUR, initial_memory=0)
def misbehaving(q, dq, ref, params, memory):
    """The PD, turning bad at a cycle."""
    tau = _pd(q, dq, ref, params)
    how = params.how
    if how == 5 and memory == 0:
        raise RuntimeError("no good at rest")
    if memory >= params.fail_at_cycle:
        if how == 1:
            raise ZeroDivisionError("gain schedule divided by zero")
        if how == 2:
            return (tau[0], tau[1], 0.0), memory + 1
        if how == 3:
            return (math.nan, tau[1]), memory + 1
        if how == 4:
            time.sleep(0.003)
    return tau, memory + 1


@law(space="joint", parameters=[Parameter("gain", "N·m/rad", 0.0, 10.0, per_joint=True)], initial_memory=[0.0, 0.0])
def integrating(q, dq, ref, params, memory):
    """τ = gain · Σ e (a mutable list as memory: each run must start from a fresh copy)."""
    memory[0] += ref.pos[0] - q[0]
    memory[1] += ref.pos[1] - q[1]
    return (params.gain[0] * memory[0], params.gain[1] * memory[1]), memory


def factory(robot):
    """A factory: the parameter's default depends on the robot's torque limit."""
    return Law(
        space="joint",
        parameters=(
            Parameter("scale", "", 0.0, 1.0, default=0.5),
            Parameter("offset_nm", "N·m", -robot.torque_limit_nm[1], robot.torque_limit_nm[1], default=0.0),
        ),
        step=lambda q, dq, ref, params, memory: ((params.scale, params.offset_nm), memory),
    )


def no_parameters(robot):
    return Law(space="joint", parameters=(), step=lambda q, dq, ref, params, memory: ((0.0, 0.0), memory))


def not_a_law(robot):
    return {"space": "joint"}


NOT_CALLABLE = 3
