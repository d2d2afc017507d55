"""``hil drives``: bring-up tools for the drives on a bus.

``hil drives scan`` lists what answers on the bus next to what the rig file expects, commanding
nothing: CANopen (cia402) boot-ups and heartbeats, then device type and identity by SDO upload;
ODrive heartbeats (axis state, errors), then Get_Version by remote frame; hil-drive STATUS
frames (state, fault, configuration CRC). With ``--watch S`` it then configures the drives
through the protocol's drive bus (CANopen: SDO configuration and NMT start) and prints the
joint angles read for S seconds, never enabling them: no torque is commanded.

Exit status of ``scan``: 0 when every drive the rig expects answered and is the one it describes
(without a rig: when anything answered), 1 otherwise, 2 for bad arguments.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
import time
from typing import Any, Callable

from hil.cli.common import (
    ArgumentParser,
    UsageError,
    add_bus_arguments,
    add_debug_flag,
    add_rig_argument,
    bounded_float,
    run,
)

#: action → (``module:function`` of its ``main(argv) -> int``, one-line help).
ACTIONS: dict[str, tuple[str, str]] = {
    "scan": ("hil.cli.drives:scan_main", "what answers on the bus next to what the rig expects (commands nothing)"),
    "dbc": ("hil.cli.drives_dbc:main", "the DBC of a rig's drive bus, to decode a candump with cantools"),
}
#: action → ``module:function`` building its argument parser (for checks of documented commands).
PARSERS: dict[str, str] = {
    "scan": "hil.cli.drives:build_scan_parser",
    "dbc": "hil.cli.drives_dbc:build_parser",
}

#: Longest ``--listen`` and ``--watch`` [s].
MAX_LISTEN_S = 60.0
MAX_WATCH_S = 3600.0
#: How often ``--watch`` prints the joint angles [s].
WATCH_PRINT_S = 0.1


def _usage() -> str:
    lines = ["usage: hil drives ACTION [ARGS] (hil drives ACTION --help for each)", "", "actions:"]
    lines += [f"  {name:<6} {text}" for name, (_, text) in ACTIONS.items()]
    return "\n".join(lines)


def action_main(name: str) -> Callable[[list[str] | None], int]:
    """The ``main`` of action ``name`` (imports its module)."""
    module, _, function = ACTIONS[name][0].partition(":")
    main: Callable[[list[str] | None], int] = getattr(importlib.import_module(module), function)
    return main


def action_parser(name: str) -> argparse.ArgumentParser:
    """The argument parser of action ``name`` (imports its module)."""
    module, _, function = PARSERS[name].partition(":")
    parser: argparse.ArgumentParser = getattr(importlib.import_module(module), function)()
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``hil drives ACTION``; returns the exit status."""
    args = sys.argv[1:] if argv is None else list(argv)
    if not args:  # one line, as every subcommand's refusal
        print(f"hil drives: error: an ACTION is required: {', '.join(ACTIONS)} (see --help)", file=sys.stderr)
        return 2
    if args[0] in ("-h", "--help"):
        print(_usage())
        return 0
    if args[0] not in ACTIONS:
        print(
            f"hil drives: error: unknown action {args[0]!r}; there are {', '.join(ACTIONS)} (see --help)",
            file=sys.stderr,
        )
        return 2
    return action_main(args[0])(args[1:])


# -- hil drives scan ------------------------------------------------------------------------------


