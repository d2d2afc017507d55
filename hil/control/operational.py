"""Operational-space laws of paper 000 for a two-link arm.

Notation: x̃ = x_d − x, x̃̇ = ẋ_d − ẋ, with x = FK(q) and ẋ = J(q) q̇ from the measured joint
state (the same measurement pipeline for every law). Gains are scalars applied to both
Cartesian axes, as in Table 5.

- ``pd``      Eq. (8):  τ = Jᵀ (kp x̃ + kd x̃̇)            kp [N/m], kd [N·s/m]
- ``pd-mbt``  Eq. (11): τ = Jᵀ kd σ + B J⁻¹ ẍ_r           kp [1/s], kd [N·s/m]
- ``pd-fm``   Eq. (12): τ = Ĵᵀ kd σ + (B J⁻¹)^ ẍ_r        the same with fuzzy maps
- ``slotine-li`` (not in paper 000, offered for comparison): the full Slotine–Li law
  τ = Jᵀ kd σ + B J⁻¹ (ẍ_r − J̇ q̇_r) + C(q, q̇) q̇_r + f(q̇_r), with q̇_r = J⁻¹ ẋ_r, i.e. Eq. (10)
  with all of Eq. (2)'s terms B̄ ẍ_r + C̄ ẋ_r + F̄ ẋ_r instead of the inertia term alone

with the filtered error σ = x̃̇ + kp x̃ and ẍ_r = ẍ_d + kp (ẋ_d − ẋ), the time derivative of
the reference velocity ẋ_r = ẋ_d + kp x̃ (SEED_NOTES 000-3). As printed, the MBT law keeps
only the inertia term: no C̄ ẋ_r, F̄ ẋ_r or J̇ term.

The fuzzy maps take the polar coordinates of the measured end-effector position, angle =
atan2(y, x) [rad] and radius = |x| [m] (SEED_NOTES 000-4).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

from hil.control.base import SINGULAR_DET_M2, SingularConfigurationError, check_finite
from hil.trajectories.base import Reference, Vec2
from hil_common.models.two_link import TwoLinkArm

#: A mapped 2×2 matrix as a function of (angle [rad], radius [m]).
MatrixMap = Callable[[float, float], tuple[tuple[float, float], tuple[float, float]]]


@dataclass(frozen=True)
class PdParams:
    """Gains of the operational-space PD, Eq. (8).

    Attributes
    ----------
    arm
        The controller's model of the arm (kinematics only).
    kp_n_per_m
        Stiffness kp [N/m].
    kd_ns_per_m
        Damping kd [N·s/m].
    """

    arm: TwoLinkArm
    kp_n_per_m: float
    kd_ns_per_m: float


@dataclass(frozen=True)
class SlotineLiParams:
    """Gains of the Slotine–Li-type laws, Eqs. (10)–(12).

    Attributes
    ----------
    arm
        The controller's model of the arm (kinematics and, for ``pd-mbt``, B(q)).
    kp_per_s
        Convergence rate kp [1/s] of σ = x̃̇ + kp x̃.
    kd_ns_per_m
        Damping kd [N·s/m] on σ.
    jt_map, bjinv_map
        For ``pd-fm``: the fuzzy maps of Jᵀ and B·J⁻¹ as functions of (angle, radius); None
        for ``pd-mbt``.
    """

    arm: TwoLinkArm
    kp_per_s: float
    kd_ns_per_m: float
    jt_map: MatrixMap | None = None
    bjinv_map: MatrixMap | None = None


def _measure(arm: TwoLinkArm, q: Vec2, dq: Vec2) -> tuple[Vec2, Vec2, tuple[tuple[float, float], tuple[float, float]]]:
    """x [m], ẋ [m/s] and J [m/rad] from the measured joint state.

    The position comes with the Jacobian for free: for a two-link arm J11 = −y and J21 = x.
    """
    jac = arm.jacobian(q)
    (j11, j12), (j21, j22) = jac
    return (j21, -j11), (j11 * dq[0] + j12 * dq[1], j21 * dq[0] + j22 * dq[1]), jac


def pd_law(q: Vec2, dq: Vec2, ref: Reference, p: PdParams, memory: Any) -> tuple[Vec2, Any]:
    """Paper 000 Eq. (8): τ = Jᵀ (kp x̃ + kd x̃̇).

    Every law of this module and of :mod:`hil.control.joint` has this signature.

    Parameters
    ----------
    q, dq
        Measured joint angles [rad] and velocities [rad/s].
    ref
        The reference: x_d [m], ẋ_d [m/s], ẍ_d [m/s²] here; q_d [rad], q̇_d [rad/s], q̈_d
        [rad/s²] for the joint-space laws.
    p
        The law's parameters.
    memory
        Returned unchanged (the laws of the papers keep no state).

    Returns
    -------
    tau, memory
        Joint torques (τ1, τ2) [N·m] before saturation, and the memory for the next cycle.

    Raises
    ------
    NonFiniteInputError
        When an input is NaN or ±inf.
    """
    check_finite(q, dq, ref)
    x, xdot, ((j11, j12), (j21, j22)) = _measure(p.arm, q, dq)
    fx = p.kp_n_per_m * (ref.pos[0] - x[0]) + p.kd_ns_per_m * (ref.vel[0] - xdot[0])
    fy = p.kp_n_per_m * (ref.pos[1] - x[1]) + p.kd_ns_per_m * (ref.vel[1] - xdot[1])
    return (j11 * fx + j21 * fy, j12 * fx + j22 * fy), memory


def _sigma_and_xr(x: Vec2, xdot: Vec2, ref: Reference, kp: float, kd: float) -> tuple[float, float, float, float]:
    """kd·σ [N] and ẍ_r [m/s²], per axis."""
    vx, vy = ref.vel[0] - xdot[0], ref.vel[1] - xdot[1]
    force_x = kd * (vx + kp * (ref.pos[0] - x[0]))
    force_y = kd * (vy + kp * (ref.pos[1] - x[1]))
    return force_x, force_y, ref.acc[0] + kp * vx, ref.acc[1] + kp * vy


def pd_mbt_law(q: Vec2, dq: Vec2, ref: Reference, p: SlotineLiParams, memory: Any) -> tuple[Vec2, Any]:
    """Paper 000 Eq. (11): τ = Jᵀ kd σ + B J⁻¹ ẍ_r [N·m], exact model terms."""
    check_finite(q, dq, ref)
    x, xdot, ((j11, j12), (j21, j22)) = _measure(p.arm, q, dq)
    fx, fy, ax, ay = _sigma_and_xr(x, xdot, ref, p.kp_per_s, p.kd_ns_per_m)
    # J⁻¹ ẍ_r is the joint acceleration that produces ẍ_r (without the J̇ q̇ term, as printed).
    det = j11 * j22 - j12 * j21
    if -SINGULAR_DET_M2 < det < SINGULAR_DET_M2:
        raise SingularConfigurationError(q)
    qa1 = (j22 * ax - j12 * ay) / det
    qa2 = (j11 * ay - j21 * ax) / det
    (b11, b12), (_, b22) = p.arm.inertia(q)
    return (
        j11 * fx + j21 * fy + b11 * qa1 + b12 * qa2,
        j12 * fx + j22 * fy + b12 * qa1 + b22 * qa2,
    ), memory


def pd_fm_law(q: Vec2, dq: Vec2, ref: Reference, p: SlotineLiParams, memory: Any) -> tuple[Vec2, Any]:
    """Paper 000 Eq. (12): τ = Ĵᵀ kd σ + (B J⁻¹)^ ẍ_r [N·m], fuzzy-mapped model terms."""
    check_finite(q, dq, ref)
    x, xdot, _ = _measure(p.arm, q, dq)
    fx, fy, ax, ay = _sigma_and_xr(x, xdot, ref, p.kp_per_s, p.kd_ns_per_m)
    angle = math.atan2(x[1], x[0])
    radius = math.hypot(x[0], x[1])
    (t11, t12), (t21, t22) = p.jt_map(angle, radius)  # type: ignore[misc]
    (m11, m12), (m21, m22) = p.bjinv_map(angle, radius)  # type: ignore[misc]
    return (
        t11 * fx + t12 * fy + m11 * ax + m12 * ay,
        t21 * fx + t22 * fy + m21 * ax + m22 * ay,
    ), memory


def slotine_li_law(q: Vec2, dq: Vec2, ref: Reference, p: SlotineLiParams, memory: Any) -> tuple[Vec2, Any]:
    """Full Slotine–Li law in operational space [N·m] (see the module docstring).

    Not one of paper 000's laws: SEED_NOTES 000-3 keeps ``pd-mbt`` as printed (inertia term
    only) and allows the full law as an extra controller, named as such.
    """
    check_finite(q, dq, ref)
    x, xdot, ((j11, j12), (j21, j22)) = _measure(p.arm, q, dq)
    kp = p.kp_per_s
    fx, fy, ax, ay = _sigma_and_xr(x, xdot, ref, kp, p.kd_ns_per_m)
    # Reference velocity ẋ_r = ẋ_d + kp x̃ and its joint-space image q̇_r = J⁻¹ ẋ_r.
    vrx = ref.vel[0] + kp * (ref.pos[0] - x[0])
    vry = ref.vel[1] + kp * (ref.pos[1] - x[1])
    det = j11 * j22 - j12 * j21
    if -SINGULAR_DET_M2 < det < SINGULAR_DET_M2:
        raise SingularConfigurationError(q)
    qr1 = (j22 * vrx - j12 * vry) / det
    qr2 = (j11 * vry - j21 * vrx) / det
    # q̈_r = J⁻¹ (ẍ_r − J̇ q̇_r): the joint acceleration whose image is ẍ_r.
    (d11, d12), (d21, d22) = p.arm.jacobian_derivative(q, dq)
    bx = ax - (d11 * qr1 + d12 * qr2)
    by = ay - (d21 * qr1 + d22 * qr2)
    qa1 = (j22 * bx - j12 * by) / det
    qa2 = (j11 * by - j21 * bx) / det
    (b11, b12), (_, b22) = p.arm.inertia(q)
    (c11, c12), (c21, c22) = p.arm.coriolis(q, dq)
    f1, f2 = p.arm.friction((qr1, qr2))
    return (
        j11 * fx + j21 * fy + b11 * qa1 + b12 * qa2 + c11 * qr1 + c12 * qr2 + f1,
        j12 * fx + j22 * fy + b12 * qa1 + b22 * qa2 + c21 * qr1 + c22 * qr2 + f2,
    ), memory
