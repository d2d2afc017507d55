"""What the monitor knows about a rig: the latest status, stats and sample, the samples of
the last refresh, recent events, who is alive, and counts of what arrived.

Pure: no Zenoh, no terminal. :mod:`hil.monitor.feed` fills it, :mod:`hil.monitor.view`
draws it.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Any

#: Processes the view always lists, alive or not.
PROCESSES = ("controller", "emulator", "recorder")

#: Events kept for the view.
EVENTS_KEPT = 6

#: Refresh timings kept for the view's median and max.
TIMINGS_KEPT = 50


@dataclass
class CycleCounter:
    """Counts state samples and the holes in their cycle indices.

    Within one run the cycle index ``k`` goes up by one per sample; a jump is a gap (samples
    the publisher dropped, the network lost or the monitor's ring overwrote). A new run
    number starts counting afresh. An index that does not go up is counted apart.

    Attributes
    ----------
    received
        Samples counted.
    gaps
        Jumps in the cycle index within a run.
    missing
        Samples those jumps skipped.
    backwards
        Samples whose index did not go up (repeated or reordered).
    run, last_cycle
        Run number and cycle index of the last sample counted (None before the first).
    """

    received: int = 0
    gaps: int = 0
    missing: int = 0
    backwards: int = 0
    run: int | None = None
    last_cycle: int | None = None

    def add(self, run: int, cycle: int) -> None:
        """Count one sample of run ``run`` at cycle index ``cycle``."""
        self.received += 1
        if self.run == run and self.last_cycle is not None:
            step = cycle - self.last_cycle
            if step > 1:
                self.gaps += 1
                self.missing += step - 1
            elif step < 1:
                self.backwards += 1
                return
        self.run, self.last_cycle = run, cycle


@dataclass
class MonitorState:
    """Everything the view shows.

    Attributes
    ----------
    rig
        The rig's name.
    status, stats
        The latest ``hil/<rig>/status`` and ``stats`` messages (None before the first).
    status_at_s, stats_at_s
        When they arrived (monotonic clock of the monitor) [s].
    latest
        The latest decoded state sample (fields as in :data:`hil.telemetry.state.FIELDS`).
    latest_at_s
        When it arrived [s].
    window
        The samples of the last refresh, oldest first.
    window_s
        The time the window spans: since the refresh before [s] (0 for the first).
    window_at_s
        When the window was started [s] (None before the first).
    events
        The last :data:`EVENTS_KEPT` events, oldest first.
    alive
        Process → True (token present), False (token gone) or None (never seen).
    counter
        Samples received and gaps.
    undecodable
        State samples and messages that could not be decoded.
    frames
        Refreshes drawn so far.
    refresh_ms
        Drain plus render time of the last :data:`TIMINGS_KEPT` refreshes [ms].
    started_at_s
        When the monitor started [s].
    """

    rig: str
    status: dict[str, Any] | None = None
    status_at_s: float | None = None
    stats: dict[str, Any] | None = None
    stats_at_s: float | None = None
    latest: dict[str, Any] | None = None
    latest_at_s: float | None = None
    window: list[dict[str, Any]] = field(default_factory=list)
    window_s: float = 0.0
    window_at_s: float | None = None
    events: deque[dict[str, Any]] = field(default_factory=lambda: deque(maxlen=EVENTS_KEPT))
    alive: dict[str, bool | None] = field(default_factory=lambda: dict.fromkeys(PROCESSES))
    counter: CycleCounter = field(default_factory=CycleCounter)
    undecodable: int = 0
    frames: int = 0
    refresh_ms: deque[float] = field(default_factory=lambda: deque(maxlen=TIMINGS_KEPT))
    started_at_s: float = 0.0

    def begin_window(self, now_s: float) -> None:
        """Start the samples of a refresh at ``now_s`` [s]: they are those since the last one."""
        self.window = []
        self.window_s = now_s - self.window_at_s if self.window_at_s is not None else 0.0
        self.window_at_s = now_s

    def add_sample(self, sample: dict[str, Any], now_s: float) -> None:
        """One decoded state sample, arrived at ``now_s`` [s]."""
        self.counter.add(int(sample["run"]), int(sample["cycle"]))
        self.window.append(sample)
        self.latest, self.latest_at_s = sample, now_s

    def set_status(self, status: dict[str, Any], now_s: float) -> None:
        """A ``status`` message, arrived at ``now_s`` [s]."""
        self.status, self.status_at_s = status, now_s

    def set_stats(self, stats: dict[str, Any], now_s: float) -> None:
        """A ``stats`` message, arrived at ``now_s`` [s]."""
        self.stats, self.stats_at_s = stats, now_s

    def add_event(self, event: dict[str, Any]) -> None:
        """An ``events`` message."""
        self.events.append(event)

    def set_alive(self, process: str, alive: bool) -> None:
        """The liveliness token of ``process`` appeared (True) or went away (False)."""
        self.alive[process] = alive

    def add_refresh(self, ms: float) -> None:
        """One refresh drawn, whose drain and render took ``ms`` [ms]."""
        self.frames += 1
        self.refresh_ms.append(ms)
