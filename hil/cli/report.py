"""``hil report RUN.mcap``: the papers' tables, loop timing, cycle continuity and figures of
the runs in a recording, checked against the controller's own results.

Paper 000's maximum, quadratic (RMS) error and variance for operational-space runs, paper
001's RMS joint errors (overall and t ≥ 5 s) for joint-space runs, computed from the recorded
state samples by the code that computes the controller's result; when the recording has that
result (the run-end event), the two are set side by side and any figure that differs is
flagged. ``--compare A.mcap B.mcap …`` puts the runs of several recordings in one table and
overlays their plots. ``--out DIR`` writes the PNGs, ``report.txt`` and ``report.json``.

A recording that was cut short (a killed recorder) gives a partial report that says what is
missing.

Exit status: 0 for a report (partial or not), 1 when a complete run's figures differ from the
controller's, 2 for a file that is not a recording (missing, empty, not MCAP) or bad arguments.
"""

from __future__ import annotations

import argparse
import json
import sys

from hil.cli.common import ArgumentParser, UsageError, add_debug_flag, output_directory, run
from hil.recording.reader import RecordingError
from hil.report.build import build_report, render_text, report_json

PROG = "hil report"


def build_parser() -> argparse.ArgumentParser:
    """Arguments of ``hil report``."""
    parser = ArgumentParser(prog=PROG, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("recording", nargs="?", metavar="RUN.mcap", help="a recording of hil record")
    parser.add_argument(
        "--compare",
        nargs="+",
        metavar="FILE",
        default=[],
        help="more recordings: every run side by side in one table, plots overlaid",
    )
    parser.add_argument(
        "--out",
        metavar="DIR",
        type=output_directory,
        help="write the figures (PNG), report.txt and report.json here (made if missing)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of the tables")
    add_debug_flag(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``hil report``; returns the exit status."""
    args = build_parser().parse_args(argv)
    return run(_report, args, PROG, (RecordingError,))


def _report(args: argparse.Namespace) -> int:
    paths = ([args.recording] if args.recording else []) + list(args.compare)
    if not paths:
        raise UsageError("give a recording (RUN.mcap) or --compare A.mcap B.mcap ...")
    report = build_report(paths, args.out, overlay=bool(args.compare))
    if args.json:
        print(json.dumps(report_json(report)))
    else:
        print(render_text(report))
    for mismatch in report.mismatches:
        keys = ", ".join(d.key for d in mismatch.differences)
        print(f"{PROG}: {mismatch.label}: figures differ from the controller's own result: {keys}", file=sys.stderr)
    return 1 if report.mismatches else 0
