"""``hil bench fuzzy``: the timing helper measures what it is given, and the suite runs every case.

Speed targets are read off the benchmark's report (``hil bench fuzzy``), not asserted here: a
timed test would pass or fail with the machine's load.
"""

from __future__ import annotations

import time

from hil.benchmarks.fuzzy import benchmark_fuzzy, format_fuzzy, time_callable


def test_time_callable_measures_a_known_delay() -> None:
    def sleepy() -> None:
        start = time.perf_counter_ns()
        while time.perf_counter_ns() - start < 20_000:  # 20 µs busy wait
            pass

    result = time_callable(sleepy, (), repeats=5, batch=20)
    assert 20.0 <= result["median_us"] < 200.0
    assert result["min_us"] <= result["median_us"] <= result["p99_us"]
    assert result["batches"] == 5 and result["calls_per_batch"] == 20


def test_benchmark_fuzzy_covers_the_cases() -> None:
    results = benchmark_fuzzy(repeats=3)
    for name in (
        "table7_element_compiled",
        "table11_element_compiled",
        "bjinv_accurate_map_evaluate",
        "bjinv_lowcost_map_evaluate",
        "jt_map_evaluate",
        "sfc_phi_joint1",
    ):
        assert results[name]["median_us"] > 0.0
    table = format_fuzzy(results)
    assert all(f"| {name} |" in table for name in results)
