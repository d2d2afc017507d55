"""Per-cycle timing: preallocated, summarised as percentiles and deadline misses."""

import numpy as np

from hil.loop.timing import TIMING_KEYS, CycleTimes


def test_summary_percentiles_and_misses():
    times = CycleTimes(100, period_ns=1_000_000)
    for k in range(100):
        # lateness k µs, compute 10 µs, latency 50 µs; cycles 96..99 overrun the period
        lateness = 960_000 if k >= 96 else k * 1000
        times.record(lateness, 10_000, 50_000)
    summary = times.summary("realtime")
    assert tuple(summary) == TIMING_KEYS
    assert summary["cycles"] == 100
    assert summary["compute_us_p50"] == 10.0
    assert summary["latency_us_max"] == 50.0
    assert summary["lateness_us_max"] == 960.0
    assert summary["lateness_us_p50"] == np.percentile([k for k in range(96)] + [960] * 4, 50)
    assert summary["deadline_misses"] == 4
    assert summary["deadline_miss_fraction"] == 0.04


def test_memory_is_allocated_up_front():
    times = CycleTimes(1000, 1_000_000)
    before = times.lateness_ns.ctypes.data
    for _ in range(1000):
        times.record(1, 2, 3)
    assert times.lateness_ns.ctypes.data == before and times.count == 1000


def test_empty_summary():
    summary = CycleTimes(10, 1_000_000).summary("lockstep")
    assert summary["cycles"] == 0 and summary["lateness_us_p50"] is None and summary["deadline_misses"] == 0
