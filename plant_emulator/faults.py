"""Faults the plant emulator injects on a schedule of plant time: pure data, no bus, no clock.

A fault is written once, as a :class:`hil_common.fault_spec.FaultSpec` (``--fault
encoder-freeze:joint=1,at_s=2.0,duration_s=0.5`` or a ``[[fault]]`` table of a scenario file),
and validated here in full at construction, so a typo fails before the emulator serves a frame.
Joints are numbered from 1 in the rig's ``[[joints]]`` order. Every fault starts at plant time
``at_s`` [s] (default 0) and, where it has one, lasts ``duration_s`` [s] (default: to the end).

Kinds
-----
encoder-freeze (joint, at_s, duration_s)
    A stuck sensor: the drive still answers every SYNC with a valid ENCODER frame (the SYNC's
    counter, its status bits, a good CRC), but the count stays at its first reading at or after
    ``at_s``.
encoder-jump (joint, at_s, counts, duration_s)
    A glitch or a slipped encoder: the reported count is offset by ``counts`` (an integer, may
    be negative) from ``at_s`` on, still wrapping modulo 2**24; the offset goes when the
    duration ends.
drive-fault (joint, at_s)
    The drive's own protection trips (over-current, over-temperature, power stage): FAULT with
    code ``internal``, zero current, STATUS at once. Clear-fault then enable recovers, as for
    any fault; the fault has no duration.
drive-silent (joint, at_s, duration_s)
    A dead transceiver: the drive neither sends (no ENCODER, VELOCITY or STATUS) nor receives
    (frames to it are lost and do not feed its watchdog), so an enabled drive trips its own
    watchdog and zeroes its current, as a real drive that lost the bus. When the silence ends
    it sends STATUS at once and answers again.

The emulator walks :attr:`EmulatorFaults.events` in order as plant time passes (one float
comparison per SYNC against the next event's time) and applies each to its drives.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable, Iterator, Literal, get_args

from hil_common.fault_spec import FaultSpec, FaultSpecError

FaultKind = Literal["encoder-freeze", "encoder-jump", "drive-fault", "drive-silent"]

#: The kinds the emulator injects.
KINDS: tuple[FaultKind, ...] = get_args(FaultKind)

#: Keys each kind takes, besides ``joint`` and ``at_s``.
_EXTRA_KEYS: dict[str, tuple[str, ...]] = {
    "encoder-freeze": ("duration_s",),
    "encoder-jump": ("counts", "duration_s"),
    "drive-fault": (),
    "drive-silent": ("duration_s",),
}

#: Slack on plant-time comparisons [s]: lockstep plant time is ``cycles · period``, and
#: 50 · 0.001 need not equal 0.05 in binary floating point.
EVENT_SLACK_S = 1e-9


@dataclass(frozen=True)
class InjectedFault:
    """One validated fault of the schedule.

    Attributes
    ----------
    kind
        One of :data:`KINDS`.
    joint
        The joint, numbered from 1 in the rig's ``[[joints]]`` order.
    at_s
        Plant time it starts [s].
    duration_s
        How long it lasts [s]; ``None``: to the end of the run (``drive-fault``: always None).
    counts
        ``encoder-jump``: the offset added to the count [counts]; 0 otherwise.
    source
        Where it was written (``--fault '…'`` or ``file: fault[i]``), for messages.
    """

    kind: FaultKind
    joint: int
    at_s: float
    duration_s: float | None = None
    counts: int = 0
    source: str = ""

    @property
    def index(self) -> int:
        """The joint's 0-based index (into ``rig.joints`` and ``Emulator.drives``)."""
        return self.joint - 1

    @property
    def end_s(self) -> float:
        """Plant time it ends [s]; ``inf`` when it lasts to the end."""
        return math.inf if self.duration_s is None else self.at_s + self.duration_s

    @classmethod
    def from_spec(cls, spec: FaultSpec, joints: int = 2) -> "InjectedFault":
        """Validate ``spec`` for an arm of ``joints`` joints.

        Raises
        ------
        FaultSpecError
            For an unknown kind, an unknown, missing or out-of-range key; the message names the
            fault as written and the key.
        """
        if spec.kind not in _EXTRA_KEYS:
            raise spec.unknown_kind(KINDS)
        kind: FaultKind = spec.kind  # type: ignore[assignment]  # checked just above
        joint = spec.integer("joint", minimum=1, maximum=joints)
        at_s = spec.number("at_s", 0.0, minimum=0.0)
        extra = _EXTRA_KEYS[kind]
        counts = spec.integer("counts") if "counts" in extra else 0
        duration_s: float | None = None
        if "duration_s" in extra and "duration_s" in spec.params:
            duration_s = spec.number("duration_s", minimum=0.0)
            if duration_s == 0.0:  # it would end before it started: say so rather than do nothing
                raise FaultSpecError(f"{spec.source}: duration_s: must be positive, got 0")
        spec.finish()
        return cls(kind, joint, at_s, duration_s, counts, spec.source)


@dataclass(frozen=True)
class FaultEvent:
    """A fault starting or ending, at plant time ``time_s`` [s].

    Attributes
    ----------
    time_s
        Plant time [s].
    starts
        True at the fault's start, False at its end.
    fault
        Index of the fault in :attr:`EmulatorFaults.faults`.
    """

    time_s: float
    starts: bool
    fault: int


class EmulatorFaults:
    """A validated fault schedule for :class:`plant_emulator.emulator.Emulator`.

    Parameters
    ----------
    specs
        The faults as written (:func:`hil_common.fault_spec.parse_fault`,
        :func:`hil_common.fault_spec.load_fault_file`), in order.
    joints
        The arm's joint count: ``joint`` must be 1..joints.

    Raises
    ------
    FaultSpecError
        For the first fault that cannot be injected as written (names it and the key).

    Attributes
    ----------
    faults
        The validated faults, in the order given.
    events
        Every start and end, by plant time; at the same instant ends come before starts (a
        freeze that ends as another starts re-reads the encoder), otherwise in the order given.
    """

    def __init__(self, specs: Iterable[FaultSpec] = (), joints: int = 2) -> None:
        self.joints = joints
        self.faults: tuple[InjectedFault, ...] = tuple(InjectedFault.from_spec(spec, joints) for spec in specs)
        events = [FaultEvent(fault.at_s, True, i) for i, fault in enumerate(self.faults)]
        events += [
            FaultEvent(fault.end_s, False, i) for i, fault in enumerate(self.faults) if fault.duration_s is not None
        ]
        self.events: tuple[FaultEvent, ...] = tuple(sorted(events, key=lambda e: (e.time_s, e.starts, e.fault)))

    def __len__(self) -> int:
        return len(self.faults)

    def __iter__(self) -> Iterator[InjectedFault]:
        return iter(self.faults)

    def __repr__(self) -> str:
        return f"EmulatorFaults({list(self.faults)!r})"
