"""``hil fault-proxy``: a bus-level fault proxy between two CAN channels. It forwards every frame
between the controller's channel and the drives' channel (e.g. vcan0 and vcan1) and injects the
faults given (drop, delay, duplicate, reorder, corrupt, spoof, babble, error-frames, bus-off,
encoder-freeze, encoder-jump, silence) until SIGINT or SIGTERM; then a summary (a table on
stderr, or one JSON object on stdout with ``--json``).

Once both buses are open it prints one line to stderr that starts with ``hil fault-proxy: ready``.
python-can's virtual buses do not reach across processes, so across processes this is for
socketcan channels (``socketcan:vcan0``).
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
from typing import Any

from drivers.transport import BusOpenError, open_bus, parse_can_spec
from hil.cli.common import ArgumentParser, UsageError, add_debug_flag, add_rig_argument, on_stop_signals, run, seed
from hil_common.fault_spec import FaultSpec, FaultSpecError, load_fault_file, parse_fault

PROG = "hil fault-proxy"

#: The first words of the line printed once the proxy forwards.
READY = f"{PROG}: ready"

_EPILOG = """fault kinds and their keys (KIND:key=value,...; in a file, [[fault]] tables with kind = "KIND"):
  drop | delay (delay_s) | duplicate (copies) | reorder | corrupt (bits) | spoof (as_id)
      filter: direction=to-drives|to-controller|both, frame=sync|encoder|current-cmd|status|
      drive-control|velocity|any, node=1..127, id=0x181; selection: p, burst, every
  encoder-freeze | encoder-jump (counts) | silence: node (required); selection: p, burst, every
  babble (id, rate_hz) | error-frames (class=bus-error|crc|no-ack|warning|passive, rate_hz) |
      bus-off; each: direction
  every kind: at_s, duration_s [s since start] or at_sync, duration_syncs [SYNCs]
"""


def build_parser() -> argparse.ArgumentParser:
    """Arguments of ``hil fault-proxy``."""
    parser = ArgumentParser(
        prog=PROG, description=__doc__, epilog=_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--controller-side",
        required=True,
        metavar="INTERFACE:CHANNEL",
        help="the controller's channel, e.g. socketcan:vcan0",
    )
    parser.add_argument(
        "--drive-side",
        required=True,
        metavar="INTERFACE:CHANNEL",
        help="the drives' (or the emulator's) channel, e.g. socketcan:vcan1",
    )
    parser.add_argument(
        "--fault",
        action="append",
        default=[],
        metavar="SPEC",
        help="a fault KIND:key=value,... (repeatable; applied after --faults, in order)",
    )
    parser.add_argument("--faults", metavar="FILE", help="a scenario file of [[fault]] tables (configs/faults/*.toml)")
    add_rig_argument(parser, help="the rig whose drive protocol the frames speak (default scara)")
    parser.add_argument("--seed", type=seed, default=0, help="seed of every random choice, 0..2**32-1 (default 0)")
    parser.add_argument("--json", action="store_true", help="print the summary as one JSON object on stdout")
    add_debug_flag(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``hil fault-proxy``; returns the exit status."""
    args = build_parser().parse_args(argv)
    return run(_proxy, args, PROG, (BusOpenError, FaultSpecError))


def _channel(option: str, spec: str) -> tuple[str, str]:
    if not all(spec.partition(":")[::2]):  # parse_can_spec's own message names --can
        raise UsageError(f"{option} expects INTERFACE:CHANNEL such as socketcan:vcan0; got {spec!r}")
    try:
        return parse_can_spec(spec)
    except ValueError as error:
        raise UsageError(f"{option}: {error}") from None


def _proxy(args: argparse.Namespace) -> int:
    from hil.faults.proxy import FaultProxy, ProxyPump  # imports python-can: slow on an emulated VM

    controller = _channel("--controller-side", args.controller_side)
    drives = _channel("--drive-side", args.drive_side)
    if controller == drives:
        raise UsageError(f"--controller-side and --drive-side are both {args.drive_side}: the proxy would loop")
    specs: list[FaultSpec] = load_fault_file(args.faults) if args.faults else []
    specs += [parse_fault(text) for text in args.fault]
    from drivers.frame_roles import frame_roles
    from drivers.rig import load_rig

    # every spec checked against the rig's protocol before a bus is opened
    proxy = FaultProxy(specs, seed=args.seed, roles=frame_roles(load_rig(args.rig)))

    stop = threading.Event()
    controller_bus = open_bus(*controller)
    try:
        drive_bus = open_bus(*drives)
        try:
            with on_stop_signals(lambda name: stop.set()):
                pump = ProxyPump(controller_bus, drive_bus, proxy)
                kinds = ", ".join(spec.kind for spec in specs) or "none"
                print(
                    f"{READY}: {':'.join(controller)} (controller) <-> {':'.join(drives)} (drives), "
                    f"faults: {kinds}, seed {args.seed}; SIGINT or SIGTERM stops",
                    file=sys.stderr,
                    flush=True,
                )
                pump.serve(stop.is_set)
            summary = pump.summary()
        finally:
            drive_bus.shutdown()
    finally:
        controller_bus.shutdown()
    if args.json:
        print(json.dumps(summary), flush=True)
    else:
        print(format_summary(summary), file=sys.stderr, flush=True)
    return 0


def format_summary(summary: dict[str, Any]) -> str:
    """The summary of :meth:`hil.faults.proxy.ProxyPump.summary` as a plain-text table."""
    lines = [
        f"{PROG}: {summary['syncs']} SYNCs from the controller, seed {summary['seed']}, "
        f"{summary['pending']} delayed frames never sent, latest release {summary['late_s_max'] * 1e3:.3f} ms late",
        f"{'direction':<15}{'received':>10}{'forwarded':>11}{'injected':>10}{'blocked':>9}"
        f"{'err frames':>12}{'sent':>10}{'send errors':>13}",
    ]
    for direction, c in summary["directions"].items():
        lines.append(
            f"{direction:<15}{c['received']:>10}{c['forwarded']:>11}{c['injected']:>10}{c['blocked']:>9}"
            f"{c['error_frames_received']:>12}{c['sent']:>10}{c['send_errors']:>13}"
        )
    for fault in summary["faults"]:
        counters = ", ".join(f"{key} {value}" for key, value in fault.items() if key not in ("kind", "source"))
        lines.append(f"fault {fault['kind']} ({fault['source']}): {counters}")
    if not summary["faults"]:
        lines.append("faults: none")
    return "\n".join(lines)
