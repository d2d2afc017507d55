"""``hil record OUT.mcap``: record everything a rig publishes on Zenoh (state, status, stats,
events) and optionally its CAN bus, into one MCAP file that Foxglove opens and ``hil report``
reads.

An existing OUT.mcap is refused unless ``--overwrite``; the file is created exclusively and
locked while it is written, so two recorders never write one file (even with
``--overwrite``, the second is refused while the first writes).

Prints ``hil record: ready`` on stderr once subscribed. Stops on SIGINT, SIGTERM or SIGHUP,
after ``--duration``, or with ``--until-run-end`` shortly after the controller's run-end
event; it always closes the file properly (summary and index) before it exits. Started with
``HIL_PARENT_PID`` in its environment (as ``hil demo`` starts it), it stops the same way
once that parent is gone, even one killed outright. A recorder that is itself killed leaves
a file that reads back up to its last complete chunk (at most about a second is lost).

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
from hil.cli.common import (
    MAX_WALL_DURATION_S,
    ArgumentParser,
    UsageError,
    add_bus_arguments,
    add_debug_flag,
    add_rig_argument,
    bounded_float,
    duration,
    on_stop_signals,
    output_file,
    run,
)
from hil.host.parent_watch import watch_parent
from hil.recording.recorder import GRACE_S, Recorder, RecorderOptions
from hil.recording.writer import RecordingExistsError, RecordingWriteError
from hil.telemetry.zenoh_session import CONNECT, ZenohSetupError, add_zenoh_arguments, config_from_args

PROG = "hil record"

#: Longest --grace [s].
MAX_GRACE_S = 60.0


def build_parser() -> argparse.ArgumentParser:
    """Arguments of ``hil record``."""
    parser = ArgumentParser(prog=PROG, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument(
        "out",
        metavar="OUT.mcap",
        type=output_file(),
        help="the file to write (an existing one is refused unless --overwrite)",
    )
    parser.add_argument(
        "--overwrite", action="store_true", help="replace an existing OUT.mcap (not one another recorder is writing)"
    )
    add_rig_argument(parser, help="record hil/RIG/** (default: scara)")
    parser.add_argument(
        "--duration",
        type=duration(MAX_WALL_DURATION_S),
        metavar="S",
        help=f"stop after S seconds, in (0, {MAX_WALL_DURATION_S:g}] (default: when signalled)",
    )
    parser.add_argument(
        "--until-run-end", action="store_true", help="stop shortly after the controller's first run-end event"
    )
    parser.add_argument(
        "--grace",
        type=bounded_float(0.0, MAX_GRACE_S, "s"),
        default=GRACE_S,
        metavar="S",
        help=f"with --until-run-end: keep recording S seconds after the event, in [0, {MAX_GRACE_S:g}] "
        f"(default {GRACE_S})",
    )
    add_bus_arguments(parser, can_help="also record every frame of this CAN bus, passively (e.g. socketcan:vcan0)")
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
    path = Path(args.out)
    check_out_path(path, args.overwrite)
    options = RecorderOptions(
        path=path,
        overwrite=args.overwrite,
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
        watch_parent(recorder.request_stop)  # with HIL_PARENT_PID: stop once that process is gone
        try:
            summary = recorder.run(on_ready=lambda: print(f"{PROG}: ready", file=sys.stderr, flush=True))
        except RecordingExistsError as error:  # created by another process since the check
            raise UsageError(f"{error} (give --overwrite to replace it)") from None
    print(summary_line(summary), file=sys.stderr)
    if args.json:
        print(json.dumps(summary))
    return 0


def check_out_path(path: Path, overwrite: bool) -> None:
    """Refuse, before any work, an output that is a directory, sits in no directory, or
    exists (unless ``overwrite``).

    Raises
    ------
    UsageError
        One line naming ``path`` and what to do.
    """
    if path.is_dir():
        raise UsageError(f"{path} is a directory: give the file to write, e.g. {path / 'run.mcap'}")
    if path.exists() and not overwrite:
        raise UsageError(f"{path} exists (give --overwrite to replace it)")
    if not path.parent.is_dir():
        raise UsageError(f"cannot create {path}: no directory {path.parent}")


def summary_line(summary: dict[str, Any]) -> str:
    """One line on what was written."""
    messages = sum(summary["messages"].values())
    runs = (
        ", ".join(
            f"run {r['run']}: {r['samples']} samples, {r['gaps']} gaps" + ("" if r["run_end"] else " (no run-end)")
            for r in summary["runs"]
        )
        or "no state samples"
    )
    can = summary.get("can")
    can_text = f"; {can['frames']} CAN frames ({can['dropped']} dropped)" if can else ""
    return (
        f"{PROG}: wrote {summary['path']}: {messages} messages in {summary['duration_s']:.1f} s, "
        f"{summary['state_samples']} state samples, {summary['state_gaps']} gaps "
        f"({summary['state_missing']} cycles missing); {runs}{can_text}; config {summary['config']}; "
        f"stopped by {summary['stopped_by']}"
    )
