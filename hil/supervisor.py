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

#: Every mode of ``status.mode``.
MODES = ("idle", "enabling", "running", "stopping", "fault", "estop")

#: mode → the modes it may change to (besides itself).
TRANSITIONS: dict[str, frozenset[str]] = {
    "idle": frozenset({"enabling", "running", "stopping", "fault", "estop"}),
    "enabling": frozenset({"running", "idle", "stopping", "fault", "estop"}),
    "running": frozenset({"idle", "stopping", "fault", "estop"}),
    "stopping": frozenset({"idle", "fault", "estop"}),
    "fault": frozenset({"idle", "estop"}),
    "estop": frozenset({"idle"}),
}

#: Modes that only ``clear-fault`` leaves.
LATCHED = frozenset({"fault", "estop"})


class TransitionRefused(ValueError):
    """A mode change the table does not allow; the message names both modes and why."""


@dataclass
class Supervisor:
    """The mode, the holding flag and why the last run stopped, changed only through the table.

    Attributes
    ----------
    mode
        One of :data:`MODES`.
    holding
        ``idle`` only: the loop still holds the last point under control, drives enabled.
    stop_reason
        Why the mode is what it is (a fault's or estop's reason; None while running).
    """

    mode: str = "idle"
    holding: bool = False
    stop_reason: str | None = None

    def check(self, mode: str, holding: bool = False, clearing: bool = False) -> None:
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
            raise TransitionRefused(f"unknown mode {mode!r}")
        if holding and mode != "idle":
            raise TransitionRefused(f"holding is a flag of idle, not of {mode}")
        if mode == self.mode:
            return
        if mode not in TRANSITIONS[self.mode]:
            raise TransitionRefused(f"{self.mode} → {mode} is not a transition of the supervisor")
        if self.mode in LATCHED and not clearing and mode != "estop":
            raise TransitionRefused(f"{self.mode} is left only by clear-fault (no automatic resume)")
        if self.mode == "idle" and mode == "running" and not self.holding:
            raise TransitionRefused("idle → running without enabling is only a start taken over while holding")

    def change(self, mode: str, reason: str | None, holding: bool = False, clearing: bool = False) -> tuple[str, bool]:
        """Change the mode (see :meth:`check`); returns the previous (mode, holding).

        ``stop_reason`` becomes ``reason`` when one is given or the mode is ``idle`` or
        ``running``; running always clears it.
        """
        self.check(mode, holding, clearing)
        before = (self.mode, self.holding)
        self.mode, self.holding = mode, holding
        if reason is not None or mode in ("idle", "running"):
            self.stop_reason = reason if mode != "running" else None
        return before
