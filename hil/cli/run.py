"""``hil run``: the controller process. Drives a rig over CAN (the emulator or real drives),
one control cycle per period, and ends with the result table (or ``--json``: the keys of
``hil simulate --json`` plus loop timing, misses and rejected frames).

Exit status: 0 when the run completed, 1 after a safe stop (the reason is printed) or when
the drives cannot be started, 2 for bad input (configs, arguments, a rig that disagrees).
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from drivers.interface import DriveError, RigMismatchError
from drivers.transport import BusOpenError, parse_can_spec
from hil.cli.common import (
    ArgumentParser,
    UsageError,
    add_bus_arguments,
    add_debug_flag,
    add_rig_argument,
    duration,
    realtime_flag,
    run,
)
from hil.cli.simulate import format_table
from hil.control import PairingError
from hil.loop.realtime import (
    RealtimeChoice,
    choose_realtime,
    lock_memory,
    query_limits,
    realtime_thread,
    set_rt_priority,
)
from hil.loop.session import RunPlan, open_controller_bus, plan_run, resolve_rig, run_plan
from hil.run.start import StartError, TrajectoryError
from hil.service.commands import MAX_DURATION_S

#: Errors that mean the input was wrong (exit 2).
RUN_INPUT_ERRORS: tuple[type[BaseException], ...] = (
    PairingError,
    TrajectoryError,
    StartError,
    RigMismatchError,
    BusOpenError,
)


def add_run_arguments(parser: argparse.ArgumentParser, default_rig: str | None = "scara") -> None:
    """Arguments shared by ``hil run`` and ``hil demo``."""
    add_rig_argument(parser, default=default_rig)
    parser.add_argument("--controller", help="controller name or file (default: the rig's)")
    parser.add_argument("--trajectory", help="trajectory name or file (default: the robot's paper task)")
    parser.add_argument(
        "--duration",
        type=duration(),
        metavar="S",
        help=f"run length [s], in (0, {MAX_DURATION_S:g}] (default: the robot's)",
    )
    add_bus_arguments(parser, timing="controller")
    parser.add_argument(
        "--ideal-sensors",
        action="store_true",
        help="2**28 counts per radian homed at the start pose, no noise, the drives' VELOCITY frames (both ends must agree)",
    )
    parser.add_argument(
        "--rt-priority",
        type=int,
        metavar="N",
        help="SCHED_FIFO priority of the loop's thread, 1..99, or 0 for normal priority (default: in realtime, "
        "hil run and hil serve take 50 where the process may)",
    )
    parser.add_argument(
        "--lock-memory",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="mlockall the process, no page faults in the loop (default: with a SCHED_FIFO priority)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    add_debug_flag(parser)


def build_parser() -> argparse.ArgumentParser:
    """Arguments of ``hil run``."""
    parser = ArgumentParser(prog="hil run", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_run_arguments(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``hil run``; returns the exit status."""
    args = build_parser().parse_args(argv)
    return run(_run, args, "hil run", RUN_INPUT_ERRORS)


def checked_can_spec(spec: str) -> tuple[str, str]:
    """``--can INTERFACE:CHANNEL`` split, or a :class:`UsageError` (exit 2) naming the form."""
    try:
        return parse_can_spec(spec)
    except ValueError as error:
        raise UsageError(str(error)) from None


def plan_from_args(args: argparse.Namespace) -> RunPlan:
    """The run the arguments ask for, checked."""
    if args.can is not None:
        checked_can_spec(args.can)
    rig = resolve_rig(args.rig, args.can, realtime_flag(args))
    if args.duration is not None and args.duration < rig.period_s:
        raise UsageError(
            f"--duration {args.duration:g} s is shorter than rig {rig.name}'s control period ({rig.period_s:g} s)"
        )
    emulated_bus = rig.bus.interface == "virtual" or rig.bus.channel.startswith("vcan")
    if rig.timing == "lockstep" and args.timing is None and not emulated_bus:
        # Lockstep sends the next SYNC as soon as a cycle is done: right for the emulator, wrong
        # for real drives, which expect one SYNC per period.
        raise UsageError(
            f"rig {rig.name} is lockstep but {rig.bus.interface}:{rig.bus.channel} looks like a real bus: "
            "give --realtime for real drives (or --lockstep if an emulator is on it)"
        )
    return plan_run(rig, args.controller, args.trajectory, args.duration, None, args.ideal_sensors)


