"""``hil emulate``: the plant-emulator process. The rig's drives and the arm as nodes on a CAN
bus, speaking the drive protocol, until SIGINT or SIGTERM; then a summary (a table on stderr,
or one JSON object on stdout with ``--json``).

Once the bus is open and the drives' first periodic frames (hil-drive's STATUS, CiA 402's boot-up
and heartbeats, ODrive's heartbeats) are out it prints one line to stderr that
starts with ``hil emulate: ready`` (``hil demo`` and the tests wait for it). SIGHUP stops it
as SIGTERM does; started with ``HIL_PARENT_PID`` in its environment (as ``hil demo`` starts
it), so does that parent's end, even a SIGKILL (:mod:`hil.host.parent_watch`).

``--fault KIND:key=value,…`` (repeatable) and ``--faults FILE`` (a scenario file of
``[[fault]]`` tables) schedule faults on plant time (:mod:`plant_emulator.faults`): they are
validated before the bus is opened, and the summary says when each fired and ended.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
from typing import Any

from drivers.rig import load_rig
from drivers.transport import BusOpenError, open_bus, parse_can_spec
from hil.cli.common import (
    ArgumentParser,
    UsageError,
    add_bus_arguments,
    add_debug_flag,
    add_rig_argument,
    on_stop_signals,
    run,
)
from hil.host.machine import rss_mb
from hil.host.parent_watch import watch_parent
from hil.run.start import StartError, TrajectoryError, start_state
from hil.telemetry.keys import RigKeys
from hil.telemetry.zenoh_session import (
    CONNECT,
    ZenohSetupError,
    add_zenoh_arguments,
    close_session,
    config_from_args,
    open_session,
)
from hil.trajectories import load_trajectory
from hil_common.config import ConfigError
from hil_common.fault_spec import FaultSpec, FaultSpecError, load_fault_file, parse_fault
from hil_common.models.two_link import KinematicsError
from hil_common.robots import load_robot
from plant_emulator.faults import KINDS, EmulatorFaults

PROG = "hil emulate"

#: The first words of the line printed once the emulator serves the bus.
READY = f"{PROG}: ready"


def build_parser() -> argparse.ArgumentParser:
    """Arguments of ``hil emulate``."""
    parser = ArgumentParser(prog=PROG, description=__doc__)
    add_rig_argument(parser, required=True, help="rig name (scara, scara-cia402, scara-odrive, cicese, ...) or file")
    add_bus_arguments(parser, can_help="bus to serve (default: the rig's, e.g. socketcan:vcan0)", timing="plant")
    parser.add_argument("--start", help="on-trajectory | hanging | Q1,Q2 [rad], at rest (default: the robot's)")
    parser.add_argument(
        "--trajectory", help="trajectory whose start --start on-trajectory means (default: the robot's)"
    )
    parser.add_argument(
        "--ideal-sensors",
        action="store_true",
        help="2**28 counts per radian homed at the start pose, no noise, no latency, VELOCITY frames (the controller must say so too)",
    )
    parser.add_argument(
        "--fault",
        action="append",
        default=[],
        metavar="KIND[:KEY=VALUE,…]",
        help=f"inject a fault ({', '.join(KINDS)}), e.g. encoder-freeze:joint=1,at_s=2.0,duration_s=0.5; repeatable",
    )
    parser.add_argument(
        "--faults",
        action="append",
        default=[],
        metavar="FILE",
        help="a scenario file of [[fault]] tables (e.g. configs/faults/encoder-freeze.toml); repeatable, "
        "its faults come before those of --fault",
    )
    parser.add_argument("--json", action="store_true", help="print the summary as one JSON object on stdout")
    parser.add_argument(
        "--no-zenoh",
        action="store_true",
        help="no Zenoh session (by default it declares the liveliness token hil/<rig>/alive/emulator)",
    )
    add_zenoh_arguments(parser)
    add_debug_flag(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``hil emulate``; returns the exit status."""
    args = build_parser().parse_args(argv)
    return run(_emulate, args, PROG, (BusOpenError, StartError, TrajectoryError, KinematicsError, FaultSpecError))


def fault_schedule(args: argparse.Namespace, joints: int) -> EmulatorFaults:
    """The faults of ``--faults`` files, then of ``--fault``, validated for ``joints`` joints.

    Raises
    ------
    FaultSpecError, ConfigError
        For a spec or a file that cannot be used (names the fault or the file, and the key).
    """
    specs: list[FaultSpec] = []
    for path in args.faults:
        specs.extend(load_fault_file(path))
    specs.extend(parse_fault(text) for text in args.fault)
    return EmulatorFaults(specs, joints)


