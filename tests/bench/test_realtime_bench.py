"""hil bench realtime: structure of the runs and their table (not their timing)."""

import os

from hil.bench.realtime import benchmark_realtime, format_realtime


def test_runs_at_both_priorities_and_restores_the_scheduler():
    results = benchmark_realtime(repeats=1, duration_s=0.05)
    assert [r["cycles"] for r in results["normal"]] == [50]
    assert all(r["stop_reason"] is None and r["timing"] == "realtime" for r in results["normal"])
    if results["fifo_note"].startswith("SCHED_FIFO priority"):
        assert [r["cycles"] for r in results["fifo"]] == [50]
    else:
        assert "fifo" not in results and "refused" in results["fifo_note"]
    assert os.sched_getscheduler(0) == os.SCHED_OTHER
    table = format_realtime(results)
    assert "| normal | 1 |" in table and "- normal: median over 1 runs of lateness p99" in table
