"""Population-vectorised forms of the control laws: N parameter sets of one law evaluated at once.

A scalar law (:mod:`hil.control.base`) maps one member's (q, q̇, ref, params, memory) to its
torque. Its population form, a :class:`BatchLaw`, does the same for N members with numpy arrays
over the member axis, so that :func:`hil.sim.batch.simulate_population` can advance a whole
population per control cycle with a few hundred numpy calls instead of N Python laws.

The protocol a batch form satisfies (a user law declares one by setting ``Controller.batch``)
-----------------------------------------------------------------------------------------------
``stack(params_list) -> P``
    The parameters of N members (each a ``Controller.params`` of this law, in member order) as
    whatever the law wants to read, typically arrays with the member axis first. May raise
    ``ValueError`` when the members cannot share a population (e.g. different robots).
``law(q, dq, ref, P, memory) -> (tau, memory)``
    ``q`` [rad] and ``dq`` [rad/s] are (N, 2) arrays (member, joint) of the measured state;
    ``ref`` is the cycle's :class:`~hil.trajectories.base.Reference` (position, velocity,
    acceleration of the law's space, plain floats), the same for every member; ``tau`` is the
    (N, 2) demanded torque [N·m] before saturation. No I/O, no clock, no hidden state: what
    must persist is ``memory``. Every member's row must equal what the scalar law gives for that
    member (the simulator's agreement test holds built-in forms to 1e-9 on every figure).
    Where the scalar law would raise for a member (singularity, outside a fuzzy map), the batch
    law puts a non-finite torque in that member's row; it must not raise for one member. The
    simulator then evaluates that member's scalar law once to report why, and drops the member.
    Inputs are finite: members whose state is not are dropped before the law is called.
``initial_memory(P) -> memory`` (optional)
    The memory at the start of a run; without it the memory starts as ``None``. A memory is
    ``None``, or an ndarray with the member axis first, or a tuple/list/dict of such, so that
    the simulator can drop failed members from it (entries that are not arrays are kept as is).
``select(P, keep) -> P`` (optional)
    The parameters of the members ``keep`` (an index array, in order); without it the
    simulator calls ``stack`` again on the kept members' parameters.

:func:`batch_form` finds a controller's form: its own ``batch`` if it declares one, else the
built-in form of its law (all six laws of the papers, and ``slotine-li``), else ``None`` (the
simulator then runs that member as a scalar simulation in a worker process).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Protocol, Sequence, runtime_checkable

from hil.control import joint as scalar_joint
from hil.control import operational as scalar_operational
from hil.control.base import Controller
from hil.control.vectorised import joint as vjoint
from hil.control.vectorised import operational as vop

__all__ = ["BatchLaw", "BuiltinBatchLaw", "BUILTIN_FORMS", "batch_form"]


@runtime_checkable
class BatchLaw(Protocol):
    """What :func:`hil.sim.batch.simulate_population` needs of a law's population form (see the
    module docstring for the contract of each method)."""

    def stack(self, params_list: Sequence[Any]) -> Any:
        """The parameters of N members, in member order."""
        ...

    def law(self, q: Any, dq: Any, ref: Any, params: Any, memory: Any) -> tuple[Any, Any]:
        """(N, 2) state and the shared reference → ((N, 2) torque [N·m], memory)."""
        ...


@dataclass(frozen=True)
class BuiltinBatchLaw:
    """A built-in law's population form.

    Attributes
    ----------
    name
        The law's name in :data:`hil.control.registry.LAWS`.
    stacker
        ``stack``'s implementation.
    function
        ``law``'s implementation.
    """

    name: str
    stacker: Callable[[Sequence[Any]], Any]
    function: Callable[..., tuple[Any, Any]]

    def stack(self, params_list: Sequence[Any]) -> Any:
        """The parameters of N members (see :class:`BatchLaw`)."""
        return self.stacker(params_list)

    def law(self, q: Any, dq: Any, ref: Any, params: Any, memory: Any) -> tuple[Any, Any]:
        """One evaluation for the whole population (see :class:`BatchLaw`)."""
        return self.function(q, dq, ref, params, memory)

    def select(self, params: Any, keep: Any) -> Any:
        """The members ``keep`` of stacked parameters."""
        return params.take(keep)


#: Scalar law function → its population form.
BUILTIN_FORMS: dict[Callable[..., Any], BuiltinBatchLaw] = {
    scalar_operational.pd_law: BuiltinBatchLaw("pd", vop.stack_pd, vop.pd_law),
    scalar_operational.pd_mbt_law: BuiltinBatchLaw("pd-mbt", vop.stack_slotine_li, vop.pd_mbt_law),
    scalar_operational.pd_fm_law: BuiltinBatchLaw("pd-fm", vop.stack_pd_fm, vop.pd_fm_law),
    scalar_operational.slotine_li_law: BuiltinBatchLaw("slotine-li", vop.stack_slotine_li, vop.slotine_li_law),
    scalar_joint.pd_ff_law: BuiltinBatchLaw("pd-ff", vjoint.stack_pd_ff, vjoint.pd_ff_law),
    scalar_joint.sfc_ff_law: BuiltinBatchLaw("sfc-ff", vjoint.stack_sfc_ff, vjoint.sfc_ff_law),
}


def batch_form(controller: Controller) -> BatchLaw | None:
    """The population form of ``controller``'s law, or ``None`` if it has none.

    Returns
    -------
    BatchLaw or None
        ``controller.batch`` when the controller declares one, else the built-in form of its
        law, else ``None``.

    Raises
    ------
    TypeError
        When ``controller.batch`` is set but lacks ``stack`` or ``law``.
    """
    declared = controller.batch
    if declared is not None:
        if not isinstance(declared, BatchLaw):
            raise TypeError(
                f"controller {controller.name}: its batch form {declared!r} has no stack(params_list) and "
                "law(q, dq, ref, P, memory) (see hil.control.vectorised)"
            )
        return declared
    return BUILTIN_FORMS.get(controller.law)
