"""hil bench realtime: structure of the runs and their table (not their timing)."""

import os

from hil.bench.realtime import benchmark_realtime, format_realtime
from hil.loop.realtime import DEFAULT_PRIORITY, query_limits


def test_runs_at_both_priorities_and_restores_the_scheduler():
    results = benchmark_realtime(repeats=1, duration_s=0.05, pacing_s=0.05)
    assert [r["cycles"] for r in results["normal"]] == [50]
    assert all(r["stop_reason"] is None and r["timing"] == "realtime" for r in results["normal"])
    assert all(0 < r["loop_cpu_fraction"] < 1.5 and r["watchdog_trips"] == 0 for r in results["normal"])
    if query_limits().max_priority >= DEFAULT_PRIORITY:
        assert [r["cycles"] for r in results["fifo"]] == [50]
        assert results["fifo_note"] == "realtime: SCHED_FIFO 50 on the loop's thread, memory locked"
        assert [(p["priority"], p["spin_us"]) for p in results["pacing"]] == [
            ("normal", 100), ("normal", 0), ("fifo", 100), ("fifo", 0)]
    else:
        assert "fifo" not in results and results["fifo_note"].startswith("realtime: normal priority")
    assert os.sched_getscheduler(0) == os.SCHED_OTHER
    table = format_realtime(results)
    assert "| normal | 1 |" in table and "- normal: median over 1 runs of lateness p99" in table
    assert "| sleep_until alone | spin µs |" in table
