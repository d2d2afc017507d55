"""What a run of the controller loop leaves: how it ended, what stopped it, how fast the drives
were safe.

The stop kinds and the loop's endings are :class:`~enum.StrEnum` members: they reach the wire
(the ``fault`` event's ``stop_kind``, the run's messages) as their values, the strings they
always were. A stop carries its kind and its cycle as fields (:class:`Stop`): nobody reads them
back out of the human-readable reason.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from enum import StrEnum
from typing import TYPE_CHECKING, Any

from hil.loop.timing import CycleTimes
from hil.run.record import Run

if TYPE_CHECKING:
    from hil.loop.requests import LoopRequest


class StopKind(StrEnum):
    """What stopped a run: the ``fault`` event's ``stop_kind`` (the value, on the wire)."""

    # the supervisor's limits (rig [safety], hil.loop.limits)
    POSITION = "position"
    WORKSPACE = "workspace"
    VELOCITY = "velocity"
    ENCODER_JUMP = "encoder-jump"
    ENCODER_FROZEN = "encoder-frozen"
    TORQUE = "torque"
    TORQUE_RATE = "torque-rate"
    CORRUPTED_FRAMES = "corrupted-frames"
    ERROR_FRAMES = "error-frames"
    BUS_OFF = "bus-off"
    # the loop's own
    ENCODER_MISSING = "encoder-missing"
    DRIVE_FAULT = "drive-fault"
    LAW_ERROR = "law-error"
    LAW_OVERRUN = "law-overrun"  # a user law over its time budget (hil.control.user_laws)
    NON_FINITE_TORQUE = "non-finite-torque"
    BUS_ERROR = "bus-error"
    NO_FIRST_SAMPLE = "no-first-sample"
    # a request
    ESTOP = "estop"
    STOPPED = "stopped"


class LoopEnd(StrEnum):
    """How a run of the loop ended (:attr:`LoopOutcome.ended`)."""

    #: The trajectory's end, drives disabled.
    COMPLETED = "completed"
    #: A stop request.
    STOPPED = "stopped"
    ESTOP = "estop"
    #: A safe stop (see :attr:`LoopOutcome.stop`).
    SAFE_STOP = "safe-stop"
    #: A start request while holding: the drives stay enabled for the next run.
    HANDOVER = "handover"
    #: The trajectory ended and the loop went on holding (only seen by ``on_trajectory_end``).
    HELD = "held"


class LoopPhase(StrEnum):
    """The loop's phase, told to the service as it changes (``ServiceHooks.on_mode``)."""

    #: Before the drives are enabled.
    ENABLING = "enabling"
    #: The drives enabled, the first cycle about to run.
    RUNNING = "running"
    #: Past the trajectory (or a stop): holding the last point under control.
    HOLDING = "holding"
    #: The drives being zeroed and disabled.
    STOPPING = "stopping"


@dataclass
class TimeToSafe:
    """How fast a stop made the drives safe; its JSON form (:meth:`as_dict`) is the ``fault``
    event's ``time_to_safe``.

    Attributes
    ----------
    detected_ns
        Monotonic [ns] of the detection.
    joint
        The joint of the violated limit (0-based), None for the others.
    lateness_us
        How late the detecting cycle woke [µs]; paced cycles only (a host stall shows here).
    lateness_us_recent_max
        The largest lateness of the 100 cycles before [µs]; paced trajectory cycles only.
    zeroed_ns, confirmed_ns
        Monotonic [ns] of the zero currents going out, of the last drive confirming in STATUS
        (None if one did not).
    zeroed_after_us, confirmed_after_ms
        The delays from the detection [µs], [ms].
    """

    detected_ns: int
    joint: int | None
    lateness_us: float | None
    lateness_us_recent_max: float | None
    zeroed_ns: int | None = None
    confirmed_ns: int | None = None
    zeroed_after_us: float | None = None
    confirmed_after_ms: float | None = None

    def as_dict(self) -> dict[str, Any]:
        """The JSON form, its keys in the order they always had (the fields' order)."""
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class Approach:
    """The move to the trajectory's first point before its time starts (rig ``[approach]``); its
    JSON form (:meth:`as_dict`) is the run's ``approach`` and the ``approach`` event's data.

    Attributes
    ----------
    policy
        The rig's approach policy.
    from_rad, to_rad, distance_rad
        Where the arm was, the first point, and |from − to| per joint [rad].
    move_s, settle_s
        The move, and the rest after it [s].
    duration_s, cycles
        Both, rounded up to whole cycles [s], and those cycles.
    peak_speed_rad_s, peak_accel_rad_s2
        Per joint, the peaks of the move's reference [rad/s], [rad/s²].
    """

    policy: str
    from_rad: tuple[float, float]
    to_rad: tuple[float, float]
    distance_rad: tuple[float, float]
    move_s: float
    settle_s: float
    duration_s: float
    cycles: int
    peak_speed_rad_s: tuple[float, float]
    peak_accel_rad_s2: tuple[float, float]

    def as_dict(self) -> dict[str, Any]:
        """The JSON form: the fields in their order, per-joint pairs as lists."""
        return {
            f.name: list(value) if isinstance(value := getattr(self, f.name), tuple) else value
            for f in dataclasses.fields(self)
        }