def build_scan_parser() -> argparse.ArgumentParser:
    """Arguments of ``hil drives scan``."""
    from drivers.registry import PROTOCOLS

    parser = ArgumentParser(
        prog="hil drives scan", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    add_bus_arguments(parser, can_help="the bus, e.g. socketcan:can0 (default: the rig's)", checked=True)
    add_rig_argument(
        parser, default=None, help="rig name or file to compare with (its protocol is the default --protocol)"
    )
    parser.add_argument("--protocol", choices=tuple(PROTOCOLS), help="drive protocol (default: the rig's)")
    parser.add_argument(
        "--listen",
        type=bounded_float(0.0, MAX_LISTEN_S, "s", low_open=True),
        default=1.0,
        metavar="S",
        help="how long to listen before asking [s] (default 1)",
    )
    parser.add_argument(
        "--probe",
        action="store_true",
        help="also ask every node id that stayed silent (CANopen: SDO upload of 0x1000 to 1..127; "
        "ODrive: Get_Version of 0..63)",
    )
    parser.add_argument(
        "--watch",
        type=bounded_float(0.0, MAX_WATCH_S, "s", low_open=True),
        metavar="S",
        help="after the scan, configure the rig's drives (never enable them) and print the joint "
        "angles read for S seconds",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    add_debug_flag(parser)
    return parser


def scan_main(argv: list[str] | None = None) -> int:
    """Run ``hil drives scan``; returns the exit status."""
    from drivers.interface import RigMismatchError
    from drivers.transport import BusOpenError

    args = build_scan_parser().parse_args(argv)
    return run(_scan, args, "hil drives scan", (BusOpenError, RigMismatchError))


def _scan(args: argparse.Namespace) -> int:
    from drivers.registry import protocol as protocol_of
    from drivers.transport import open_bus, parse_can_spec
    from hil.loop.session import resolve_rig

    if args.rig is None and (args.protocol is None or args.can is None):
        raise UsageError("give --rig, or --protocol and --can (nothing to scan with otherwise)")
    if args.watch is not None and args.rig is None:
        raise UsageError("--watch needs --rig (the drives are configured and scaled by it)")
    rig = resolve_rig(args.rig, args.can) if args.rig is not None else None
    name = args.protocol or (rig.drive.protocol if rig is not None else None)
    assert name is not None
    if rig is not None and rig.drive.protocol != name:
        raise UsageError(f"rig {rig.name} is on protocol {rig.drive.protocol}, not {name}: drop --protocol or the rig")
    proto = protocol_of(name)
    scanner = proto.scanner()
    if scanner is None:
        raise UsageError(f"protocol {name} cannot be scanned")
    if rig is not None:
        interface, channel, bitrate = rig.bus.interface, rig.bus.channel, rig.bus.bitrate_bit_s
    else:
        interface, channel = parse_can_spec(args.can)
        bitrate = 1_000_000
    bus = open_bus(interface, channel, bitrate, None)
    try:
        found = scanner(bus, rig, args.listen, probe=args.probe)
        status = scan_status(found, rig is not None)
        where = f"{interface}:{channel}"
        if args.json:
            print(
                json.dumps(
                    {
                        "can": where,
                        "protocol": name,
                        "rig": None if rig is None else rig.name,
                        "listen_s": args.listen,
                        "probe": args.probe,
                        "ok": status == 0,
                        "drives": [f.as_dict() for f in found],
                    }
                )
            )
        else:
            print(format_scan(found, name, where, None if rig is None else rig.name))
        if args.watch is not None and rig is not None:
            if status != 0:
                print(
                    f"hil drives scan: not watching: the drives are not the rig's {rig.name} (see above)",
                    file=sys.stderr,
                )
                return status
            watch(bus, rig, args.watch, args.json)
        return status
    finally:
        bus.shutdown()


def scan_status(found: list[Any], with_rig: bool) -> int:
    """0 when every drive the rig expects is there and matches (without a rig: when anything
    answered), else 1."""
    if not with_rig:
        return 0 if any(f.seen for f in found) else 1
    return 0 if found and all(f.as_expected for f in found) else 1


def format_scan(found: list[Any], protocol: str, where: str, rig: str | None) -> str:
    """The scan as a table, one row per node, and one line per difference."""
    header = ("node", "joint", "state", "identity / version", "fault", f"rig {rig}" if rig else "expected")
    rows = [(str(f.node), f.joint or "-", f.state, f.identity, f.fault, f.expected) for f in found]
    widths = [max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(header)]
    lines = [f"{protocol} on {where}: {sum(f.seen for f in found)} node(s) answered"]
    lines.append("  ".join(h.ljust(w) for h, w in zip(header, widths)).rstrip())
    for row in rows:
        lines.append("  ".join(c.ljust(w) for c, w in zip(row, widths)).rstrip())
    for f in found:
        for difference in f.differences:
            lines.append(f"node {f.node}{f' ({f.joint})' if f.joint else ''}: {difference}")
    if not rows:
        lines.append("nothing answered: is the bus up, at the drives' bit rate, terminated, and the drives powered?")
    foreign = [f.node for f in found if f.expected == "no"]
    if foreign and rig:
        lines.append(f"nodes {foreign} answer but rig {rig} has none such (another device, or a wrong node id)")
    return "\n".join(lines)


def watch(bus: Any, rig: Any, seconds: float, as_json: bool) -> None:
    """Configure the rig's drives through its protocol's drive bus (no enable: no torque) and
    print the joint angles every :data:`WATCH_PRINT_S` for ``seconds`` [s]."""
    import math

    from drivers.registry import open_drives

    drives = open_drives(bus, rig)
    names = [joint.name for joint in rig.joints]
    try:
        drives.configure(rig.loop.startup_timeout_s)
        start = time.monotonic()
        end = start + seconds
        while True:
            now = time.monotonic()
            if now >= end:
                break
            reading = drives.read(now + max(rig.loop.encoder_deadline_s, 0.02))
            stamp = time.monotonic() - start
            if as_json:
                print(
                    json.dumps(
                        {
                            "t_s": round(stamp, 4),
                            "position_rad": list(reading.position_rad),
                            "fresh": list(reading.fresh),
                        }
                    )
                )
            else:
                angles = "  ".join(
                    f"{n} {q:+.5f} rad ({math.degrees(q):+8.3f}°){'' if ok else ' stale'}"
                    for n, q, ok in zip(names, reading.position_rad, reading.fresh)
                )
                print(f"t {stamp:7.3f} s  {angles}")
            sys.stdout.flush()
            drives.idle(max(0.0, min(WATCH_PRINT_S - (time.monotonic() - now), end - time.monotonic())))
    finally:
        try:
            drives.disable(0.0)  # they were never enabled; a stop is still the way out
        finally:
            drives.close()
