"""``hil bench fuzzy``: timing of the fuzzy evaluators (SEED_NOTES 000-11: measure, do not assume).

``hil bench fuzzy`` (or ``python -m hil.benchmarks.fuzzy``) prints the median and 99th-percentile time
per call of the compiled paths used in the control loop. Speed targets are judged from these
numbers, not asserted by timed tests.
"""

from __future__ import annotations

import itertools
import statistics
import time
from pathlib import Path
from typing import Any, Callable, Sequence

from hil.fuzzy.maps import load_map
from hil.fuzzy.sectorial import load_sectorial
from hil.fuzzy.tabulated import tabulate
from hil_common import CONFIG_DIR
from hil_common.config import load_toml

__all__ = ["benchmark_fuzzy", "format_fuzzy", "time_callable"]


def time_callable(
    fn: Callable[..., Any], args: Sequence[Any], repeats: int = 200, batch: int = 1000
) -> dict[str, float]:
    """Time ``fn(*args)``.

    Runs ``repeats`` batches of ``batch`` calls, timing each batch with
    :func:`time.perf_counter_ns`; statistics are over the per-call means of the batches.

    Parameters
    ----------
    fn
        The function.
    args
        Its positional arguments (the same every call).
    repeats
        Number of batches.
    batch
        Calls per batch.

    Returns
    -------
    dict
        ``median_us``, ``p99_us``, ``min_us``, ``mean_us`` [µs per call, loop overhead included],
        ``loop_overhead_us`` (an empty loop of the same shape, per iteration) and
        ``batches``, ``calls_per_batch``.
    """
    args = tuple(args)
    per_call: list[float] = []
    overhead: list[float] = []
    repeat = itertools.repeat
    for _ in range(repeats):
        start = time.perf_counter_ns()
        for _ in repeat(None, batch):
            fn(*args)
        per_call.append((time.perf_counter_ns() - start) / batch / 1000.0)
        start = time.perf_counter_ns()
        for _ in repeat(None, batch):
            pass
        overhead.append((time.perf_counter_ns() - start) / batch / 1000.0)
    ordered = sorted(per_call)
    return {
        "median_us": statistics.median(per_call),
        "p99_us": ordered[min(len(ordered) - 1, int(0.99 * len(ordered)))],
        "min_us": ordered[0],
        "mean_us": statistics.fmean(per_call),
        "loop_overhead_us": statistics.median(overhead),
        "batches": float(repeats),
        "calls_per_batch": float(batch),
    }


def benchmark_fuzzy(configs: Path = CONFIG_DIR, repeats: int = 200) -> dict[str, dict[str, float]]:
    """Time the compiled fuzzy paths at a mid-workspace point.

    Returns
    -------
    dict
        Name → :func:`time_callable` result, for: Table 7 element (1,1) compiled, Table 11
        element (1,1) compiled, the whole accurate and low-cost B·J⁻¹ maps, the Jᵀ map, and the
        SFC ``phi`` of joint 1.
    """
    accurate = load_map(configs / "fuzzy" / "bjinv_accurate_tables7-10.toml")
    low_cost = load_map(configs / "fuzzy" / "bjinv_lowcost_tables11-14.toml")
    jt = load_map(configs / "fuzzy" / "jt_table6.toml")
    sfc = load_sectorial(load_toml(configs / "controllers" / "sfc-ff.toml").table("sfc"))
    point = (0.6, 0.4)  # angle [rad], radius [m]
    cases: dict[str, tuple[Callable[..., Any], tuple[Any, ...]]] = {
        "table7_element_compiled": (accurate.elements[1, 1].compile(), point),
        "table11_element_compiled": (low_cost.elements[1, 1].compile(), point),
        "table11_element_unrolled": (low_cost.elements[1, 1].compile("unrolled"), point),
        "bjinv_accurate_map_evaluate": (accurate.evaluate, point),
        "bjinv_accurate_map_table": (tabulate(accurate), point),
        "bjinv_lowcost_map_evaluate": (low_cost.evaluate, point),
        "bjinv_lowcost_map_unrolled": (low_cost.compile("unrolled"), point),
        "jt_map_evaluate": (jt.evaluate, point),
        "jt_map_unrolled": (jt.compile("unrolled"), point),
        "sfc_phi_joint1": (sfc[0].compile(), (3.0, 40.0)),
        "sfc_reference_evaluate_joint1": (sfc[0].evaluate, (3.0, 40.0)),
    }
    return {name: time_callable(fn, args, repeats) for name, (fn, args) in cases.items()}


def format_fuzzy(results: dict[str, dict[str, float]]) -> str:
    """A Markdown table of :func:`benchmark_fuzzy` results."""
    lines = ["| case | median µs | p99 µs | empty-loop µs |", "|---|---:|---:|---:|"]
    for name, r in results.items():
        lines.append(f"| {name} | {r['median_us']:.3f} | {r['p99_us']:.3f} | {r['loop_overhead_us']:.3f} |")
    return "\n".join(lines)


if __name__ == "__main__":
    print(format_fuzzy(benchmark_fuzzy()))
