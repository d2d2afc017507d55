"""hil bench telemetry: the gap counting, the medians and the cost, the table; and one very
short run of each kind to check the wiring (not the timing)."""

from __future__ import annotations

import pytest

from hil.benchmarks.telemetry import (
    RUN_KEYS,
    TARGET_US,
    benchmark_telemetry,
    count_gaps,
    format_telemetry,
    summarise_runs,
)


@pytest.mark.parametrize(
    ("cycles", "expected"),
    [
        ([], (0, 0)),
        ([0], (0, 0)),
        (list(range(1000)), (0, 0)),
        ([0, 1, 3, 4], (1, 1)),
        ([0, 5, 6, 9], (2, 6)),
        ([10, 11, 12], (0, 0)),  # a late subscriber's first sample is not a gap
        ([0, 1, 1, 2], (1, 0)),  # a repeat breaks the sequence but misses nothing
        ([0, 2, 1, 3], (3, 2)),  # in received order: out of order looks like loss
    ],
)
def test_count_gaps(cycles, expected):
    assert count_gaps(cycles) == expected


def run(
    telemetry: bool,
    busy_p50: float,
    busy_p99: float = 50.0,
    lateness_p99: float = 100.0,
    misses: int = 0,
    delivered: int = 1000,
    gaps: int = 0,
    missing: int = 0,
    dropped: int = 0,
) -> dict:
    record = dict.fromkeys(RUN_KEYS, 0.0)
    record.update(
        telemetry=telemetry,
        cycles=1000,
        busy_us_p50=busy_p50,
        busy_us_p99=busy_p99,
        busy_us_max=2 * busy_p99,
        lateness_us_p50=1.0,
        lateness_us_p99=lateness_p99,
        lateness_us_max=2 * lateness_p99,
        deadline_misses=misses,
        stop_reason=None,
    )
    if telemetry:
        record.update(expected=1000, delivered=delivered, gaps=gaps, missing=missing, stats_dropped=dropped)
    return record


RUNS = [
    run(False, 20.0, busy_p99=40.0, lateness_p99=90.0, misses=0),
    run(True, 22.5, busy_p99=48.0, lateness_p99=120.0, misses=2, delivered=1000),
    run(False, 19.0, busy_p99=42.0, lateness_p99=80.0, misses=1),
    run(True, 21.0, busy_p99=45.0, lateness_p99=150.0, misses=1, delivered=997, gaps=2, missing=3, dropped=3),
    run(False, 30.0, busy_p99=41.0, lateness_p99=100.0, misses=5),
    run(True, 23.0, busy_p99=47.0, lateness_p99=110.0, misses=0, delivered=1000),
]


def test_the_summary_is_medians_of_the_runs_and_their_difference():
    s = summarise_runs(RUNS)
    assert (s["busy_us_p50_without"], s["busy_us_p50_with"]) == (20.0, 22.5)  # median of medians, not the mean
    assert s["cost_us_p50"] == pytest.approx(2.5)
    assert (s["busy_us_p99_without"], s["busy_us_p99_with"], s["cost_us_p99"]) == (41.0, 47.0, 6.0)
    assert (s["lateness_us_p99_without"], s["lateness_us_p99_with"]) == (90.0, 120.0)
    assert (s["deadline_misses_without"], s["deadline_misses_with"]) == (1.0, 1.0)
    assert (s["expected"], s["delivered"], s["gaps"], s["missing"], s["telemetry_dropped"]) == (3000, 2997, 2, 3, 3)
    assert s["delivered_fraction"] == pytest.approx(0.999)
    assert s["busy_us_p50_range_without"] == [19.0, 30.0] and s["busy_us_p50_range_with"] == [21.0, 23.0]
    assert s["paired_cost_us_p50"] == [2.5, 2.0, -7.0]  # each with-run minus the without-run before it
    assert s["target_us"] == TARGET_US and s["within_target"] is True


def test_over_the_target_says_so():
    s = summarise_runs([run(False, 20.0), run(True, 20.0 + TARGET_US + 0.01)])
    assert s["within_target"] is False
    assert summarise_runs([run(False, 20.0), run(True, 20.0 + TARGET_US)])["within_target"] is True


