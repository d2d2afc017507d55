"""Per-cycle timing of the controller loop, kept in arrays allocated before the run.

Three numbers per cycle, all from the one monotonic clock [ns]:

- wake-up lateness: when the cycle started minus when it was due (realtime; 0 in lockstep,
  where a cycle is due as soon as the previous one ends);
- compute time: velocity estimate, reference, law, saturation and current scaling;
- SYNC-to-last-command latency: from sending SYNC to sending the last CURRENT_CMD;
- busy time: from waking to the end of the cycle's work, the telemetry hand-off included
  (what ``hil bench telemetry`` compares with and without telemetry).

A deadline miss is a cycle whose last command went out after the end of its period (due time
plus one period), i.e. later than the drives' next SYNC would latch it.
"""

from __future__ import annotations

from typing import Any

import numpy as np

#: Summary keys added to a run's result, in order.
TIMING_KEYS = (
    "timing",
    "cycles",
    "lateness_us_p50",
    "lateness_us_p99",
    "lateness_us_max",
    "compute_us_p50",
    "compute_us_p99",
    "compute_us_max",
    "latency_us_p50",
    "latency_us_p99",
    "latency_us_max",
    "busy_us_p50",
    "busy_us_p99",
    "busy_us_max",
    "deadline_misses",
    "deadline_miss_fraction",
)


class CycleTimes:
    """Preallocated per-cycle timing: memory is fixed before the first cycle.

    Parameters
    ----------
    cycles
        How many cycles the run can have.
    period_ns
        The control period [ns].
    """

    def __init__(self, cycles: int, period_ns: int) -> None:
        self.period_ns = period_ns
        # np.full writes every page now, so the resident memory does not grow during the run
        self.lateness_ns = np.full(cycles, 0, dtype=np.int64)
        self.compute_ns = np.full(cycles, 0, dtype=np.int64)
        self.latency_ns = np.full(cycles, 0, dtype=np.int64)
        self.busy_ns = np.full(cycles, 0, dtype=np.int64)
        self.count = 0

    def record(self, lateness_ns: int, compute_ns: int, latency_ns: int, busy_ns: int = 0) -> None:
        """Keep one cycle's numbers [ns]."""
        k = self.count
        self.lateness_ns[k] = lateness_ns
        self.compute_ns[k] = compute_ns
        self.latency_ns[k] = latency_ns
        self.busy_ns[k] = busy_ns
        self.count = k + 1

    def summary(self, timing: str) -> dict[str, Any]:
        """p50 / p99 / max [µs] of each number and the deadline misses; keys :data:`TIMING_KEYS`."""
        n = self.count
        result: dict[str, Any] = {"timing": timing, "cycles": n}
        for name, values in (
            ("lateness", self.lateness_ns),
            ("compute", self.compute_ns),
            ("latency", self.latency_ns),
            ("busy", self.busy_ns),
        ):
            used = values[:n]
            p50, p99 = (np.percentile(used, (50, 99)) / 1000.0) if n else (None, None)
            result[f"{name}_us_p50"] = None if p50 is None else float(p50)
            result[f"{name}_us_p99"] = None if p99 is None else float(p99)
            result[f"{name}_us_max"] = float(used.max() / 1000.0) if n else None
        misses = int(np.count_nonzero(self.lateness_ns[:n] + self.latency_ns[:n] > self.period_ns))
        result["deadline_misses"] = misses
        result["deadline_miss_fraction"] = misses / n if n else 0.0
        return result
