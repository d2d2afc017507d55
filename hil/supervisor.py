"""The controller service's state machine: one table of modes and the transitions between them.

::

    idle ──start──▶ enabling ──drives enabled──▶ running ──trajectory's end / stop──▶ idle (holding)
     ▲                 │                            │                                   │
     │                 └─ refused (drive absent) ───┤                       stop ──▶ stopping ──▶ idle
     │                                              └─ stop (end_of_run disable) ──▶ stopping ──▶ idle
     │
     └──clear-fault── fault ◀── any limit, lost frames, drive fault, bus error (from any mode)
     └──clear-fault── estop ◀── estop (from any mode)

``fault`` and ``estop`` are reachable from every mode, and left only by ``clear-fault`` (to
``idle``, drives disabled): there is no automatic resume. ``idle → running`` is the one
shortcut, for a ``start`` while holding (the drives are enabled and under control already).
Any other change is refused, i.e. the mode stays as it was: a late "running" from a loop that
met an estop while enabling cannot bring the service out of ``estop``.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum


class Mode(StrEnum):
    """A mode of the service: ``status.mode`` on the wire (the member's value, a plain string)."""

    IDLE = "idle"
    ENABLING = "enabling"
    RUNNING = "running"
    STOPPING = "stopping"
    FAULT = "fault"
    ESTOP = "estop"


#: Every mode of ``status.mode``, in the table's order.
MODES: tuple[Mode, ...] = tuple(Mode)

#: mode → the modes it may change to (besides itself).
TRANSITIONS: dict[Mode, frozenset[Mode]] = {
    Mode.IDLE: frozenset({Mode.ENABLING, Mode.RUNNING, Mode.STOPPING, Mode.FAULT, Mode.ESTOP}),
    Mode.ENABLING: frozenset({Mode.RUNNING, Mode.IDLE, Mode.STOPPING, Mode.FAULT, Mode.ESTOP}),
    Mode.RUNNING: frozenset({Mode.IDLE, Mode.STOPPING, Mode.FAULT, Mode.ESTOP}),
    Mode.STOPPING: frozenset({Mode.IDLE, Mode.FAULT, Mode.ESTOP}),
    Mode.FAULT: frozenset({Mode.IDLE, Mode.ESTOP}),
    Mode.ESTOP: frozenset({Mode.IDLE}),
}

#: Modes that only ``clear-fault`` leaves.
LATCHED = frozenset({Mode.FAULT, Mode.ESTOP})


class TransitionRefused(ValueError):
    """A mode change the table does not allow; the message names both modes and why."""


@dataclass
class Supervisor:
    """The mode, the holding flag and why the last run stopped, changed only through the table.

    Attributes
    ----------
    mode
        One of :class:`Mode`.
    holding
        ``idle`` only: the loop still holds the last point under control, drives enabled.
    stop_reason
        Why the mode is what it is (a fault's or estop's reason; None while running).
    """

    mode: Mode = Mode.IDLE
    holding: bool = False
    stop_reason: str | None = None

    def check(self, mode: Mode | str, holding: bool = False, clearing: bool = False) -> None:
        """Refuse a change the table does not allow.

        Parameters
        ----------
        mode, holding
            The mode asked for (``holding`` only with ``idle``).
        clearing
            The change is the operator's ``clear-fault`` (the only way out of a latched mode).

        Raises
        ------
        TransitionRefused
            With the reason.
        """
        if mode not in MODES:
            raise TransitionRefused(f"unknown mode {str(mode)!r}")
        if holding and mode != Mode.IDLE:
            raise TransitionRefused(f"holding is a flag of idle, not of {mode}")
        if mode == self.mode:
            return
        if mode not in TRANSITIONS[self.mode]:
            raise TransitionRefused(f"{self.mode} → {mode} is not a transition of the supervisor")
        if self.mode in LATCHED and not clearing and mode != Mode.ESTOP:
            raise TransitionRefused(f"{self.mode} is left only by clear-fault (no automatic resume)")
        if self.mode == Mode.IDLE and mode == Mode.RUNNING and not self.holding:
            raise TransitionRefused("idle → running without enabling is only a start taken over while holding")

    def change(
        self, mode: Mode | str, reason: str | None, holding: bool = False, clearing: bool = False
    ) -> tuple[Mode, bool]:
        """Change the mode (see :meth:`check`); returns the previous (mode, holding).

        ``stop_reason`` becomes ``reason`` when one is given or the mode is ``idle`` or
        ``running``; running always clears it.
        """
        self.check(mode, holding, clearing)
        before = (self.mode, self.holding)
        self.mode, self.holding = Mode(mode), holding
        if reason is not None or mode in (Mode.IDLE, Mode.RUNNING):
            self.stop_reason = reason if mode != Mode.RUNNING else None
        return before
