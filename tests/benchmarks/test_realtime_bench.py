"""hil bench realtime: structure of the runs and their table (not their timing), per protocol."""

import os

import pytest

from hil.benchmarks.lockstep import PROTOCOL_RIGS
from hil.benchmarks.realtime import WATCHDOG_FAULTS, benchmark_realtime, format_realtime, realtime_run
from hil.loop.realtime import DEFAULT_PRIORITY, query_limits


def test_runs_each_protocols_rig_at_both_priorities_and_restores_the_scheduler():
    results = benchmark_realtime(repeats=1, duration_s=0.05, pacing_s=0.05)
    assert results["rigs"] == list(PROTOCOL_RIGS) == ["scara", "scara-cia402", "scara-odrive"]
    assert [(r["rig"], r["protocol"], r["cycles"]) for r in results["normal"]] == [
        ("scara", "hil-drive", 50),
        ("scara-cia402", "cia402", 50),
        ("scara-odrive", "odrive", 50),
    ]
    assert all(r["timing"] == "realtime" for r in results["normal"])
    assert all(0 < r["loop_cpu_fraction"] < 1.5 for r in results["normal"])
    if query_limits().max_priority >= DEFAULT_PRIORITY:
        assert [(r["rig"], r["cycles"]) for r in results["fifo"]] == [(rig, 50) for rig in PROTOCOL_RIGS]
        assert all(r["stop_reason"] is None and r["watchdog_trips"] == 0 for r in results["fifo"])
        assert results["fifo_note"] == "realtime: SCHED_FIFO 50 on the loop's thread, memory locked"
        assert [(p["priority"], p["spin_us"]) for p in results["pacing"]] == [
            ("normal", 100),
            ("normal", 0),
            ("fifo", 100),
            ("fifo", 0),
        ]
    else:
        assert "fifo" not in results and results["fifo_note"].startswith("realtime: normal priority")
    assert os.sched_getscheduler(0) == os.SCHED_OTHER
    table = format_realtime(results)
    for rig in PROTOCOL_RIGS:
        assert f"| {rig} | normal | 1 |" in table  # a run's row, and its rig's summary row
    assert "| sleep_until alone | spin µs |" in table
    assert "| rig | priority | runs | lateness p99 µs (median)" in table


@pytest.mark.parametrize("rig", PROTOCOL_RIGS)
def test_a_watchdog_trip_is_counted_on_every_protocol(rig, monkeypatch):
    """A loop that stalls longer than the drives' 20-ms watchdog (a sleep in its compute, as
    an overloaded host would) trips the watchdog, and the bench counts it under the protocol's
    own fault name."""
    import time

    import hil.loop.controller_loop as controller_loop

    calls = [0]
    real_sleep_until = controller_loop.sleep_until

    def stalling_sleep_until(due_ns, *args, **kwargs):  # a stand-in for a host stall: one 60-ms gap
        calls[0] += 1
        if calls[0] == 50:
            time.sleep(0.06)
        return real_sleep_until(due_ns, *args, **kwargs)

    monkeypatch.setattr(controller_loop, "sleep_until", stalling_sleep_until)
    record = realtime_run(rig, duration_s=0.2)
    assert calls[0] >= 50
    assert record["watchdog_trips"] == 2, record["emulator_faults"]
    assert {f["fault"] for f in record["emulator_faults"]} == {WATCHDOG_FAULTS[record["protocol"]]}
