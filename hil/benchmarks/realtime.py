"""``hil bench realtime``: the SCARA's 20-s task paced by the wall clock at 1 kHz, on the SCARA
rig of each drive protocol (:data:`hil.benchmarks.lockstep.PROTOCOL_RIGS`: hil-drive, cia402,
odrive), side by side in one run.

Emulator and controller share one process over python-can's virtual bus (this host has no
vcan0), so the numbers include the emulator's work inside each cycle: a two-process run over
vcan0 on a host with CAN support spreads that over two processes. Each run reports wake-up
lateness, compute time, SYNC-to-last-command latency (p50 / p99 / max), deadline misses, the
drives' watchdog trips, the CPU time of the loop's thread (the co-hosted emulator runs in it)
as a share of the run's wall time, the process's RSS at the start and end, and the host's
load average and steal time around the run (a shared machine's scheduler is most of what a
p99 measures). Runs alternate between normal priority and what ``hil run`` takes by default
where the OS allows it (SCHED_FIFO 50, memory locked), and between the protocols' rigs, so that
all see the same host. A drive's watchdog trip is its protocol's watchdog fault in the
emulator's summary (:data:`WATCHDOG_FAULTS`).

Before them, a bare pacing test: :func:`hil.loop.realtime.sleep_until` alone at 1 kHz with and
without its last-100-µs spin, at both priorities — what the spin buys at normal priority, and
what sleeping all the way costs at SCHED_FIFO.
"""

from __future__ import annotations

import os
import statistics
import time
from contextlib import nullcontext
from typing import Any, Sequence

import numpy as np

from hil.benchmarks.lockstep import PROTOCOL_RIGS
from hil.loop.realtime import SPIN_NS, choose_realtime, query_limits, realtime_thread, sleep_until
from hil.loop.session import plan_run, resolve_rig, run_in_process
from hil.loop.timing import TIMING_KEYS

#: SCHED_FIFO priority of the prioritised runs (``hil run``'s default).
FIFO_PRIORITY = 50
#: Length of each bare pacing test [s].
PACING_S = 5.0

#: Per protocol, the fault its emulated drives report when their watchdog tripped (hil-drive's
#: FaultCode.WATCHDOG; CiA 402's consumer heartbeat 0x1016 with 0x6007 = 1; ODrive's
#: WATCHDOG_TIMER_EXPIRED, as its axis summary names it).
WATCHDOG_FAULTS: dict[str, str] = {
    "hil-drive": "watchdog",
    "cia402": "controller heartbeat lost",
    "odrive": "watchdog_timer_expired",
}

NOTE = (
    "{repeats} realtime runs of the SCARA's 20-s task at 1 kHz on each protocol's SCARA rig ("
    + ", ".join(PROTOCOL_RIGS)
    + ") at normal "
    "priority and {repeats} with what `hil run` takes by default where permitted (SCHED_FIFO 50 on the loop's "
    "thread, memory locked), alternating between priorities and rigs; emulator "
    "and controller in one process over python-can's virtual bus (no vcan0 here), garbage collector frozen. Loop "
    "CPU: the loop thread's CPU time (the co-hosted emulator's included) over the run's wall time. Load: the "
    "1-minute load average before → after the run, and the host's steal time during it. Before the runs, "
    "sleep_until alone at 1 kHz for {pacing:g} s per row."
)


def realtime_run(
    rig_name: str = "scara", controller: str | None = None, duration_s: float | None = None
) -> dict[str, Any]:
    """One realtime run of the rig's default task; the timing summary, memory, the loop thread's
    CPU and the host's load around it."""
    plan = plan_run(resolve_rig(rig_name, realtime=True), controller, None, duration_s)
    load_start, steal_start = os.getloadavg()[0], _steal_jiffies()
    cpu_start, wall_start = time.thread_time_ns(), time.monotonic_ns()
    result, _, emulator = run_in_process(plan)
    cpu_ns, wall_ns = time.thread_time_ns() - cpu_start, time.monotonic_ns() - wall_start
    keep = (
        "rig",
        "controller",
        "duration_s",
        "period_s",
        *TIMING_KEYS,
        "stop_reason",
        "encoder_misses",
        "max_error_m",
        "rss_mb_start",
        "rss_mb_end",
    )
    record = {key: result.get(key) for key in keep}
    record["protocol"] = protocol = plan.rig.drive.protocol
    record["emulator_faults"] = emulator["faults"]
    tripped = WATCHDOG_FAULTS.get(protocol)
    record["watchdog_trips"] = sum(1 for fault in emulator["faults"] if fault["fault"] == tripped)
    record["loop_cpu_fraction"] = cpu_ns / wall_ns
    record["load_1min"] = [load_start, os.getloadavg()[0]]
    steal_end = _steal_jiffies()
    record["steal_fraction"] = (
        None
        if steal_start is None or steal_end is None
        else (steal_end - steal_start) / (os.sysconf("SC_CLK_TCK") * wall_ns / 1e9 * (os.cpu_count() or 1))
    )
    return record


def pacing_run(spin_ns: int, seconds: float = PACING_S, period_ns: int = 1_000_000) -> dict[str, Any]:
    """:func:`sleep_until` alone at ``period_ns`` for ``seconds``: wake-up lateness p50 / p99 /
    max [µs] and the thread's CPU time over the wall time."""
    cycles = int(seconds * 1e9 / period_ns)
    late_ns = np.zeros(cycles, dtype=np.int64)
    start_ns = time.monotonic_ns() + period_ns
    cpu_start = time.thread_time_ns()
    for k in range(cycles):
        due_ns = start_ns + k * period_ns
        late_ns[k] = sleep_until(due_ns, spin_ns) - due_ns
    cpu_fraction = (time.thread_time_ns() - cpu_start) / (cycles * period_ns)
    p50, p99 = np.percentile(late_ns, (50, 99)) / 1e3
    return {
        "spin_us": spin_ns / 1e3,
        "lateness_us_p50": float(p50),
        "lateness_us_p99": float(p99),
        "lateness_us_max": float(late_ns.max() / 1e3),
        "cpu_fraction": cpu_fraction,
        "load_1min": os.getloadavg()[0],
    }


