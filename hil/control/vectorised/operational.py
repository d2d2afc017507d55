"""Population forms of the operational-space laws of :mod:`hil.control.operational`.

Each ``*_law`` is its scalar law written over (N,) arrays in the same order of operations (see
that module for the equations and SEED_NOTES 000-3, 000-4). Where the scalar law raises for a
member (|det J| below :data:`~hil.control.base.SINGULAR_DET_M2`; a fuzzy map with no rule firing)
the population law returns a non-finite torque for that member; the simulator asks the member's
scalar law for the reason.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from hil.control import operational
from hil.control.base import SINGULAR_DET_M2
from hil.control.vectorised.arm import Array, Matrix, PopulationArm
from hil.control.vectorised.fuzzy import population_evaluator
from hil.trajectories.base import Reference

Index = NDArray[np.intp]


def population_arm(params_list: Sequence[Any]) -> PopulationArm:
    """The one arm model all members' parameters hold.

    Raises
    ------
    ValueError
        When members hold different arm models (a population is one robot).
    """
    arm = PopulationArm(params_list[0].arm)
    if not all(arm.same_model(p.arm) for p in params_list):
        raise ValueError("a population's members must all hold the same arm model (one robot)")
    return arm


def _gains(params_list: Sequence[Any], *names: str) -> tuple[Array, ...]:
    return tuple(np.array([float(getattr(p, name)) for p in params_list]) for name in names)


@dataclass(frozen=True)
class PdStack:
    """Parameters of N ``pd`` members: kp [N/m], kd [N·s/m], (N,) each."""

    arm: PopulationArm
    kp: Array
    kd: Array

    def take(self, keep: Index) -> "PdStack":
        """The members ``keep`` only."""
        return replace(self, kp=self.kp[keep], kd=self.kd[keep])


@dataclass(frozen=True)
class SlotineLiStack:
    """Parameters of N ``pd-mbt``, ``pd-fm`` or ``slotine-li`` members.

    Attributes
    ----------
    arm
        The model.
    kp, kd
        (N,) kp [1/s], kd [N·s/m].
    jt, bjinv
        For ``pd-fm``: the population evaluators of Jᵀ and B·J⁻¹ (``None`` otherwise), built
        from ``jt_functions`` / ``bjinv_functions``, the members' scalar maps.
    """

    arm: PopulationArm
    kp: Array
    kd: Array
    jt: Callable[..., Any] | None = None
    bjinv: Callable[..., Any] | None = None
    jt_functions: tuple[Callable[..., Any], ...] = ()
    bjinv_functions: tuple[Callable[..., Any], ...] = ()

    def take(self, keep: Index) -> "SlotineLiStack":
        """The members ``keep`` only (the fuzzy evaluators rebuilt for them)."""
        if self.jt is None:
            return replace(self, kp=self.kp[keep], kd=self.kd[keep])
        jt = tuple(self.jt_functions[k] for k in keep)
        bjinv = tuple(self.bjinv_functions[k] for k in keep)
        return replace(
            self,
            kp=self.kp[keep],
            kd=self.kd[keep],
            jt=population_evaluator(jt),
            bjinv=population_evaluator(bjinv),
            jt_functions=jt,
            bjinv_functions=bjinv,
        )


def _measure(arm: PopulationArm, q: Array, dq: Array) -> tuple[Array, Array, Array, Array, Matrix]:
    """x, y [m], ẋ, ẏ [m/s] and J from the measured joint state ((N, 2) each), as the scalar
    ``_measure``: the position is (J21, −J11)."""
    dq1, dq2 = dq[:, 0], dq[:, 1]
    jac = arm.jacobian(q[:, 0], q[:, 1])
    (j11, j12), (j21, j22) = jac
    return j21, -j11, j11 * dq1 + j12 * dq2, j21 * dq1 + j22 * dq2, jac


def _sigma_and_xr(
    x: Array, y: Array, vx_m: Array, vy_m: Array, ref: Reference, kp: Array, kd: Array
) -> tuple[Array, Array, Array, Array]:
    """kd·σ [N] and ẍ_r [m/s²] per axis, as the scalar ``_sigma_and_xr``."""
    vx, vy = ref.vel[0] - vx_m, ref.vel[1] - vy_m
    force_x = kd * (vx + kp * (ref.pos[0] - x))
    force_y = kd * (vy + kp * (ref.pos[1] - y))
    return force_x, force_y, ref.acc[0] + kp * vx, ref.acc[1] + kp * vy


def _stack_torque(tau1: Array, tau2: Array, dead: NDArray[np.bool_] | None = None) -> Array:
    tau = np.stack((tau1, tau2), axis=1)
    if dead is not None and dead.any():
        tau[dead] = np.nan  # the scalar law raises here; the simulator asks it why
    return tau


def _singular(det: Array) -> NDArray[np.bool_]:
    return (-SINGULAR_DET_M2 < det) & (det < SINGULAR_DET_M2)


def pd_law(q: Array, dq: Array, ref: Reference, p: PdStack, memory: Any) -> tuple[Array, Any]:
    """Paper 000 Eq. (8) over the population: τ = Jᵀ (kp x̃ + kd x̃̇); (N, 2) in and out."""
    x, y, vx, vy, ((j11, j12), (j21, j22)) = _measure(p.arm, q, dq)
    fx = p.kp * (ref.pos[0] - x) + p.kd * (ref.vel[0] - vx)
    fy = p.kp * (ref.pos[1] - y) + p.kd * (ref.vel[1] - vy)
    return _stack_torque(j11 * fx + j21 * fy, j12 * fx + j22 * fy), memory


def pd_mbt_law(q: Array, dq: Array, ref: Reference, p: SlotineLiStack, memory: Any) -> tuple[Array, Any]:
    """Paper 000 Eq. (11) over the population: τ = Jᵀ kd σ + B J⁻¹ ẍ_r."""
    x, y, vx, vy, ((j11, j12), (j21, j22)) = _measure(p.arm, q, dq)
    fx, fy, ax, ay = _sigma_and_xr(x, y, vx, vy, ref, p.kp, p.kd)
    det = j11 * j22 - j12 * j21
    qa1 = (j22 * ax - j12 * ay) / det
    qa2 = (j11 * ay - j21 * ax) / det
    b11, b12, b22 = p.arm.inertia(q[:, 1])
    return _stack_torque(
        j11 * fx + j21 * fy + b11 * qa1 + b12 * qa2,
        j12 * fx + j22 * fy + b12 * qa1 + b22 * qa2,
        _singular(det),
    ), memory


def pd_fm_law(q: Array, dq: Array, ref: Reference, p: SlotineLiStack, memory: Any) -> tuple[Array, Any]:
    """Paper 000 Eq. (12) over the population: τ = Ĵᵀ kd σ + (B J⁻¹)^ ẍ_r, maps of the measured
    polar position (SEED_NOTES 000-4)."""
    x, y, vx, vy, _ = _measure(p.arm, q, dq)
    fx, fy, ax, ay = _sigma_and_xr(x, y, vx, vy, ref, p.kp, p.kd)
    angle = np.arctan2(y, x)
    radius = np.hypot(x, y)
    (t11, t12), (t21, t22) = p.jt(angle, radius)  # type: ignore[misc]
    (m11, m12), (m21, m22) = p.bjinv(angle, radius)  # type: ignore[misc]
    return _stack_torque(
        t11 * fx + t12 * fy + m11 * ax + m12 * ay,
        t21 * fx + t22 * fy + m21 * ax + m22 * ay,
    ), memory


def slotine_li_law(q: Array, dq: Array, ref: Reference, p: SlotineLiStack, memory: Any) -> tuple[Array, Any]:
    """The full Slotine–Li law over the population (see :func:`hil.control.operational.slotine_li_law`)."""
    arm = p.arm
    q1, q2, dq1, dq2 = q[:, 0], q[:, 1], dq[:, 0], dq[:, 1]
    x, y, vx, vy, ((j11, j12), (j21, j22)) = _measure(arm, q, dq)
    kp = p.kp
    fx, fy, ax, ay = _sigma_and_xr(x, y, vx, vy, ref, kp, p.kd)
    # Reference velocity ẋ_r = ẋ_d + kp x̃ and its joint-space image q̇_r = J⁻¹ ẋ_r.
    vrx = ref.vel[0] + kp * (ref.pos[0] - x)
    vry = ref.vel[1] + kp * (ref.pos[1] - y)
    det = j11 * j22 - j12 * j21
    qr1 = (j22 * vrx - j12 * vry) / det
    qr2 = (j11 * vry - j21 * vrx) / det
    # q̈_r = J⁻¹ (ẍ_r − J̇ q̇_r): the joint acceleration whose image is ẍ_r.
    (d11, d12), (d21, d22) = arm.jacobian_derivative(q1, q2, dq1, dq2)
    bx = ax - (d11 * qr1 + d12 * qr2)
    by = ay - (d21 * qr1 + d22 * qr2)
    qa1 = (j22 * bx - j12 * by) / det
    qa2 = (j11 * by - j21 * bx) / det
    b11, b12, b22 = arm.inertia(q2)
    c11, c12, c21 = arm.coriolis(q2, dq1, dq2)
    f1, f2 = arm.friction(qr1, qr2)
    return _stack_torque(
        j11 * fx + j21 * fy + b11 * qa1 + b12 * qa2 + c11 * qr1 + c12 * qr2 + f1,
        # C22 = 0: the scalar law's `+ c22 * qr2` adds a zero
        j12 * fx + j22 * fy + b12 * qa1 + b22 * qa2 + c21 * qr1 + f2,
        _singular(det),
    ), memory


def stack_pd(params_list: Sequence[operational.PdParams]) -> PdStack:
    """Stack N ``pd`` members' parameters."""
    kp, kd = _gains(params_list, "kp_n_per_m", "kd_ns_per_m")
    return PdStack(population_arm(params_list), kp, kd)


def stack_slotine_li(params_list: Sequence[operational.SlotineLiParams]) -> SlotineLiStack:
    """Stack N ``pd-mbt`` / ``slotine-li`` members' parameters."""
    kp, kd = _gains(params_list, "kp_per_s", "kd_ns_per_m")
    return SlotineLiStack(population_arm(params_list), kp, kd)


def stack_pd_fm(params_list: Sequence[operational.SlotineLiParams]) -> SlotineLiStack:
    """Stack N ``pd-fm`` members' parameters, their maps vectorised over the population."""
    kp, kd = _gains(params_list, "kp_per_s", "kd_ns_per_m")
    jt = tuple(p.jt_map for p in params_list if p.jt_map is not None)
    bjinv = tuple(p.bjinv_map for p in params_list if p.bjinv_map is not None)
    if len(jt) != len(params_list) or len(bjinv) != len(params_list):
        raise ValueError("pd-fm members need both maps (jt_map and bjinv_map)")
    return SlotineLiStack(
        population_arm(params_list), kp, kd, population_evaluator(jt), population_evaluator(bjinv), jt, bjinv
    )
