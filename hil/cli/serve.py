"""``hil serve``: the controller as a long-lived service. It starts idle with the drives
disabled, runs a trajectory on ``start`` (``hil cmd start``), returns to idle at its end or
on ``stop`` (holding the last point or disabling, per the rig's ``[service] end_of_run``),
and waits for the next command, until SIGINT or SIGTERM. Telemetry and commands are on Zenoh
under ``hil/<rig>/`` (docs/zenoh.md).

Once the bus and the Zenoh session are open it prints one line to stderr that starts with
``hil serve: ready``. Exit status: 0 after a signal, 2 for bad input, 1 when it cannot run.
"""

from __future__ import annotations

import argparse
import sys
import threading

import can

from drivers.rig import Rig
from hil.cli.common import (
    ArgumentParser,
    UsageError,
    add_bus_arguments,
    add_debug_flag,
    add_rig_argument,
    duration,
    on_stop_signals,
    realtime_flag,
    run,
)
from hil.cli.run import RUN_INPUT_ERRORS, checked_can_spec, realtime_choice
from hil.loop.realtime import realtime_thread
from hil.loop.session import open_controller_bus, resolve_rig
from hil.service.commands import MAX_DURATION_S
from hil.service.controller_service import ControllerService
from hil.service.endpoint import ServiceEndpoint
from hil.telemetry.messages import EventKind
from hil.telemetry.zenoh_session import (
    LISTEN,
    ZenohSetupError,
    add_zenoh_arguments,
    close_session,
    config_from_args,
    open_session,
)

PROG = "hil serve"
READY = f"{PROG}: ready"


def build_parser() -> argparse.ArgumentParser:
    """Arguments of ``hil serve``."""
    parser = ArgumentParser(prog=PROG, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_rig_argument(parser)
    parser.add_argument("--controller", help="the first run's controller (default: the rig's)")
    parser.add_argument("--trajectory", help="the first run's trajectory (default: the robot's paper task)")
    parser.add_argument(
        "--duration",
        type=duration(),
        metavar="S",
        help=f"run length [s], in (0, {MAX_DURATION_S:g}] (default: the trajectory's)",
    )
    add_bus_arguments(parser, timing="controller")
    parser.add_argument("--ideal-sensors", action="store_true", help="as hil run (the emulator must say so too)")
    parser.add_argument(
        "--in-process",
        action="store_true",
        help="host the plant emulator in this process over python-can's virtual bus (no CAN needed)",
    )
    parser.add_argument("--start", action="store_true", help="start the first run at once, as `hil cmd start` would")
    parser.add_argument(
        "--state-encoding",
        choices=("binary", "json"),
        default="binary",
        help="state samples in the documented binary layout (default) or as JSON",
    )
    parser.add_argument(
        "--rt-priority",
        type=int,
        metavar="N",
        help="SCHED_FIFO priority of the loop's thread, 1..99, or 0 for normal priority (default: 50 "
        "in realtime where the process may)",
    )
    parser.add_argument(
        "--lock-memory",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="mlockall the process (default: with a SCHED_FIFO priority)",
    )
    add_zenoh_arguments(parser)
    add_debug_flag(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``hil serve``; returns the exit status."""
    args = build_parser().parse_args(argv)
    return run(_serve, args, PROG, RUN_INPUT_ERRORS + (ZenohSetupError,))


def _serve(args: argparse.Namespace) -> int:
    if args.can is not None:
        checked_can_spec(args.can)
    rig = resolve_rig(args.rig, args.can, realtime_flag(args))
    if args.duration is not None and args.duration < rig.period_s:
        raise UsageError(
            f"--duration {args.duration:g} s is shorter than rig {rig.name}'s control period ({rig.period_s:g} s)"
        )
    if args.ideal_sensors:
        from hil.run.start import start_state
        from hil.trajectories import load_trajectory
        from hil_common.robots import load_robot

        robot = load_robot(rig.robot)
        q0, _ = start_state(robot.arm, load_trajectory(args.trajectory or robot.trajectory), robot.start)
        rig = rig.with_ideal_sensors(q0)
    choice = realtime_choice(args, rig.timing == "realtime")
    shutdown = threading.Event()
    # The main thread runs the loop: it takes the priority, and every thread started from here
    # on (Zenoh's, the publisher, the command threads) begins at normal priority.
    with on_stop_signals(lambda name: shutdown.set()), realtime_thread(choice) as taken:
        if taken.line:
            print(f"{PROG}: {taken.line}", file=sys.stderr, flush=True)
        service = _serve_until(args, rig, [taken.line] if taken.line else [], shutdown, taken.priority)
    for result in service.results:
        print(
            f"{PROG}: run {result['run']}: {result['controller']} on {result['trajectory']}, {result['cycles']} cycles"
            + (f", stopped: {result['stop_reason']}" if result["stop_reason"] else ""),
            file=sys.stderr,
        )
    return 0


def _start_first_run(service: ControllerService) -> None:
    """``--start``: the first run, as ``hil cmd start`` would; a refusal is said on stderr (the
    service keeps serving, idle)."""
    reply = service.handle("start", b"")
    if not reply.get("ok"):
        print(f"{PROG}: --start refused: {reply.get('reason')}", file=sys.stderr, flush=True)


def _serve_until(
    args: argparse.Namespace, rig: Rig, notes: list[str], shutdown: threading.Event, priority: int = 0
) -> ControllerService:
    """Open the bus and the session and serve until ``shutdown`` (the loop at SCHED_FIFO
    ``priority``, and the estop's thread too; 0: normal); returns the service."""
    emulator_bus: can.BusABC | None = None
    bus: can.BusABC
    if args.in_process:
        from hil.loop.session import cohosted_bus
        from hil.trajectories import load_trajectory
        from hil_common.robots import load_robot

        robot = load_robot(rig.robot)
        trajectory = load_trajectory(args.trajectory or robot.trajectory, args.duration)
        rig, bus, emulator_bus = cohosted_bus(rig, robot, trajectory, robot.start)
    else:
        bus = open_controller_bus(rig)
    try:
        service = ControllerService(
            rig, bus, args.controller, args.trajectory, args.duration, ideal_sensors=args.ideal_sensors
        )
        session = open_session(config_from_args(args, LISTEN), f"rig {rig.name}")
        try:
            endpoint = ServiceEndpoint(
                service, session, json_state=args.state_encoding == "json", estop_priority=priority
            )
            endpoint.start()
            for note in notes:
                endpoint.publisher.event(EventKind.MODE, note)
            print(
                f"{READY} rig {rig.name} on {rig.bus.interface}:{rig.bus.channel}, "
                f"zenoh {args.zenoh_config or args.zenoh_endpoint}, mode idle",
                file=sys.stderr,
                flush=True,
            )
            if args.start:
                threading.Thread(target=_start_first_run, args=(service,), daemon=True).start()
            try:
                service.serve(shutdown)
            finally:
                endpoint.close()
        finally:
            close_session(session)
    finally:
        bus.shutdown()
        if emulator_bus is not None:
            emulator_bus.shutdown()
    return service