def _emulate(args: argparse.Namespace) -> int:
    from plant_emulator.emulator import Emulator  # imports python-can: slow on an emulated VM

    rig = load_rig(args.rig)
    faults = fault_schedule(args, len(rig.joints))
    robot = load_robot(rig.robot)
    trajectory = load_trajectory(args.trajectory or robot.trajectory)
    start = args.start or robot.start
    q0, dq0 = start_state(robot.arm, trajectory, start)
    if args.ideal_sensors:
        rig = rig.with_ideal_sensors(q0)  # homed at the start pose, as the controller does
    try:
        interface, channel = parse_can_spec(args.can or f"{rig.bus.interface}:{rig.bus.channel}")
    except ValueError as error:
        raise UsageError(str(error)) from None
    timing = args.timing or rig.timing

    stop = threading.Event()
    bus = open_bus(interface, channel, rig.bus.bitrate_bit_s)
    try:
        with on_stop_signals(lambda name: stop.set()):
            watch_parent(lambda reason: stop.set())  # with HIL_PARENT_PID: stop once that process is gone
            emulator = Emulator(rig, robot, bus, q0, dq0, timing=timing, faults=faults)
            emulator.poll(0.0)  # the first STATUS frames
            rss_start = rss_mb()
            liveliness = None if args.no_zenoh else _liveliness(args, rig.name)
            nodes = ", ".join(str(j.node_id) for j in rig.joints)
            print(
                f"{READY}: rig {rig.name}, drives {nodes} on {interface}:{channel}, {timing}, start {start} "
                f"q = ({q0[0]:.4f}, {q0[1]:.4f}) rad{_faults_note(faults)}; SIGINT or SIGTERM stops",
                file=sys.stderr,
                flush=True,
            )
            try:
                emulator.serve(stop.is_set)
            finally:
                if liveliness is not None:
                    close_session(liveliness[0])  # the token goes with the session
            summary = emulator.summary()
            summary.update(rss_mb_start=rss_start, rss_mb_end=rss_mb())
    finally:
        bus.shutdown()
    if args.json:
        print(json.dumps(summary), flush=True)
    else:
        print(format_summary(summary), file=sys.stderr, flush=True)
    return 0


def _faults_note(faults: EmulatorFaults) -> str:
    """``, 2 injected faults`` for the ready line; empty without faults."""
    return f", {len(faults)} injected fault{'s' if len(faults) != 1 else ''}" if len(faults) else ""


def _liveliness(args: argparse.Namespace, rig: str) -> tuple[Any, Any] | None:
    """A Zenoh session and the token ``hil/<rig>/alive/emulator`` it holds (keep both: a
    dropped token is withdrawn), so that monitors see this process die at once; None (and a
    warning) when Zenoh cannot be set up: the drives work without it."""
    try:
        config = config_from_args(args, CONNECT)
        session = open_session(config, "emulator liveliness")
    except (ZenohSetupError, ConfigError) as error:
        print(f"{PROG}: warning: no liveliness token: {error}", file=sys.stderr, flush=True)
        return None
    return session, session.liveliness().declare_token(RigKeys(rig).alive_token("emulator"))


#: How the bus line of the summary names the kinds of rejected frame every protocol counts; a
#: protocol's own kinds (``unsolicited``, ``foreign``, ...) appear under their names.
BUS_KIND_LABELS = {
    "unknown-id": "unknown ids",
    "error-frame": "error frames",
    "remote": "remote frames",
    "dlc": "bad length",
    "extended": "extended ids",
}


def format_summary(summary: dict[str, Any]) -> str:
    """The summary of :meth:`plant_emulator.emulator.Emulator.summary` as a plain-text table.

    Protocol-free: each protocol counts its own kinds of rejected frame (hil-drive a CRC,
    CiA 402 an unsolicited SDO reply, ODrive an unsupported command), so the columns are the
    kinds the drives' summaries name, in their order, and the bus line lists the bus's.
    """
    q = ", ".join(f"{v:.4f}" for v in summary["q_rad"])
    drives = summary["drives"]
    kinds = list(dict.fromkeys(kind for drive in drives for kind in drive["rejected_frames"]))
    rejected_title = f"rejected {'/'.join(kinds)}"
    width = max(len(rejected_title), 10) + 2
    lines = [
        f"{PROG}: rig {summary['rig']}, {summary['timing']}: {summary['syncs']} SYNCs, plant time "
        f"{summary['plant_time_s']:.3f} s, q = ({q}) rad; drive protocol {summary.get('protocol', 'hil-drive')}",
        f"{'joint':<10}{'node':>5}  {'state':<20}{'fault':<12}{rejected_title:>{width}}{'refused':>9}",
    ]
    for drive in drives:
        r = drive["rejected_frames"]
        rejected = "/".join(str(r.get(kind, 0)) for kind in kinds)
        lines.append(
            f"{drive['joint']:<10}{drive['node']:>5}  {drive['state']:<20}{drive['fault']:<12}{rejected:>{width}}"
            f"{drive['refused_commands']:>9}"
        )
    bus = [f"{BUS_KIND_LABELS.get(kind, kind)} {n}" for kind, n in summary["bus_rejected_frames"].items()]
    bus.append(f"send errors {summary['send_errors']}")
    lines.append(f"bus: {', '.join(bus)}")
    for fault in summary["faults"]:
        lines.append(
            f"fault: {fault['joint']} (node {fault['node']}) {fault['fault']} at plant time "
            f"{fault['plant_time_s']:.4f} s (monotonic {fault['monotonic_s']:.4f} s)"
        )
    if not summary["faults"]:
        lines.append("faults: none")
    for injected in summary.get("injected_faults", []):
        lines.append(f"injected: {_injected_line(injected)}")
    return "\n".join(lines)


def _injected_line(injected: dict[str, Any]) -> str:
    """One injected fault of the summary: what, where, when it fired and ended."""
    what = injected["kind"] + (f" {injected['counts']:+d} counts" if "counts" in injected else "")
    text = f"{what} on {injected['joint_name']} (node {injected['node']}) at_s {injected['at_s']:g}"
    if injected["fired_plant_time_s"] is None:
        return text + ": not reached"
    text += f": fired at plant time {injected['fired_plant_time_s']:.4f} s"
    if injected["ended_plant_time_s"] is not None:
        text += f", ended at {injected['ended_plant_time_s']:.4f} s"
    if "lost_frames" in injected:
        text += f", {injected['lost_frames']} frames lost"
    return text
