"""``hil record OUT.mcap``: record everything a rig publishes on Zenoh (state, status, stats,
events) and optionally its CAN bus, into one MCAP file that Foxglove opens and ``hil report``
reads.

Prints ``hil record: ready`` on stderr once subscribed. Stops on SIGINT/SIGTERM, after
``--duration``, or with ``--until-run-end`` shortly after the controller's run-end event; it
always closes the file properly (summary and index) before it exits. A recorder that is
killed leaves a file that reads back up to its last complete chunk (at most about a second
is lost).

Exit status: 0 when the file was written, 2 for bad input (arguments, a Zenoh config, a CAN
channel or an output path that cannot be used), 1 otherwise.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from drivers.transport import BusOpenError
from hil.cli.common import UsageError, add_debug_flag, on_stop_signals, run
from hil.recording.recorder import GRACE_S, Recorder, RecorderOptions
from hil.recording.writer import RecordingWriteError
from hil.telemetry.zenoh_session import CONNECT, ZenohSetupError, add_zenoh_arguments, config_from_args

PROG = "hil record"


def build_parser() -> argparse.ArgumentParser:
    """Arguments of ``hil record``."""
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("out", metavar="OUT.mcap", help="the file to write (replaced if it exists)")
    parser.add_argument("--rig", default="scara", help="record hil/RIG/** (default: scara)")
    parser.add_argument("--duration", type=float, metavar="S", help="stop after S seconds (default: when signalled)")
    parser.add_argument("--until-run-end", action="store_true",
                        help="stop shortly after the controller's first run-end event")
    parser.add_argument("--grace", type=float, default=GRACE_S, metavar="S",
                        help=f"with --until-run-end: keep recording S seconds after the event (default {GRACE_S})")
    parser.add_argument("--can", metavar="INTERFACE:CHANNEL",
                        help="also record every frame of this CAN bus, passively (e.g. socketcan:vcan0)")
    parser.add_argument("--json", action="store_true", help="print a JSON summary on stdout at the end")
    add_zenoh_arguments(parser)
    add_debug_flag(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``hil record``; returns the exit status."""
    args = build_parser().parse_args(argv)
    args.command_line = ["hil", "record", *(sys.argv[1:] if argv is None else argv)]
    return run(_record, args, PROG, (ZenohSetupError, BusOpenError, RecordingWriteError))


def _record(args: argparse.Namespace) -> int:
    if args.duration is not None and not args.duration > 0:
        raise UsageError(f"--duration must be positive, got {args.duration}")
    if not args.grace >= 0:
        raise UsageError(f"--grace must not be negative, got {args.grace}")
    options = RecorderOptions(
        path=Path(args.out),
        rig=args.rig,
        duration_s=args.duration,
        until_run_end=args.until_run_end,
        grace_s=args.grace,
        can_spec=args.can,
        command_line=tuple(args.command_line),
    )
    try:
        recorder = Recorder(options, config_from_args(args, CONNECT))
    except ValueError as error:
        raise UsageError(str(error)) from None

    with on_stop_signals(recorder.request_stop):
        summary = recorder.run(on_ready=lambda: print(f"{PROG}: ready", file=sys.stderr, flush=True))
    print(summary_line(summary), file=sys.stderr)
    if args.json:
        print(json.dumps(summary))
    return 0


def summary_line(summary: dict[str, Any]) -> str:
    """One line on what was written."""
    messages = sum(summary["messages"].values())
    runs = ", ".join(
        f"run {r['run']}: {r['samples']} samples, {r['gaps']} gaps" + ("" if r["run_end"] else " (no run-end)")
        for r in summary["runs"]
    ) or "no state samples"
    can = summary.get("can")
    can_text = f"; {can['frames']} CAN frames ({can['dropped']} dropped)" if can else ""
    return (
        f"{PROG}: wrote {summary['path']}: {messages} messages in {summary['duration_s']:.1f} s, "
        f"{summary['state_samples']} state samples, {summary['state_gaps']} gaps "
        f"({summary['state_missing']} cycles missing); {runs}{can_text}; config {summary['config']}; "
        f"stopped by {summary['stopped_by']}"
    )
