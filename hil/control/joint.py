"""Joint-space laws of paper 001: PD plus feedforward and the sectorial fuzzy controller plus
feedforward, Eq. (11):

    τ = Φ(q̃, q̃̇) + M(q_d) q̈_d + C(q_d, q̇_d) q̇_d + g(q_d) + Fv q̇_d

with q̃ = q_d − q. ``pd-ff``: Φ = Kp q̃ + Kv q̃̇ with Kp [N·m/rad], Kv [N·m·s/rad] acting on
radians. ``sfc-ff``: Φ_i = φ_i(q̃_i [deg], q̃̇_i [deg/s]) [N·m], the sectorial fuzzy map of
each joint (SEED_NOTES 001-3). The feedforward uses the controller's model with viscous
friction only; Coulomb friction is left to the feedback as a disturbance (Sec. 5.1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

from hil.control.base import check_finite
from hil.trajectories.base import Reference, Vec2
from hil_common.models.two_link import TwoLinkArm

DEG_PER_RAD = 180.0 / math.pi


@dataclass(frozen=True)
class PdFeedforwardParams:
    """Gains and model of ``pd-ff``.

    Attributes
    ----------
    arm
        The controller's model (M, C, g of the feedforward).
    kp_nm_per_rad, kv_nms_per_rad
        Diagonals of Kp [N·m/rad] and Kv [N·m·s/rad].
    viscous_nms_per_rad
        Diagonal of Fv [N·m·s/rad] in the feedforward.
    """

    arm: TwoLinkArm
    kp_nm_per_rad: Vec2
    kv_nms_per_rad: Vec2
    viscous_nms_per_rad: Vec2


@dataclass(frozen=True)
class SfcFeedforwardParams:
    """Fuzzy maps and model of ``sfc-ff``.

    Attributes
    ----------
    arm
        The controller's model (M, C, g of the feedforward).
    phi
        Per joint, the compiled sectorial map φ(q̃ [deg], q̃̇ [deg/s]) → [N·m].
    viscous_nms_per_rad
        Diagonal of Fv [N·m·s/rad] in the feedforward.
    """

    arm: TwoLinkArm
    phi: tuple[Callable[[float, float], float], Callable[[float, float], float]]
    viscous_nms_per_rad: Vec2


def feedforward(arm: TwoLinkArm, ref: Reference, viscous: Vec2) -> Vec2:
    """τ_d = M(q_d) q̈_d + C(q_d, q̇_d) q̇_d + g(q_d) + Fv q̇_d [N·m] (paper 001 Eq. 23)."""
    qd, vd, ad = ref
    (m11, m12), (_, m22) = arm.inertia(qd)
    (c11, c12), (c21, _) = arm.coriolis(qd, vd)
    g1, g2 = arm.gravity(qd)
    return (
        m11 * ad[0] + m12 * ad[1] + c11 * vd[0] + c12 * vd[1] + g1 + viscous[0] * vd[0],
        m12 * ad[0] + m22 * ad[1] + c21 * vd[0] + g2 + viscous[1] * vd[1],
    )


def pd_ff_law(q: Vec2, dq: Vec2, ref: Reference, p: PdFeedforwardParams, memory: Any) -> tuple[Vec2, Any]:
    """Paper 001 Eq. (11) with Φ = Kp q̃ + Kv q̃̇ [N·m]."""
    check_finite(q, dq, ref)
    ff1, ff2 = feedforward(p.arm, ref, p.viscous_nms_per_rad)
    kp, kv = p.kp_nm_per_rad, p.kv_nms_per_rad
    return (
        kp[0] * (ref.pos[0] - q[0]) + kv[0] * (ref.vel[0] - dq[0]) + ff1,
        kp[1] * (ref.pos[1] - q[1]) + kv[1] * (ref.vel[1] - dq[1]) + ff2,
    ), memory


def sfc_ff_law(q: Vec2, dq: Vec2, ref: Reference, p: SfcFeedforwardParams, memory: Any) -> tuple[Vec2, Any]:
    """Paper 001 Eq. (11) with the sectorial fuzzy controller as Φ [N·m]."""
    check_finite(q, dq, ref)
    ff1, ff2 = feedforward(p.arm, ref, p.viscous_nms_per_rad)
    phi1, phi2 = p.phi
    return (
        phi1((ref.pos[0] - q[0]) * DEG_PER_RAD, (ref.vel[0] - dq[0]) * DEG_PER_RAD) + ff1,
        phi2((ref.pos[1] - q[1]) * DEG_PER_RAD, (ref.vel[1] - dq[1]) * DEG_PER_RAD) + ff2,
    ), memory
