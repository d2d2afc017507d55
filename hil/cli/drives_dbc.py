"""``hil drives dbc``: the DBC of a rig's drive bus, to decode a candump of it with a tool that
shares no code with hil (cantools, SavvyCAN, a bus monitor).

    hil drives dbc --rig scara-cia402 > scara-cia402.dbc
    candump -L vcan0 > bus.log   # or python -m can.logger -i socketcan -c vcan0 -f bus.log
    python -m cantools decode scara-cia402.dbc < bus.log

cia402: made from the rig (its node ids, PDO mapping, SYNC and heartbeat COB-IDs) with the
positions in joint rad and the torques in joint N·m (``drivers/cia402/dbc.py``). hil-drive:
``drivers/hil_drive.dbc`` as it is (node 1's ids). ODrive: its own CANSimple DBC, shipped by
the ``odrive-can`` package, is the reference; there is nothing rig-specific to export.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path
from typing import Any, Callable

from drivers.rig import Rig, load_rig
from hil.cli.common import ArgumentParser, UsageError, add_debug_flag, add_rig_argument, output_file, run

PROG = "hil drives dbc"
#: One line for ``hil drives``' list of actions.
HELP = "the DBC of a rig's bus (cia402: from its PDO mapping, joint units), to decode a candump"

#: protocol → ``module:function`` making the DBC text of a rig on it.
EXPORTERS: dict[str, str] = {
    "cia402": "drivers.cia402.dbc:rig_dbc",
    "hil-drive": "hil.cli.drives_dbc:hil_drive_dbc",
}


def hil_drive_dbc(rig: Rig) -> str:
    """hil-drive's DBC file (its frames are the same on every rig)."""
    from drivers.protocol import DBC_PATH

    return DBC_PATH.read_text()


def build_parser() -> argparse.ArgumentParser:
    """Arguments of ``hil drives dbc``."""
    parser = ArgumentParser(prog=PROG, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    configure_parser(parser)
    return parser


def configure_parser(parser: argparse.ArgumentParser) -> None:
    """Add ``hil drives dbc``'s arguments to ``parser``."""
    add_rig_argument(parser, required=True, help="rig name or file, e.g. scara-cia402")
    parser.add_argument("--out", type=output_file(".dbc"), metavar="FILE.dbc", help="write here (default: stdout)")
    add_debug_flag(parser)


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """``dbc`` as a sub-parser of an ``argparse`` subparsers action (``main`` as its ``func``)."""
    parser: argparse.ArgumentParser = subparsers.add_parser(
        "dbc", help=HELP, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    configure_parser(parser)
    parser.set_defaults(func=lambda args: run(_dbc, args, PROG, (ValueError,)))
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``hil drives dbc``; returns the exit status."""
    args = build_parser().parse_args(argv)
    return run(_dbc, args, PROG, (ValueError,))


def exporter(rig: Rig) -> Callable[[Rig], str]:
    """The DBC maker of ``rig``'s protocol, or a :class:`UsageError` naming the rig and the
    protocols that have one."""
    target = EXPORTERS.get(rig.drive.protocol)
    if target is None:
        raise UsageError(
            f"rig {rig.name}: protocol {rig.drive.protocol!r} has no DBC to export (there is one for "
            f"{', '.join(EXPORTERS)}; odrive's own CANSimple DBC ships with the odrive-can package)"
        )
    module, _, name = target.partition(":")
    make: Callable[[Rig], str] = getattr(importlib.import_module(module), name)
    return make


def _dbc(args: argparse.Namespace) -> int:
    rig = load_rig(args.rig)
    text = exporter(rig)(rig)
    if args.out:
        Path(args.out).write_text(text)
        print(
            f"{PROG}: {args.out}: {sum(line.startswith('BO_ ') for line in text.splitlines())} frames of rig {rig.name} ({rig.drive.protocol})",
            file=sys.stderr,
        )
    else:
        sys.stdout.write(text)
    return 0
