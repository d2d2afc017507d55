"""What a control law is: a pure function of (measured state, reference, parameters, memory).

A law maps the measured joint state (q [rad], q̇ [rad/s]) and the reference of its space (x_d,
ẋ_d, ẍ_d in operational space or q_d, q̇_d, q̈_d in joint space) to joint torques τ [N·m]. It
does no I/O, reads no clock and keeps no hidden state: anything it must remember between cycles
is the ``memory`` it receives and returns (``None`` for the six laws of the papers).
Saturation is not the law's business: the loop saturates at the lower of the robot's and the
drive's limit (the simulator at the robot's), and the drives clip their current.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

from hil.fuzzy.maps import FuzzyMatrixMap
from hil.fuzzy.takagi_sugeno import FuzzyDomainError
from hil.laws import LawError
from hil.trajectories.base import Reference, Vec2

#: law(q, dq, ref, params, memory) -> (tau, memory)
LawFunction = Callable[[Vec2, Vec2, Reference, Any, Any], tuple[Vec2, Any]]


class NonFiniteInputError(ValueError):
    """A state or reference given to a law holds NaN or ±inf.

    Attributes
    ----------
    q, dq
        The measured state [rad], [rad/s].
    reference
        The reference given.
    """

    def __init__(self, q: Vec2, dq: Vec2, reference: Reference) -> None:
        self.q = q
        self.dq = dq
        self.reference = reference
        super().__init__(
            f"non-finite input to control law: q={q}, dq={dq}, "
            f"ref pos={reference.pos}, vel={reference.vel}, acc={reference.acc}"
        )


class SingularConfigurationError(ValueError):
    """The arm is at (or numerically at) a kinematic singularity, where J⁻¹ does not exist.

    Attributes
    ----------
    q
        The measured joint angles [rad].
    """

    def __init__(self, q: Vec2) -> None:
        self.q = q
        super().__init__(f"arm at a kinematic singularity (det J = 0): q = ({q[0]:.6g}, {q[1]:.6g}) rad")


#: What a law raises when it gives no torque for its inputs: the papers' laws (a non-finite
#: input, a singularity, a fuzzy map where no rule fires) and a user law's :class:`LawError`.
#: The loop, the simulator and the batch simulator each stop on them with the time and cycle.
LAW_ERRORS = (NonFiniteInputError, SingularConfigurationError, FuzzyDomainError, LawError)

#: |det J| [m²] below which an operational-space law refuses to invert the Jacobian.
SINGULAR_DET_M2 = 1e-9


def check_finite(q: Vec2, dq: Vec2, ref: Reference) -> None:
    """Raise :class:`NonFiniteInputError` if any input is NaN or ±inf.

    One sum of all inputs is non-finite exactly when one of them is NaN or infinite (inf − inf
    is NaN too), which keeps the check to ~0.1 µs per cycle.
    """
    p, v, a = ref
    total = q[0] + q[1] + dq[0] + dq[1] + p[0] + p[1] + v[0] + v[1] + a[0] + a[1]
    if not math.isfinite(total):
        raise NonFiniteInputError(q, dq, ref)


@dataclass(frozen=True)
class Controller:
    """A configured control law, ready to be evaluated each cycle.

    Attributes
    ----------
    name
        Controller name used on the CLI, in configs and in telemetry (``pd``, ``pd-mbt``,
        ``pd-fm-accurate``, ``pd-fm-lowcost``, ``pd-ff``, ``sfc-ff``).
    law
        The law's function.
    params
        The law's frozen parameters (gains, model, maps).
    space
        ``operational`` or ``joint``: which reference the law takes.
    robot
        Name of the robot these parameters are for.
    description
        One line for tables and reports.
    maps
        The fuzzy maps the law reads (``pd-fm``), for reporting and for checking that a
        trajectory stays inside their workspace; empty for the other laws.
    batch
        The law's population-vectorised form (see ``hil.control.vectorised``), for a law that
        declares one itself (a user law); ``None`` otherwise, and the built-in laws' forms are
        found by law there.
    """

    name: str
    law: LawFunction
    params: Any
    space: str
    robot: str
    description: str
    maps: tuple[FuzzyMatrixMap, ...] = ()
    batch: Any = None

    def initial_memory(self) -> Any:
        """Memory at the start of a run (``None`` for memoryless laws)."""
        return None

    def torque(self, q: Vec2, dq: Vec2, ref: Reference, memory: Any = None) -> tuple[Vec2, Any]:
        """Evaluate the law once; see :data:`LawFunction`."""
        return self.law(q, dq, ref, self.params, memory)