def benchmark_realtime(
    repeats: int = 3, duration_s: float | None = None, pacing_s: float = PACING_S, rigs: Sequence[str] = PROTOCOL_RIGS
) -> dict[str, Any]:
    """Per rig of ``rigs``, ``repeats`` runs at normal priority alternating with ``repeats`` at
    ``hil run``'s default (SCHED_FIFO 50 and locked memory) where permitted, the rigs taking
    turns within each repeat; bare pacing tests first."""
    choice = choose_realtime(True, FIFO_PRIORITY, None, query_limits())
    results: dict[str, Any] = {"rigs": list(rigs), "normal": [], "fifo": [], "pacing": []}
    with realtime_thread(choice) as taken:
        results["fifo_note"] = taken.line
        fifo = taken.priority > 0
    for priority in ("normal", "fifo") if fifo else ("normal",):
        for spin_ns in (SPIN_NS, 0):
            with realtime_thread(choice) if priority == "fifo" else nullcontext():
                results["pacing"].append({"priority": priority, **pacing_run(spin_ns, pacing_s)})
    for _ in range(repeats):
        for rig in rigs:
            results["normal"].append(realtime_run(rig, duration_s=duration_s))
            if fifo:
                with realtime_thread(choice):
                    results["fifo"].append(realtime_run(rig, duration_s=duration_s))
    if not fifo:
        del results["fifo"]
    return results


def _steal_jiffies() -> int | None:
    """The host's steal time so far (all CPUs, /proc/stat) [clock ticks]; None off Linux."""
    try:
        with open("/proc/stat", encoding="ascii") as stat:
            fields = stat.readline().split()
        return int(fields[8])
    except (OSError, IndexError, ValueError):
        return None


def format_realtime(results: dict[str, Any]) -> str:
    """Markdown tables of :func:`benchmark_realtime`'s pacing tests and runs, and the medians per
    priority."""
    lines = [
        "| sleep_until alone | spin µs | lateness p50 / p99 / max µs | thread CPU | load 1 min |",
        "|---|---:|---|---:|---:|",
    ]
    for r in results.get("pacing", []):
        lines.append(
            f"| {r['priority']} | {r['spin_us']:.0f} | {_us(r, 'lateness')} | {100 * r['cpu_fraction']:.1f} % "
            f"| {r['load_1min']:.2f} |"
        )
    lines += [
        "",
        "| rig | priority | run | lateness p50 / p99 / max µs | compute p50 / p99 / max µs | SYNC→last command p50 / p99 / max µs "
        "| deadline misses | drives whose watchdog tripped | loop CPU | load 1 min, steal | stop | RSS start → end MB |",
        "|---|---|---:|---|---|---|---:|---:|---:|---|---|---|",
    ]
    rigs = results.get("rigs") or sorted({r["rig"] for p in ("normal", "fifo") for r in results.get(p, [])})
    runs = [(i, priority, r) for priority in ("normal", "fifo") for i, r in enumerate(results.get(priority, []))]
    for i, priority, r in sorted(runs, key=lambda run: run[0]):  # in the order they ran
        steal = "—" if r["steal_fraction"] is None else f"{100 * r['steal_fraction']:.1f} %"
        lines.append(
            f"| {r['rig']} | {priority} | {i // len(rigs) + 1} | {_us(r, 'lateness')} | {_us(r, 'compute')} | {_us(r, 'latency')} | "
            f"{r['deadline_misses']} ({100 * r['deadline_miss_fraction']:.2f} %) | {r['watchdog_trips']} | "
            f"{100 * r['loop_cpu_fraction']:.0f} % | {r['load_1min'][0]:.2f} → {r['load_1min'][1]:.2f}, {steal} | "
            f"{r['stop_reason'] or 'none'} | {r['rss_mb_start']:.1f} → {r['rss_mb_end']:.1f} |"
        )
    lines += [
        "",
        "| rig | priority | runs | lateness p99 µs (median) | SYNC→last command p99 µs (median) | deadline misses (median) "
        "| loop CPU (median) | runs with a watchdog trip | runs stopped |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for rig in rigs:
        for priority in ("normal", "fifo"):
            runs_at = [r for r in results.get(priority, []) if r["rig"] == rig]
            if runs_at:
                p99 = statistics.median(r["lateness_us_p99"] for r in runs_at)
                latency = statistics.median(r["latency_us_p99"] for r in runs_at)
                misses = statistics.median(100 * r["deadline_miss_fraction"] for r in runs_at)
                trips = sum(r["watchdog_trips"] > 0 for r in runs_at)
                stopped = sum(r["stop_reason"] is not None for r in runs_at)
                cpu = statistics.median(100 * r["loop_cpu_fraction"] for r in runs_at)
                lines.append(
                    f"| {rig} | {priority} | {len(runs_at)} | {p99:.0f} | {latency:.0f} | {misses:.2f} % | "
                    f"{cpu:.0f} % | {trips} | {stopped} |"
                )
    lines.append("")
    lines.append(f"- SCHED_FIFO: {results['fifo_note']}")
    return "\n".join(lines)


def _us(r: dict[str, Any], name: str) -> str:
    return " / ".join(f"{r[f'{name}_us_{p}']:.0f}" for p in ("p50", "p99", "max"))
