"""``hil bus-load``: the worst-case load of a rig's drive bus, frame by frame, from the DBC.

Each frame is counted at its worst-case length with bit stuffing (interframe space included):
one SYNC and one CURRENT_CMD per joint per control period from the controller, one ENCODER per
drive per SYNC, and each drive's periodic STATUS. Exits with status 1 when the total exceeds
``--max-load`` (default 50 %).
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict

from drivers.busload import DEFAULT_MAX_LOAD, BusLoad, rig_bus_load
from drivers.rig import load_rig
from hil.cli.common import ArgumentParser, UsageError, add_debug_flag, add_rig_argument, run


def build_parser() -> argparse.ArgumentParser:
    """Arguments of ``hil bus-load``."""
    parser = ArgumentParser(
        prog="hil bus-load", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    add_rig_argument(parser, required=True, metavar="FILE|NAME", help="rig name (scara, cicese) or file")
    parser.add_argument(
        "--max-load",
        type=float,
        default=100.0 * DEFAULT_MAX_LOAD,
        metavar="PERCENT",
        help=f"fail above this load [%% of the bit rate], in (0, 100] (default {100.0 * DEFAULT_MAX_LOAD:g})",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    add_debug_flag(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``hil bus-load``; returns the exit status (0 within the limit, 1 above it, 2 bad input)."""
    args = build_parser().parse_args(argv)
    return run(_bus_load, args, "hil bus-load")


def format_table(load: BusLoad) -> str:
    """A Markdown table of the frames and a line with the total."""
    lines = [
        f"rig {load.rig}: {1.0 / load.period_s:g} Hz control loop, {load.bitrate_bit_s / 1e6:g} Mbit/s, "
        "worst-case frame lengths with bit stuffing",
        "",
        "| frame | id(s) | DLC | worst-case bits | frames/s | bit/s | share |",
        "|---|---|---:|---:|---:|---:|---:|",
    ]
    for frame in load.frames:
        ids = ", ".join(f"0x{i:03X}" if i < 0x800 else f"0x{i:08X}" for i in frame.frame_ids)
        lines.append(
            f"| {frame.name} | {ids} | {frame.dlc} | {frame.frame_bits} | {frame.frames_per_s:g} | "
            f"{frame.bits_per_s:g} | {100.0 * frame.load:.2f} % |"
        )
    lines.append(
        f"| total | | | | {sum(f.frames_per_s for f in load.frames):g} | {load.bits_per_s:g} | "
        f"{100.0 * load.load:.2f} % |"
    )
    events = [frame.name for frame in load.frames if frame.frames_per_s == 0]
    lines += [
        "",
        "share: of the bus bit rate"
        + (f"; {', '.join(events)}: 0 frames/s (sent on state changes only, or not on this rig)." if events else "."),
    ]
    return "\n".join(lines)


def _bus_load(args: argparse.Namespace) -> int:
    max_load = args.max_load / 100.0
    if not 0.0 < max_load <= 1.0:
        raise UsageError(f"--max-load must be in (0, 100] %, got {args.max_load:g}")
    load = rig_bus_load(load_rig(args.rig))
    within = load.load <= max_load
    if args.json:
        print(json.dumps({**asdict(load), "max_load": max_load, "within_limit": within}))
    else:
        print(format_table(load))
    if not within:
        print(
            f"hil bus-load: bus load {100.0 * load.load:.2f} % exceeds the limit of {args.max_load:g} %",
            file=sys.stderr,
        )
        return 1
    if not args.json:
        print(f"bus load {100.0 * load.load:.2f} % is within the limit of {args.max_load:g} %")
    return 0