def test_both_kinds_of_run_are_needed():
    with pytest.raises(ValueError, match="one run without and one with"):
        summarise_runs([run(False, 20.0)])
    with pytest.raises(ValueError):
        summarise_runs([run(True, 20.0)])


def test_the_table():
    results = {"runs": RUNS, "summary": summarise_runs(RUNS)}
    table = format_telemetry(results)
    lines = table.splitlines()
    assert lines[0].startswith("| run | telemetry | cycles | busy p50 / p99 / max µs |")
    assert lines[2] == "| 1 | without | 1000 | 20.0 / 40.0 / 80 | 1.0 / 90.0 / 180 | 0 | — | — | — | completed |"
    assert (
        lines[5]
        == "| 4 | with | 1000 | 21.0 / 45.0 / 90 | 1.0 / 150.0 / 300 | 1 | 997 / 1000 | 2 (3) | 3 | completed |"
    )
    assert "| median over runs (3 without, 3 with) | without | with | difference |" in lines
    assert "| busy p50 µs | 20.00 | 22.50 | +2.50 |" in lines
    assert "| busy p99 µs | 41.0 | 47.0 | +6.0 |" in lines
    assert "| lateness p99 µs | 90 | 120 | +30 |" in lines
    assert "| deadline misses | 1 | 1 | +0 |" in lines
    assert (
        f"- cost of telemetry to the loop: +2.50 µs median busy time per cycle, within the {TARGET_US:g} µs target"
        in lines
    )
    assert (
        "- subscriber in another process: 2997 of 3000 samples (99.900 %), 2 gaps (3 missing); "
        "telemetry_dropped in stats: 3"
    ) in lines
    assert (
        "- resolution: per-run median busy time 19.0–30.0 µs without, 21.0–23.0 µs with; paired differences "
        "(with − the run before without) +2.5, +2.0, -7.0 µs"
    ) in lines
    over = format_telemetry({"runs": RUNS[:2], "summary": summarise_runs([run(False, 10.0), run(True, 20.0)])})
    assert "+10.00 µs median busy time per cycle, OVER the" in over
    stopped = dict(run(True, 20.0), cycles=82, stop_reason="drive node 1 (joint1) fault: watchdog at t = 0.0820 s")
    table = format_telemetry({"runs": RUNS, "summary": summarise_runs(RUNS), "discarded": [stopped]})
    assert table.splitlines()[-1] == (
        "- discarded and repeated: a run with telemetry stopped after 82 cycles: "
        "drive node 1 (joint1) fault: watchdog at t = 0.0820 s"
    )


def test_a_stopped_run_is_repeated_and_kept_aside(monkeypatch):
    import hil.benchmarks.telemetry as bench

    tries = {"without": 0, "with": 0}

    def fake(kind: str, stops: int):
        def one(duration_s: float) -> dict:
            tries[kind] += 1
            record = run(kind == "with", 20.0)
            if tries[kind] <= stops:
                record.update(cycles=10, stop_reason="watchdog")
            return record

        return one

    monkeypatch.setattr(bench, "run_without", fake("without", 1))
    monkeypatch.setattr(bench, "run_with", fake("with", bench.ATTEMPTS))  # never completes: the last try is kept
    results = bench.benchmark_telemetry(repeats=1, duration_s=0.01)
    assert tries == {"without": 2, "with": bench.ATTEMPTS}
    assert [(r["telemetry"], r["stop_reason"]) for r in results["runs"]] == [(False, None), (True, "watchdog")]
    assert [r["telemetry"] for r in results["discarded"]] == [False] + [True] * (bench.ATTEMPTS - 1)


def test_a_short_run_of_each_kind_is_wired_end_to_end():
    results = benchmark_telemetry(repeats=1, duration_s=0.2)
    without, with_ = results["runs"]
    assert (without["telemetry"], with_["telemetry"]) == (False, True)
    for r in (without, with_):
        assert r["cycles"] == 200 and r["stop_reason"] is None and r["busy_us_p50"] > 0
    # the subscriber in the other process got the run; loopback loses nothing in 0.2 s
    assert with_["expected"] == 200 and with_["delivered"] == with_["publisher_published"] == 200
    assert (with_["gaps"], with_["missing"], with_["publisher_dropped"]) == (0, 0, 0)
    assert results["summary"]["expected"] == 200
    assert "| 2 | with | 200 |" in format_telemetry(results)
