"""PNG figures of recorded runs, like the papers': path in the workspace (x against x_d, or q
against q_d over time for joint-space laws), tracking errors and torques over time
(:func:`hil.sim.plot.plot_runs`, so recorded and simulated runs look the same), and histograms
of the cycles' wake-up lateness and SYNC-to-command latency. Several runs are drawn over each
other. matplotlib's Agg backend: no display needed.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Sequence

import numpy as np

from hil.report.runs import RunReport
from hil.sim.plot import plot_runs, save_figure


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "-", text).strip("-") or "run"


def plot_timing(reports: Sequence[RunReport], path: str | Path, title: str) -> Path:
    """One PNG with histograms of the lateness and latency of every cycle [µs]; return its path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_late, ax_lat) = plt.subplots(1, 2, figsize=(12, 4.5))
    for report in reports:
        for axis, values in ((ax_late, report.lateness_ns), (ax_lat, report.latency_ns)):
            if len(values):
                micros = np.asarray(values, dtype=float) / 1000.0
                axis.hist(micros, bins=80, histtype="step", lw=1.2, label=f"{report.label} ({len(micros)} cycles)")
    periods = {r.period_s for r in reports if r.period_s}
    for period in periods:
        ax_lat.axvline(period * 1e6, color="k", ls="--", lw=0.8, label=f"period {period * 1e3:g} ms")
    ax_late.set(xlabel="wake-up lateness [µs]", ylabel="cycles", title="cycle lateness", yscale="log")
    ax_lat.set(xlabel="SYNC → last CURRENT_CMD [µs]", ylabel="cycles", title="command latency", yscale="log")
    for axis in (ax_late, ax_lat):
        axis.grid(True, alpha=0.3)
        if axis.get_legend_handles_labels()[0]:
            axis.legend(fontsize=7)
    return save_figure(fig, path, title)


def plot_reports(reports: Sequence[RunReport], out_dir: str | Path, overlay: bool) -> list[Path]:
    """The figures of ``reports`` in ``out_dir``; returns their paths.

    Parameters
    ----------
    reports
        Runs with their series (runs without samples are left out).
    out_dir
        Where to write (created if needed).
    overlay
        One figure per space with every run over each other (``--compare``), instead of one
        per run.
    """
    out = Path(out_dir)
    drawn = [r for r in reports if r.series is not None and r.space is not None and len(r.series.time_s)]
    paths: list[Path] = []
    if overlay:
        for space in dict.fromkeys(r.space for r in drawn):
            group = [r for r in drawn if r.space == space]
            assert space is not None
            title = f"{space} space: " + ", ".join(f"{r.label} ({r.controller or '?'})" for r in group)
            paths.append(
                plot_runs(
                    [(r.label, r.series) for r in group if r.series is not None],
                    space,
                    out / f"compare-{space}.png",
                    title,
                )
            )
        if drawn:
            paths.append(plot_timing(drawn, out / "compare-timing.png", "loop timing"))
        return paths
    for report in drawn:
        assert report.series is not None and report.space is not None
        stem = _slug(f"{report.source.stem}-run{report.run}")
        title = f"{report.label}: {report.robot or '?'} / {report.controller or '?'} / {report.trajectory or '?'}" + (
            "" if report.complete else " (incomplete recording)"
        )
        paths.append(
            plot_runs([(report.controller or report.label, report.series)], report.space, out / f"{stem}.png", title)
        )
        paths.append(plot_timing([report], out / f"{stem}-timing.png", f"{report.label}: loop timing"))
    return paths
