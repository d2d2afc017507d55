"""Population forms of the joint-space laws of :mod:`hil.control.joint` (paper 001 Eq. 11).

The feedforward M(q_d) q̈_d + C(q_d, q̇_d) q̇_d + g(q_d) + Fv q̇_d depends on the reference only,
which all members share: it is computed once per cycle by the scalar
:func:`hil.control.joint.feedforward` (the same numbers as each member's scalar law), and only
the feedback Φ is evaluated over the population. For ``sfc-ff`` each member's sectorial maps
(its own support points and singletons) are stacked into one population evaluator per joint.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from hil.control import joint
from hil.control.joint import DEG_PER_RAD
from hil.control.vectorised.arm import Array
from hil.control.vectorised.fuzzy import population_evaluator
from hil.control.vectorised.operational import population_arm
from hil.trajectories.base import Reference, Vec2
from hil_common.models.two_link import TwoLinkArm

Index = NDArray[np.intp]


class Feedforward:
    """τ_d(ref) of one model, remembered for the last reference it was asked for.

    Parameters
    ----------
    arm
        The controller's model.
    viscous_nms_per_rad
        Fv diagonal [N·m·s/rad] of the feedforward.
    """

    def __init__(self, arm: TwoLinkArm, viscous_nms_per_rad: Vec2) -> None:
        self.arm = arm
        self.viscous = viscous_nms_per_rad
        self._ref: Reference | None = None
        self._value: Vec2 = (0.0, 0.0)

    def __call__(self, ref: Reference) -> Vec2:
        """τ_d [N·m] for ``ref`` (computed once per distinct reference object)."""
        if ref is not self._ref:
            self._value = joint.feedforward(self.arm, ref, self.viscous)
            self._ref = ref
        return self._value


def _feedforward(params_list: Sequence[Any]) -> Feedforward:
    population_arm(params_list)  # one robot
    viscous = params_list[0].viscous_nms_per_rad
    if any(tuple(p.viscous_nms_per_rad) != tuple(viscous) for p in params_list):
        raise ValueError("a population's members must share the feedforward's viscous friction (one robot)")
    return Feedforward(params_list[0].arm, viscous)


@dataclass(frozen=True)
class PdFeedforwardStack:
    """N ``pd-ff`` members: Kp [N·m/rad], Kv [N·m·s/rad] as (N, 2) arrays, and the feedforward."""

    feedforward: Feedforward
    kp: Array
    kv: Array

    def take(self, keep: Index) -> "PdFeedforwardStack":
        """The members ``keep`` only."""
        return replace(self, kp=self.kp[keep], kv=self.kv[keep])


@dataclass(frozen=True)
class SfcFeedforwardStack:
    """N ``sfc-ff`` members: per joint the population evaluator of their sectorial maps φ
    (q̃ [deg], q̃̇ [deg/s]) → [N·m], the members' scalar maps, and the feedforward."""

    feedforward: Feedforward
    phi: tuple[Callable[..., Any], Callable[..., Any]]
    functions: tuple[tuple[Callable[[float, float], float], ...], tuple[Callable[[float, float], float], ...]]

    def take(self, keep: Index) -> "SfcFeedforwardStack":
        """The members ``keep`` only (the evaluators rebuilt for them)."""
        kept = (tuple(self.functions[0][k] for k in keep), tuple(self.functions[1][k] for k in keep))
        return replace(self, phi=(population_evaluator(kept[0]), population_evaluator(kept[1])), functions=kept)


def pd_ff_law(q: Array, dq: Array, ref: Reference, p: PdFeedforwardStack, memory: Any) -> tuple[Array, Any]:
    """Paper 001 Eq. (11) with Φ = Kp q̃ + Kv q̃̇ over the population; (N, 2) in and out."""
    ff1, ff2 = p.feedforward(ref)
    kp, kv = p.kp, p.kv
    tau1 = kp[:, 0] * (ref.pos[0] - q[:, 0]) + kv[:, 0] * (ref.vel[0] - dq[:, 0]) + ff1
    tau2 = kp[:, 1] * (ref.pos[1] - q[:, 1]) + kv[:, 1] * (ref.vel[1] - dq[:, 1]) + ff2
    return np.stack((tau1, tau2), axis=1), memory


def sfc_ff_law(q: Array, dq: Array, ref: Reference, p: SfcFeedforwardStack, memory: Any) -> tuple[Array, Any]:
    """Paper 001 Eq. (11) with the sectorial fuzzy controller as Φ, over the population."""
    ff1, ff2 = p.feedforward(ref)
    phi1, phi2 = p.phi
    tau1 = phi1((ref.pos[0] - q[:, 0]) * DEG_PER_RAD, (ref.vel[0] - dq[:, 0]) * DEG_PER_RAD) + ff1
    tau2 = phi2((ref.pos[1] - q[:, 1]) * DEG_PER_RAD, (ref.vel[1] - dq[:, 1]) * DEG_PER_RAD) + ff2
    return np.stack((tau1, tau2), axis=1), memory


def stack_pd_ff(params_list: Sequence[joint.PdFeedforwardParams]) -> PdFeedforwardStack:
    """Stack N ``pd-ff`` members' parameters."""
    kp = np.array([[float(v) for v in p.kp_nm_per_rad] for p in params_list])
    kv = np.array([[float(v) for v in p.kv_nms_per_rad] for p in params_list])
    return PdFeedforwardStack(_feedforward(params_list), kp, kv)


def stack_sfc_ff(params_list: Sequence[joint.SfcFeedforwardParams]) -> SfcFeedforwardStack:
    """Stack N ``sfc-ff`` members' parameters (their sectorial maps per joint)."""
    functions = (tuple(p.phi[0] for p in params_list), tuple(p.phi[1] for p in params_list))
    phi = (population_evaluator(functions[0]), population_evaluator(functions[1]))
    return SfcFeedforwardStack(_feedforward(params_list), phi, functions)
