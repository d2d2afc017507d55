"""A report of one or more recordings: read each, compute every run's figures, render text and
JSON, draw figures.

A recording cut short gives a partial report that says what is missing; a file that is not a
recording at all raises :class:`hil.recording.reader.RecordingError`.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence, cast

from hil.recording.reader import Recording, read_recording
from hil.report import tables
from hil.report.runs import RunReport, report_run


@dataclass
class Report:
    """The report of some recordings.

    Attributes
    ----------
    recordings
        The files read, in the order given.
    runs
        Every run of every file, in that order.
    figures
        The PNGs written (empty unless asked for).
    """

    recordings: list[Recording]
    runs: list[RunReport]
    figures: list[Path] = field(default_factory=list)

    @property
    def mismatches(self) -> list[RunReport]:
        """Complete runs whose figures differ from the controller's own."""
        return [r for r in self.runs if r.mismatch]

    @property
    def partial(self) -> bool:
        """Whether any file was cut short or any run is incomplete (an absent config answer
        or recorder metadata is noted, but does not make a report partial)."""
        return any(r.truncated for r in self.recordings) or any(r.missing for r in self.runs)


def build_report(paths: Sequence[str | Path], out_dir: str | Path | None = None, overlay: bool = False) -> Report:
    """Read ``paths`` and compute their runs' figures; with ``out_dir``, also write the PNGs
    and ``report.txt`` / ``report.json`` there.

    Raises
    ------
    RecordingError
        For the first file that is not a recording (missing, empty, not MCAP).
    """
    recordings = [read_recording(path) for path in paths]
    runs = [report_run(recording, run) for recording in recordings for run in recording.runs]
    report = Report(recordings, runs)
    if out_dir is not None:
        from hil.report.plots import plot_reports

        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        report.figures = plot_reports(runs, out, overlay or len(recordings) > 1)
        (out / "report.txt").write_text(render_text(report) + "\n")
        (out / "report.json").write_text(json.dumps(report_json(report), indent=1) + "\n")
    return report


def render_text(report: Report) -> str:
    """The text report (tables, notes and figure paths)."""
    text = tables.render(report.recordings, report.runs)
    if report.figures:
        text += "\n\n" + "\n".join(f"figure: {path}" for path in report.figures)
    return text


def json_ready(value: Any) -> Any:
    """``value`` with NaN and ±inf as None, tuples as lists and paths as strings."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_ready(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    return value


def run_json(report: RunReport) -> dict[str, Any]:
    """One run of the report as JSON-ready values."""
    return cast(
        dict[str, Any],
        json_ready(
            {
                "file": report.source,
                "run": report.run,
                "label": report.label,
                "robot": report.robot,
                "controller": report.controller,
                "space": report.space,
                "trajectory": report.trajectory,
                "timing": report.timing,
                "period_s": report.period_s,
                "complete": report.complete,
                "result": report.result,
                "controller_result": report.controller_result,
                "equal": report.equal,
                "differences": [
                    {"key": d.key, "recorded": d.recorded, "controller": d.controller} for d in report.differences
                ],
                "mismatch": report.mismatch,
                "continuity": report.continuity,
                "missing": report.missing,
                "notes": report.notes,
            }
        ),
    )


def report_json(report: Report) -> dict[str, Any]:
    """The whole report as one JSON-ready object (``hil report --json``)."""
    return cast(
        dict[str, Any],
        json_ready(
            {
                "recordings": [
                    {
                        "path": r.path,
                        "closed": r.closed,
                        "truncated": r.truncated,
                        "problem": r.problem,
                        "library": r.library,
                        "messages": r.message_counts,
                        "state_samples": len(r.state),
                        "undecodable": r.undecodable,
                        "metadata": r.metadata,
                        "missing": r.missing,
                    }
                    for r in report.recordings
                ],
                "runs": [run_json(run) for run in report.runs],
                "figures": report.figures,
                "mismatches": len(report.mismatches),
                "partial": report.partial,
            }
        ),
    )
