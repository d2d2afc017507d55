"""The requests the controller service queues for the loop (or, between runs, its main thread).

One dataclass per kind of request, each with the fields it carries: the loop and the service
tell them apart by type. Every request is answered once (:meth:`LoopRequest.answer`) and goes
through the stages of :class:`Stage`, so that one its sender gave up on is never carried out.
"""

from __future__ import annotations

import threading
from dataclasses import KW_ONLY, dataclass, field
from enum import StrEnum
from typing import Any, ClassVar

from hil.control.base import Controller
from hil.trajectories.base import Trajectory


class Stage(StrEnum):
    """Where a request is: ``queued`` → ``taken`` (the main thread has it, a start not yet
    enabling the drives) → ``committed`` (carried out, whatever comes); ``withdrawn``: its
    sender gave up first."""

    QUEUED = "queued"
    TAKEN = "taken"
    COMMITTED = "committed"
    WITHDRAWN = "withdrawn"


class StopCause(StrEnum):
    """Who asked for a stop."""

    #: The ``stop`` command: the rig's ``end_of_run`` decides between hold and disable.
    COMMAND = "command"
    #: The service shutting down: the drives are disabled even where the rig would hold.
    SHUTDOWN = "shutdown"
    #: The Zenoh link lost (the rig's ``[service] zenoh_loss = "stop"``): as the command.
    ZENOH_LOSS = "zenoh-loss"


@dataclass
class LoopRequest:
    """What every request has: its answer, and its stage.

    Attributes
    ----------
    verb
        The request's name in its messages (``start``, ``stop``, ``estop``, ``switch``,
        ``clear-fault``).
    ok, message
        The answer, set before :attr:`done`.
    stage
        See :class:`Stage`.
    zeroed_ns
        An estop's: monotonic [ns] of the zero currents it caused (for its reply).
    """

    verb: ClassVar[str] = "request"
    _: KW_ONLY
    ok: bool = False
    message: str = ""
    done: threading.Event = field(default_factory=threading.Event)
    stage: Stage = Stage.QUEUED
    zeroed_ns: int | None = None
    _stage_lock: threading.Lock = field(default_factory=threading.Lock, repr=False, compare=False)

    def answer(self, ok: bool, message: str) -> None:
        """Set the answer and wake whoever waits for it."""
        self.ok, self.message = ok, message
        self.done.set()

    def claim(self, commit: bool = True) -> bool:
        """Take the request to carry it out; False when its sender withdrew it first.
        ``commit`` False: taken, but still withdrawable until :meth:`claim` commits it (a
        start is committed just before the drives are enabled)."""
        with self._stage_lock:
            if self.stage == Stage.WITHDRAWN:
                return False
            if self.stage != Stage.COMMITTED:
                self.stage = Stage.COMMITTED if commit else Stage.TAKEN
            return True

    def withdraw(self) -> bool:
        """The sender gives up (its deadline passed): True when nothing was done and nothing
        will be; False when it is committed (under way or done)."""
        with self._stage_lock:
            if self.stage == Stage.COMMITTED:
                return False
            self.stage = Stage.WITHDRAWN
            return True


@dataclass
class StartRequest(LoopRequest):
    """Start a run (between runs, or the next one while holding: a handover).

    Attributes
    ----------
    controller, trajectory
        The run's law and reference, checked against each other.
    args
        The ``start`` command's payload keys.
    """

    verb: ClassVar[str] = "start"
    controller: Controller
    trajectory: Trajectory
    args: dict[str, Any] = field(default_factory=dict)


@dataclass
class StopRequest(LoopRequest):
    """Stop the run: hold or disable as the rig's ``end_of_run`` says, or disable (``cause``
    :attr:`StopCause.SHUTDOWN`)."""

    verb: ClassVar[str] = "stop"
    cause: StopCause = StopCause.COMMAND

    @property
    def disables(self) -> bool:
        """The drives are disabled whatever the rig's ``end_of_run``."""
        return self.cause == StopCause.SHUTDOWN


@dataclass
class EstopRequest(LoopRequest):
    """Emergency stop: zero current and DISABLE at the next cycle boundary, first of all.

    Attributes
    ----------
    reason
        Why (printable), in the stop's reason.
    """

    verb: ClassVar[str] = "estop"
    reason: str = "requested"


@dataclass
class SwitchRequest(LoopRequest):
    """Switch the running loop to ``controller``, bumpless."""

    verb: ClassVar[str] = "switch"
    controller: Controller


@dataclass
class ClearFaultRequest(LoopRequest):
    """Clear the drives' fault (the main thread, between runs)."""

    verb: ClassVar[str] = "clear-fault"