@dataclass
class Stop:
    """What stopped a run, and when.

    Attributes
    ----------
    kind
        What stopped it.
    cycle
        The trajectory cycle it was detected in (the reason's t = cycle · period; negative
        during the approach to the first point).
    reason
        The human-readable reason (the run's ``stop_reason``); None for a stop of a hold.
    safe
        How fast the drives were made safe; None for a stop into a hold (the drives stay under
        control).
    """

    kind: StopKind
    cycle: int
    reason: str | None
    safe: TimeToSafe | None = None


@dataclass
class LoopOutcome:
    """What a run of the loop leaves.

    Attributes
    ----------
    run
        The time series of the cycles that ran (measured q, estimated q̇, commanded torque).
    times
        Per-cycle timing.
    stop
        None when the run completed (or the trajectory ended into a hold); else what stopped it
        (:attr:`stop_reason`, :attr:`stop_kind`, :attr:`time_to_safe` read it).
    encoder_misses
        Missed ENCODER frames per joint over the run.
    rejected
        Rejected frames per kind.
    rss_mb_start, rss_mb_end
        Resident set size of the process before the first cycle (every per-cycle array
        allocated and written) and after the last [MB].
    notes
        One line each on realtime set-up (priority, memory locking).
    ended
        How the loop ended (:class:`LoopEnd`).
    handover
        The start request to hand to the next run (``ended`` is ``handover``).
    closing
        The stop or estop request that ended the run, not yet answered: its message is set,
        and whoever runs the loop answers it once the drives are disabled and the outcome
        is dealt with (the controller service: once its mode says so).
    approach
        None when the trajectory started at once; else the move to its first point.
    """

    run: Run
    times: CycleTimes
    stop: Stop | None
    encoder_misses: list[int]
    rejected: dict[str, int]
    rss_mb_start: float
    rss_mb_end: float
    notes: list[str] = field(default_factory=list)
    ended: LoopEnd = LoopEnd.COMPLETED
    handover: LoopRequest | None = None
    closing: LoopRequest | None = None
    approach: Approach | None = None

    @property
    def stop_reason(self) -> str | None:
        """None when the run completed; else why it stopped (human-readable)."""
        return None if self.stop is None else self.stop.reason

    @property
    def stop_kind(self) -> StopKind | None:
        """What stopped the run (None: it completed)."""
        return None if self.stop is None else self.stop.kind

    @property
    def stop_cycle(self) -> int | None:
        """The trajectory cycle the stop was detected in (None: the run completed)."""
        return None if self.stop is None else self.stop.cycle

    @property
    def time_to_safe(self) -> dict[str, Any] | None:
        """For a stop of the drives, :meth:`TimeToSafe.as_dict` (the ``fault`` event's
        ``time_to_safe``); else None."""
        return None if self.stop is None or self.stop.safe is None else self.stop.safe.as_dict()