def realtime_choice(args: argparse.Namespace, realtime: bool) -> RealtimeChoice:
    """``--rt-priority`` and ``--lock-memory`` against what this process may do (the default:
    SCHED_FIFO 50 and locked memory for a realtime run where permitted); exit 2 for a priority
    outside 0..99 or one given for a lockstep run."""
    try:
        return choose_realtime(realtime, args.rt_priority, args.lock_memory, query_limits())
    except ValueError as error:
        raise UsageError(str(error)) from None


def realtime_setup(args: argparse.Namespace) -> list[str]:
    """Apply an explicit ``--rt-priority`` and ``--lock-memory`` for good, with no default (as
    ``hil demo`` does); one note each on what the OS allowed. ``hil run`` and ``hil serve`` use
    :func:`realtime_choice` and :func:`hil.loop.realtime.realtime_thread` instead."""
    if args.rt_priority is not None and not 0 <= args.rt_priority <= 99:
        raise UsageError("--rt-priority must be 0..99 (0: normal priority)")
    notes = []
    if args.rt_priority:
        notes.append(set_rt_priority(args.rt_priority))
    if args.lock_memory:
        notes.append(lock_memory())
    return notes


def _run(args: argparse.Namespace) -> int:
    plan = plan_from_args(args)
    choice = realtime_choice(args, plan.realtime)
    bus = open_controller_bus(plan.rig)
    try:
        with realtime_thread(choice) as taken:
            if taken.line:
                print(f"hil run: {taken.line}", file=sys.stderr, flush=True)
            result, _ = run_plan(plan, bus)
    except DriveError as error:
        print(f"hil run: cannot start: {error}", file=sys.stderr)
        return 1
    finally:
        bus.shutdown()
    result["realtime_notes"] = ([taken.line] if taken.line else []) + result["realtime_notes"]
    return report(result, args.json, "hil run")


def report(result: dict[str, Any], as_json: bool, prog: str) -> int:
    """Print a run's result (table or JSON); exit status 1 after a safe stop, else 0."""
    if as_json:
        print(json.dumps(result))
    else:
        print(format_run(result))
    if result["stop_reason"]:
        print(f"{prog}: safe stop: {result['stop_reason']}", file=sys.stderr)
        return 1
    return 0


def format_run(result: dict[str, Any]) -> str:
    """The result table of a run, then its loop, bus and sensor lines."""
    lines = []
    if result["cycles"]:
        lines.append(format_table([result], "operational" if result["max_error_m"] is not None else "joint"))
    lines.append(
        f"loop: {result['timing']}, {result['cycles']} cycles, wall {result['wall_s']:.2f} s; "
        f"lateness p50/p99/max {_us(result, 'lateness')} µs; compute {_us(result, 'compute')} µs; "
        f"SYNC→last command {_us(result, 'latency')} µs; deadline misses {result['deadline_misses']} "
        f"({100 * result['deadline_miss_fraction']:.2f} %)"
    )
    rejected = {kind: n for kind, n in result["rejected_frames"].items() if n}
    lines.append(
        f"bus: {result['can']}; encoder misses {result['encoder_misses']}; rejected frames "
        f"{rejected or 'none'}; sensors: {'ideal' if result['ideal_sensors'] else 'rig'} "
        f"({', '.join(f'{c:.0f}' for c in result['counts_per_rad'])} counts/rad, {result['velocity_estimator']}"
        f"{'' if not result['velocity_cutoff_hz'] else ', low-pass %g Hz' % result['velocity_cutoff_hz']}); "
        f"RSS {result['rss_mb_start']:.0f} → {result['rss_mb_end']:.0f} MB"
    )
    emulator = result.get("emulator")
    if emulator:
        faults = ", ".join(f"node {f['node']} {f['fault']} at {f['plant_time_s']:.3f} s" for f in emulator["faults"])
        rejected_total = sum(sum(d["rejected_frames"].values()) for d in emulator["drives"])
        rss = (
            f"; RSS {emulator['rss_mb_start']:.0f} → {emulator['rss_mb_end']:.0f} MB"
            if "rss_mb_end" in emulator
            else ""
        )
        lines.append(
            f"emulator: {emulator['syncs']} SYNCs, plant time {emulator['plant_time_s']:.3f} s, drives "
            f"{'/'.join(d['state'] for d in emulator['drives'])} at the end, faults {faults or 'none'}, "
            f"rejected frames {rejected_total + sum(emulator['bus_rejected_frames'].values())}{rss}"
        )
    lines.extend(f"note: {note}" for note in result["realtime_notes"])
    return "\n".join(lines)


def _us(result: dict[str, Any], name: str) -> str:
    values = [result[f"{name}_us_{p}"] for p in ("p50", "p99", "max")]
    return "/".join("—" if v is None else f"{v:.0f}" if v >= 10 else f"{v:.1f}" for v in values)
