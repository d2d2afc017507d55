"""The telemetry pump: a thread that drains what the control loop produced into the sinks.

The loop never touches a sink. Once per cycle it appends one :class:`CycleSample` to
:attr:`TelemetryPump.samples`, a bounded deque; everything else (forward kinematics for x, the
error, encoding, ``put``) happens on this thread, in the sinks (:mod:`hil.telemetry.sinks`),
which wakes every millisecond. Measured on this host, a direct Zenoh ``put`` from a 1 kHz loop
costs 19–41 µs per cycle (waking Zenoh's TX thread), the hand-off (building the sample,
appending it) about 1 µs (docs/zenoh.md, "Cost in the loop").

State samples are dropped, never waited for, in realtime: the deque keeps the newest
:data:`REALTIME_BACKLOG` samples (and the Zenoh sink uses congestion control DROP). In lockstep
there is no period to keep, so nothing is dropped: the sinks may block, and the loop waits
(:meth:`TelemetryPump.wait_for_room`) while more than :data:`LOCKSTEP_BACKLOG` samples are
queued — but never longer than :data:`LOCKSTEP_MAX_WAIT_S` at a time, since the drives'
lockstep watchdog runs on the wall clock: a subscriber that stops reading (a recorder under
SIGSTOP) then costs samples (the oldest beyond :data:`LOCKSTEP_MAX_BACKLOG`, counted as
dropped), not a watchdog fault. Status, stats and events go to the sinks from this thread too.

When the loop is paced by the clock it tells the pump its cycle origin
(:meth:`TelemetryPump.align`), and the thread then wakes in the middle of each period, between
two cycles' work, instead of every millisecond at a random phase: the GIL it takes to encode and
put is then not taken from a cycle in progress.

Stats are computed here from the samples (their lateness, compute and latency fields) and from
the drive client's frame counters, once per second.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Sequence
from typing import Any, Callable

import numpy as np

from hil.telemetry import messages
from hil.telemetry.sinks import SinkClosed, TelemetrySink, Topic
from hil.telemetry.state import CycleSample

#: Samples kept while the pump's thread is late, in realtime (older ones are dropped) [samples].
REALTIME_BACKLOG = 4096
#: Samples queued before a lockstep loop waits for the pump [samples].
LOCKSTEP_BACKLOG = 2048
#: The longest a lockstep loop waits for the pump at once [s] (below the rigs' 1-s
#: lockstep wall-clock watchdog).
LOCKSTEP_MAX_WAIT_S = 0.25
#: Samples kept in lockstep when the pump is stuck (older ones are dropped) [samples].
LOCKSTEP_MAX_BACKLOG = 65536
#: How often the pump's thread wakes when the loop is not paced [s].
WAKE_S = 0.001
#: Period of stats and of the status heartbeat [s].
STATS_PERIOD_S = 1.0

#: Stats keys of the loop's timing, None when no sample came in the window.
_TIMING_KEYS = ("lateness_us_p50", "lateness_us_p99", "lateness_us_max", "compute_us_p50", "compute_us_max")


def until_wake_ns(now_ns: int, pace: tuple[int, int] | None) -> int:
    """How long the thread sleeps from ``now_ns`` [ns]: :data:`WAKE_S` when the loop is not
    paced, else until the next middle of a period, ``mid + j·period`` > ``now_ns`` for
    ``pace = (mid, period)`` (monotonic [ns])."""
    if pace is None:
        return int(WAKE_S * 1e9)
    mid, period = pace
    return mid + ((now_ns - mid) // period + 1) * period - now_ns


class TelemetryPump:
    """Drains a rig's state samples and messages into its sinks from its own thread, paced by
    the loop, and computes the stats.

    Parameters
    ----------
    sinks
        Where everything goes, in this order.
    period_s
        Control period [s], for deadline misses.
    lossless
        Lockstep: wait instead of dropping (see the module docstring).
    status
        Returns the current status message (called from this thread at 1 Hz and when
        :meth:`status_changed` was called).
    bus_counters
        Returns (frames, data bytes) the controller put on and took off the bus so far.
    bitrate_bit_s
        The bus bit rate [bit/s], for the load.
    """

    def __init__(
        self,
        sinks: Sequence[TelemetrySink],
        period_s: float,
        lossless: bool,
        status: Callable[[], dict[str, Any]],
        bus_counters: Callable[[], tuple[int, int]],
        bitrate_bit_s: int,
    ) -> None:
        self.sinks = tuple(sinks)
        self.period_ns = int(round(period_s * 1e9))
        self.lossless = lossless
        self.status = status
        self.bus_counters = bus_counters
        self.bitrate_bit_s = bitrate_bit_s
        #: The loop appends one :class:`CycleSample` per cycle.
        self.samples: deque[CycleSample] = deque(maxlen=LOCKSTEP_MAX_BACKLOG if lossless else REALTIME_BACKLOG)
        self._messages: deque[tuple[Topic, bytes]] = deque()
        self._pace: tuple[int, int] | None = None  # the middle of the loop's periods, and their length [ns]
        self._status_due = threading.Event()
        self._running = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="hil-telemetry", daemon=True)
        self._last: tuple[int, int] = (-1, -1)  # (run, cycle) of the last sample seen
        self._window: list[tuple[int, int, int]] = []  # (lateness, compute, latency) [ns]
        #: State samples handed to the sinks, and those lost before (the deque was full).
        self.published = 0
        self.dropped = 0
        self._published_at_stats = 0
        self._dropped_at_stats = 0
        self._bus_at_stats = (0, 0)
        self._stats_at_ns = 0

    # -- from any thread -----------------------------------------------------------------

    @property
    def last_cycle(self) -> int | None:
        """Cycle index of the loop's newest sample: the last one queued, else the last one
        published (None before the first). In lockstep the queue can be thousands of cycles
        ahead of what was published."""
        try:
            return int(self.samples[-1].cycle)
        except IndexError:  # nothing queued (or emptied by the pump just now)
            return self._last[1] if self._last[0] >= 0 else None

    def start(self) -> None:
        """Start the thread."""
        self._stats_at_ns = time.monotonic_ns()
        self._bus_at_stats = self.bus_counters()
        self._running.set()
        self._thread.start()

    def stop(self) -> None:
        """Publish what is queued, a last status, then stop the thread and close the sinks."""
        if self._running.is_set():
            self._running.clear()
            self._thread.join(timeout=10.0)
        self._publish_pending()
        self._put_status()
        for sink in self.sinks:
            sink.close()

    def event(self, kind: str, message: str, level: str = "info", **data: Any) -> None:
        """Queue an event (:func:`hil.telemetry.messages.event`)."""
        self._messages.append(
            (Topic.EVENTS, messages.dumps(messages.event(kind, message, time.monotonic_ns(), level, **data)))
        )

    def status_changed(self) -> None:
        """Publish the status soon (within a wake-up)."""
        self._status_due.set()

    def align(self, origin_ns: int, period_ns: int) -> None:
        """The loop's cycles are due at ``origin_ns + k·period_ns`` (monotonic [ns]): wake
        half a period after each."""
        self._pace = (origin_ns + period_ns // 2, period_ns)

    def unalign(self) -> None:
        """The loop is no longer paced (its run ended): wake every :data:`WAKE_S` again."""
        self._pace = None

    def wait_for_room(self) -> None:
        """Lockstep: block while more than :data:`LOCKSTEP_BACKLOG` samples are queued, for at
        most :data:`LOCKSTEP_MAX_WAIT_S`."""
        samples = self.samples
        give_up = time.monotonic() + LOCKSTEP_MAX_WAIT_S
        while len(samples) > LOCKSTEP_BACKLOG and self._running.is_set() and time.monotonic() < give_up:
            time.sleep(WAKE_S)

    # -- the thread ----------------------------------------------------------------------

    def _serve(self) -> None:
        while self._running.is_set():
            time.sleep(until_wake_ns(time.monotonic_ns(), self._pace) / 1e9)
            try:
                self._publish_pending()
                now = time.monotonic_ns()
                if now - self._stats_at_ns >= STATS_PERIOD_S * 1e9:
                    self._put_stats(now)
                    self._status_due.set()
                if self._status_due.is_set():
                    self._status_due.clear()
                    self._put_status()
            except SinkClosed:  # a session closed under us: nothing more to publish
                return

    def _publish_pending(self) -> None:
        samples, sinks = self.samples, self.sinks
        # Only what is queued now: a lockstep loop appends as fast as this drains, and
        # ``while samples`` would hold events and status back until the run's end.
        for _ in range(len(samples)):
            sample = samples.popleft()
            self._count(sample)
            for sink in sinks:
                sink.put_sample(sample)
            self.published += 1
        pending = self._messages
        while pending:
            topic, payload = pending.popleft()
            self._put(topic, payload)

    def _count(self, sample: CycleSample) -> None:
        """Note a sample for the stats: its timing, and the cycles lost before it."""
        run, cycle = sample.run, sample.cycle
        last_run, last_cycle = self._last
        if run == last_run and cycle > last_cycle + 1:
            self.dropped += cycle - last_cycle - 1  # the deque was full: the oldest went
        self._last = (run, cycle)
        self._window.append((sample.lateness_ns, sample.compute_ns, sample.latency_ns))

    def _put(self, topic: Topic, payload: bytes) -> None:
        for sink in self.sinks:
            sink.put_message(topic, payload)

    def _put_status(self) -> None:
        self._put(Topic.STATUS, messages.dumps(self.status()))

    def _put_stats(self, now_ns: int) -> None:
        window, self._window = self._window, []
        window_s = (now_ns - self._stats_at_ns) / 1e9
        frames, data_bytes = self.bus_counters()
        frames_d, bytes_d = frames - self._bus_at_stats[0], data_bytes - self._bus_at_stats[1]
        # nominal bits of a standard data frame: 47 of framing + 8 per data byte (no stuffing)
        bits = 47 * frames_d + 8 * bytes_d
        stats: dict[str, Any] = {"window_s": window_s, "cycles": len(window), **self._timing(window)}
        stats.update(
            bus_load_fraction=bits / (self.bitrate_bit_s * window_s) if window_s > 0 else None,
            bus_frames_per_s=frames_d / window_s if window_s > 0 else None,
            telemetry_published=self.published - self._published_at_stats,
            telemetry_dropped=self.dropped - self._dropped_at_stats,
            telemetry_dropped_total=self.dropped,
            stamp_ns=now_ns,
        )
        self._published_at_stats, self._dropped_at_stats = self.published, self.dropped
        self._bus_at_stats, self._stats_at_ns = (frames, data_bytes), now_ns
        self._put(Topic.STATS, messages.dumps(stats))

    def _timing(self, window: list[tuple[int, int, int]]) -> dict[str, Any]:
        """The stats of the loop's timing over a window of (lateness, compute, latency) [ns]."""
        if not window:
            return {**dict.fromkeys(_TIMING_KEYS, None), "deadline_misses": 0}
        timing = np.array(window, dtype=np.int64)
        lateness_us, compute_us = timing[:, 0] / 1000.0, timing[:, 1] / 1000.0
        p50, p99 = np.percentile(lateness_us, (50, 99))
        return {
            "lateness_us_p50": float(p50),
            "lateness_us_p99": float(p99),
            "lateness_us_max": float(lateness_us.max()),
            "compute_us_p50": float(np.median(compute_us)),
            "compute_us_max": float(compute_us.max()),
            "deadline_misses": int(np.count_nonzero(timing[:, 0] + timing[:, 2] > self.period_ns)),
        }
