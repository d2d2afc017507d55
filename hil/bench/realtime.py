"""``hil bench realtime``: the SCARA's 20-s task paced by the wall clock at 1 kHz.

Emulator and controller share one process over python-can's virtual bus (this host has no
vcan0), so the numbers include the emulator's work inside each cycle: a two-process run over
vcan0 on a host with CAN support spreads that over two processes. Each run reports wake-up
lateness, compute time, SYNC-to-last-command latency (p50 / p99 / max), deadline misses and the
process's RSS at the start and end; the runs are repeated at normal priority and, where the OS
allows it, at SCHED_FIFO, since a shared machine's scheduler is most of what a p99 measures.
"""

from __future__ import annotations

import os
import statistics
from typing import Any

from hil.loop.realtime import set_rt_priority
from hil.loop.session import plan_run, resolve_rig, run_in_process
from hil.loop.timing import TIMING_KEYS

#: SCHED_FIFO priority of the prioritised runs.
FIFO_PRIORITY = 50


def realtime_run(rig_name: str = "scara", controller: str | None = None, duration_s: float | None = None) -> dict[str, Any]:
    """One realtime run of the rig's default task; the timing summary and memory."""
    plan = plan_run(resolve_rig(rig_name, realtime=True), controller, None, duration_s)
    result, _, emulator = run_in_process(plan)
    keep = ("rig", "controller", "duration_s", "period_s", *TIMING_KEYS, "stop_reason", "encoder_misses",
            "max_error_m", "rss_mb_start", "rss_mb_end")
    record = {key: result.get(key) for key in keep}
    record["emulator_faults"] = emulator["faults"]
    return record


def benchmark_realtime(repeats: int = 3, duration_s: float | None = None) -> dict[str, Any]:
    """``repeats`` runs at normal priority, then ``repeats`` at SCHED_FIFO if permitted."""
    results: dict[str, Any] = {"normal": [realtime_run(duration_s=duration_s) for _ in range(repeats)]}
    note = set_rt_priority(FIFO_PRIORITY)
    results["fifo_note"] = note
    if note.startswith("SCHED_FIFO priority"):
        try:
            results["fifo"] = [realtime_run(duration_s=duration_s) for _ in range(repeats)]
        finally:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    return results


def format_realtime(results: dict[str, Any]) -> str:
    """A Markdown table of :func:`benchmark_realtime`'s runs, and the medians per priority."""
    lines = [
        "| priority | run | lateness p50 / p99 / max µs | compute p50 / p99 / max µs | SYNC→last command p50 / p99 / max µs "
        "| deadline misses | encoder misses | stop / faults | RSS start → end MB |",
        "|---|---:|---|---|---|---:|---|---|---|",
    ]
    for priority in ("normal", "fifo"):
        for i, r in enumerate(results.get(priority, []), 1):
            lines.append(
                f"| {priority} | {i} | {_us(r, 'lateness')} | {_us(r, 'compute')} | {_us(r, 'latency')} | "
                f"{r['deadline_misses']} ({100 * r['deadline_miss_fraction']:.2f} %) | {r['encoder_misses']} | "
                f"{r['stop_reason'] or 'none'} / {r['emulator_faults'] or 'none'} | {r['rss_mb_start']:.1f} → {r['rss_mb_end']:.1f} |"
            )
    lines.append("")
    for priority in ("normal", "fifo"):
        runs = results.get(priority, [])
        if runs:
            p99 = statistics.median(r["lateness_us_p99"] for r in runs)
            misses = statistics.median(100 * r["deadline_miss_fraction"] for r in runs)
            lines.append(f"- {priority}: median over {len(runs)} runs of lateness p99 {p99:.0f} µs, deadline misses {misses:.2f} %")
    lines.append(f"- SCHED_FIFO: {results['fifo_note']}")
    return "\n".join(lines)


def _us(r: dict[str, Any], name: str) -> str:
    return " / ".join(f"{r[f'{name}_us_{p}']:.0f}" for p in ("p50", "p99", "max"))
