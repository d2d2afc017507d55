"""``hil bench realtime``: the SCARA's 20-s task paced by the wall clock at 1 kHz.

Emulator and controller share one process over python-can's virtual bus (this host has no
vcan0), so the numbers include the emulator's work inside each cycle: a two-process run over
vcan0 on a host with CAN support spreads that over two processes. Reports wake-up lateness,
compute time, SYNC-to-last-command latency (p50 / p99 / max) and deadline misses, and the
process's RSS at the start and end of the run.
"""

from __future__ import annotations

from typing import Any

from hil.loop.session import plan_run, resolve_rig, run_in_process
from hil.loop.timing import TIMING_KEYS


def benchmark_realtime(rig_name: str = "scara", controller: str | None = None, duration_s: float | None = None) -> dict[str, Any]:
    """One realtime run of the rig's default task; the timing summary and memory."""
    plan = plan_run(resolve_rig(rig_name, realtime=True), controller, None, duration_s)
    result, _, emulator = run_in_process(plan)
    keep = ("rig", "controller", "duration_s", "period_s", *TIMING_KEYS, "stop_reason", "encoder_misses",
            "max_error_m", "rss_mb_start", "rss_mb_end", "realtime_notes")
    record = {key: result.get(key) for key in keep}
    record["emulator_faults"] = emulator["faults"]
    return record


def format_realtime(r: dict[str, Any]) -> str:
    """A Markdown table of :func:`benchmark_realtime`'s result."""
    rows = [
        ("cycles", f"{r['cycles']} at {1 / r['period_s']:.0f} Hz ({r['duration_s']:.0f} s), `{r['controller']}` on {r['rig']}"),
        ("wake-up lateness p50 / p99 / max", _us(r, "lateness")),
        ("compute p50 / p99 / max", _us(r, "compute")),
        ("SYNC → last command p50 / p99 / max", _us(r, "latency")),
        ("deadline misses", f"{r['deadline_misses']} ({100 * r['deadline_miss_fraction']:.2f} %)"),
        ("encoder misses", str(r["encoder_misses"])),
        ("stop reason / emulator faults", f"{r['stop_reason'] or 'none'} / {r['emulator_faults'] or 'none'}"),
        ("max error", f"{r['max_error_m']:.3e} m" if r["max_error_m"] is not None else "—"),
        ("RSS start → end (one process: controller + emulator)", f"{r['rss_mb_start']:.1f} → {r['rss_mb_end']:.1f} MB"),
    ]
    return "\n".join(["| | |", "|---|---|"] + [f"| {name} | {value} |" for name, value in rows])


def _us(r: dict[str, Any], name: str) -> str:
    return " / ".join(f"{r[f'{name}_us_{p}']:.0f} µs" for p in ("p50", "p99", "max"))
