"""``hil faults run``: the fault-scenario suite. Each scenario injects one fault into a whole
rig (emulator, fault proxy, controller service, Zenoh, recorder) and checks that it ends safe:
zero current, drives disabled or faulted, the reason in the recording, no automatic resume.
Prints a table (scenario, expected, observed, time to safe, pass/fail), or JSON with
``--json``; ``--list`` lists the scenarios. Exit status 0 when none failed (skipped ones do not
fail), 1 otherwise, 2 for bad arguments.

The scenarios that kill or freeze the controller process need a CAN channel two processes
share: ``--can socketcan:vcan0``; without one they are skipped, saying so. They run on the
rig's protocol as the others do (``hil faults run --rig scara-cia402 --can socketcan:vcan0 1 3``).
"""

from __future__ import annotations

import argparse
import json
import sys

from hil.cli.common import ArgumentParser, UsageError, add_bus_arguments, add_debug_flag, add_rig_argument, run

PROG = "hil faults"


def build_parser() -> argparse.ArgumentParser:
    """Arguments of ``hil faults``."""
    parser = ArgumentParser(prog=PROG, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="action", required=True)
    run_parser = sub.add_parser("run", help="run the scenarios (all, or those named)")
    run_parser.add_argument("scenarios", nargs="*", metavar="N|NAME", help="scenario numbers or names (default: all)")
    run_parser.add_argument("--list", action="store_true", help="list the scenarios and exit")
    run_parser.add_argument("--json", action="store_true", help="one JSON object per scenario on stdout")
    add_rig_argument(
        run_parser,
        help="rig of the scenarios, on its protocol (the process scenarios start `hil emulate` "
        "and `hil run` on it): a SCARA or CICESE rig with [safety] (default scara)",
    )
    add_bus_arguments(
        run_parser,
        can_help="kernel CAN channel for the process scenarios (socketcan:vcan0); it must exist",
        metavar="socketcan:CHANNEL",
        checked=True,
    )
    add_debug_flag(run_parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``hil faults``; returns the exit status."""
    args = build_parser().parse_args(argv)
    return run(_faults, args, PROG)


def _check_kernel_channel(spec: str) -> None:
    """An explicit ``--can`` must be a socketcan channel that exists (the process scenarios share
    it between processes; python-can's virtual buses do not reach across them)."""
    from drivers.transport import CREATE_VCAN0, socketcan_available

    interface, _, channel = spec.partition(":")
    if interface != "socketcan":
        raise UsageError(
            f"--can {spec!r}: the process scenarios need a kernel channel two processes share, "
            "socketcan:CHANNEL (e.g. socketcan:vcan0)"
        )
    if not socketcan_available(channel):
        create = CREATE_VCAN0.replace("vcan0", channel)
        raise UsageError(f"--can {spec!r}: no CAN channel {channel} on this host (a virtual one: {create})")


def _faults(args: argparse.Namespace) -> int:
    from hil.faults.runner import format_table, refusal, run_one, select

    try:
        scenarios = select(args.scenarios)
    except ValueError as error:
        raise UsageError(str(error)) from None
    from drivers.rig import load_rig

    rig = load_rig(args.rig)
    why = refusal(rig)
    if why is not None:
        raise UsageError(f"--rig {args.rig}: {why}")
    if args.can is not None:
        _check_kernel_channel(args.can)
    if args.list:
        for s in scenarios:
            needs = f"  [{s.needs}]" if s.needs else ""
            print(f"{s.number:>2}  {s.name:<19} {s.fault}\n    expected: {s.expected}{needs}")
        return 0
    outcomes = []
    for scenario in scenarios:
        outcome = run_one(scenario, args.rig, args.can)
        outcomes.append(outcome)
        if args.json:
            print(json.dumps(outcome.as_dict(), default=str), flush=True)
        else:
            print(
                f"{PROG}: {scenario.number:>2} {scenario.name}: {outcome.status} ({outcome.wall_s:.1f} s)",
                file=sys.stderr,
                flush=True,
            )
    if not args.json:
        print(format_table(outcomes))
    return 0 if all(o.status in ("pass", "skip", "n/a") for o in outcomes) else 1
