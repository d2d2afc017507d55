"""Timing helper and the control-loop speed target of the compiled fuzzy paths."""

from __future__ import annotations

import time

from hil.fuzzy.benchmark import CONFIGS, benchmark_fuzzy, time_callable
from hil.fuzzy.maps import load_map


def test_time_callable_measures_a_known_delay() -> None:
    def sleepy() -> None:
        start = time.perf_counter_ns()
        while time.perf_counter_ns() - start < 20_000:  # 20 µs busy wait
            pass

    result = time_callable(sleepy, (), repeats=5, batch=20)
    assert 20.0 <= result["median_us"] < 200.0
    assert result["min_us"] <= result["median_us"] <= result["p99_us"]
    assert result["batches"] == 5 and result["calls_per_batch"] == 20


def test_table7_element_meets_3us_target() -> None:
    """A 9-rule, two-input, first-order gbellmf system compiled: <= 3 µs median (measured ~0.95 µs)."""
    f = load_map(CONFIGS / "fuzzy" / "bjinv_accurate_tables7-10.toml").elements[1, 1].compile()
    assert time_callable(f, (0.6, 0.4), repeats=50)["median_us"] <= 3.0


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
