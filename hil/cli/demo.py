"""``hil demo``: the plant emulator and the controller for a robot/controller pair, ending with
the result table. Default: the SCARA rig, ``pd-fm-lowcost``, the paper's 20-s task, lockstep.

Where vcan0 exists they run as two processes over it (``hil emulate`` and this one, as on a
bench); where it does not, both nodes run in this process over python-can's virtual bus, and
the demo says so.
"""

from __future__ import annotations

import argparse
import json
import select
import signal
import subprocess
import sys
import time
from typing import Any

from drivers.client import DriveError
from drivers.transport import CREATE_VCAN0, socketcan_available
from hil.cli.common import run
from hil.cli.run import RUN_INPUT_ERRORS, add_run_arguments, checked_can_spec, plan_from_args, realtime_setup, report
from hil.loop.session import RunPlan, open_controller_bus, run_in_process, run_plan

#: How long to wait for the emulator process's ready line [s] (python-can imports slowly on a
#: slow host or VM).
EMULATOR_READY_S = 120.0


def build_parser() -> argparse.ArgumentParser:
    """Arguments of ``hil demo``."""
    parser = argparse.ArgumentParser(prog="hil demo", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_run_arguments(parser)
    parser.add_argument("--in-process", action="store_true", help="one process over python-can's virtual bus even if vcan0 exists")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``hil demo``; returns the exit status."""
    args = build_parser().parse_args(argv)
    return run(_demo, args, "hil demo", RUN_INPUT_ERRORS)


def _demo(args: argparse.Namespace) -> int:
    channel = checked_can_spec(args.can)[1] if args.can else "vcan0"
    if args.can is None:
        args.can = f"socketcan:{channel}"
    two_processes = not args.in_process and args.can.startswith("socketcan:") and socketcan_available(channel)
    plan = plan_from_args(args)
    notes = realtime_setup(args)  # the controller's process (in-process: both nodes')
    try:
        if two_processes:
            print(f"hil demo: emulator and controller as two processes over {args.can}", file=sys.stderr)
            result, emulator = _two_processes(plan, args)
        else:
            why = "--in-process" if args.in_process else f"no {channel} on this host ({CREATE_VCAN0} would create one)"
            print(f"hil demo: {why}: emulator and controller run in this process over python-can's virtual bus",
                  file=sys.stderr)
            result, _, emulator = run_in_process(plan)
    except DriveError as error:
        print(f"hil demo: cannot start: {error}", file=sys.stderr)
        return 1
    result["emulator"] = emulator
    result["realtime_notes"] = notes + result["realtime_notes"]
    return report(result, args.json, "hil demo")


def emulator_command(plan: RunPlan, can_spec: str, trajectory: str | None = None) -> list[str]:
    """The ``python -m plant_emulator`` command line that emulates ``plan``'s rig, starting
    where ``trajectory`` (default: the robot's) starts."""
    command = [sys.executable, "-m", "plant_emulator", "--rig", str(plan.rig.path), "--can", can_spec, "--json"]
    command += ["--realtime" if plan.realtime else "--lockstep", "--start", plan.start]
    command += ["--trajectory", trajectory] if trajectory else []
    if plan.ideal_sensors:
        command.append("--ideal-sensors")
    return command


def _two_processes(plan: RunPlan, args: argparse.Namespace) -> tuple[dict[str, Any], dict[str, Any]]:
    emulator = subprocess.Popen(emulator_command(plan, args.can, args.trajectory), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        wait_ready(emulator, EMULATOR_READY_S)
        bus = open_controller_bus(plan.rig)
        try:
            result, _ = run_plan(plan, bus)
        finally:
            bus.shutdown()
    finally:
        emulator.send_signal(signal.SIGTERM)
        try:
            out, _ = emulator.communicate(timeout=30)
        except subprocess.TimeoutExpired:  # it did not stop: kill it, report without its summary
            emulator.kill()
            out, _ = emulator.communicate()
    try:
        summary = json.loads(out.strip().splitlines()[-1]) if out.strip() else {}
    except json.JSONDecodeError:
        summary = {}
    return result, summary


def wait_ready(process: subprocess.Popen[str], timeout_s: float) -> None:
    """Wait for ``hil emulate``'s ready line on the process's stderr.

    Raises
    ------
    DriveError
        When the process exits first or stays silent for ``timeout_s`` [s].
    """
    assert process.stderr is not None
    deadline = time.monotonic() + timeout_s
    while (remaining := deadline - time.monotonic()) > 0:
        if not select.select([process.stderr], [], [], remaining)[0]:
            break
        line = process.stderr.readline()
        if line.startswith("hil emulate: ready"):
            return
        if not line and process.poll() is not None:
            raise DriveError(f"the emulator exited with status {process.returncode} before it was ready")
    raise DriveError(f"the emulator was not ready within {timeout_s:g} s")
