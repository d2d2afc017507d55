"""``hil demo``: the whole bench on one machine. It starts the plant emulator, the controller
service and the recorder, runs one trajectory, and ends by printing the report of the
recording (the paper's table, loop timing) and the paths of the MCAP file and the plots.
Default: the SCARA rig, ``pd-fm-lowcost``, the paper's 20-s task, lockstep.

- Emulator: where vcan0 exists, ``hil emulate`` runs as its own process over it, as on a
  bench; where it does not, emulator and controller share this process over python-can's
  virtual bus, and the demo says so.
- Controller: the same service as ``hil serve`` (Zenoh telemetry on ``hil/<rig>/**``),
  listening on a free loopback port (or ``--zenoh-endpoint``); the demo starts its one run
  itself and disables the drives at its end.
- Recorder: ``hil record`` as its own process, subscribed before the run starts, stopping
  after the run's end; lockstep telemetry is lossless, so the recording has every cycle.

``--no-record`` leaves the recorder and the report out (the result table only).
"""

from __future__ import annotations

import argparse
import datetime
import json
import select
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import can

from drivers.client import DriveError
from drivers.transport import CREATE_VCAN0, socketcan_available
from hil.cli.common import UsageError, run
from hil.cli.run import RUN_INPUT_ERRORS, add_run_arguments, checked_can_spec, plan_from_args, realtime_setup, report
from hil.loop.controller_loop import LoopRequest
from hil.loop.session import RunPlan, cohosted_bus, open_controller_bus
from hil.service.controller_service import ControllerService
from hil.service.endpoint import ServiceEndpoint
from hil.telemetry.keys import RigKeys
from hil.telemetry.zenoh_session import (
    LISTEN, ZenohSetupError, close_session, default_config, load_config, open_session,
)

#: How long to wait for a child process's ready line [s] (imports are slow on a slow host or VM).
READY_TIMEOUT_S = 120.0
EMULATOR_READY_S = READY_TIMEOUT_S
#: How long the recorder may take to write its last samples and close the file after the run [s].
RECORDER_CLOSE_S = 120.0


def build_parser() -> argparse.ArgumentParser:
    """Arguments of ``hil demo``."""
    parser = argparse.ArgumentParser(prog="hil demo", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_run_arguments(parser)
    parser.add_argument("--in-process", action="store_true", help="one process over python-can's virtual bus even if vcan0 exists")
    parser.add_argument("--out", metavar="DIR", help="where the recording and plots go (default: runs/<rig>-<controller>-<time>)")
    parser.add_argument("--no-record", action="store_true", help="no recorder, no report: the result table only")
    group = parser.add_argument_group("zenoh")
    group.add_argument("--zenoh-endpoint", metavar="ENDPOINT", help="the controller listens here (default: a free loopback port)")
    group.add_argument("--zenoh-config", metavar="FILE", help="Zenoh's own JSON5 config instead (the recorder gets it too)")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``hil demo``; returns the exit status."""
    args = build_parser().parse_args(argv)
    return run(_demo, args, "hil demo", RUN_INPUT_ERRORS + (ZenohSetupError,))


def _demo(args: argparse.Namespace) -> int:
    channel = checked_can_spec(args.can)[1] if args.can else "vcan0"
    if args.can is None:
        args.can = f"socketcan:{channel}"
    two_processes = not args.in_process and args.can.startswith("socketcan:") and socketcan_available(channel)
    plan = plan_from_args(args)
    # one run, then the drives off: the demo ends (hil serve's default is to hold)
    plan = replace(plan, rig=replace(plan.rig, service=replace(plan.rig.service, end_of_run="disable")))
    notes = realtime_setup(args)  # the controller's process (in-process: both nodes')
    endpoint = args.zenoh_endpoint or f"tcp/127.0.0.1:{_free_port()}"
    zenoh_config = load_config(args.zenoh_config) if args.zenoh_config else default_config(endpoint, LISTEN)
    out_dir = Path(args.out) if args.out else _default_out(plan)
    if two_processes:
        print(f"hil demo: emulator and controller as two processes over {args.can}", file=sys.stderr)
    else:
        why = "--in-process" if args.in_process else f"no {channel} on this host ({CREATE_VCAN0} would create one)"
        print(f"hil demo: {why}: emulator and controller run in this process over python-can's virtual bus",
              file=sys.stderr)
    session = open_session(zenoh_config, "hil demo")
    children: list[subprocess.Popen[str]] = []
    try:
        recording = None
        if not args.no_record:
            try:
                out_dir.mkdir(parents=True, exist_ok=True)
            except OSError as error:
                raise UsageError(f"cannot write the recording to {out_dir}: {error.strerror} (give --out DIR)") from None
            recording = out_dir / "run.mcap"
            recorder = _start(_recorder_command(plan, recording, endpoint, args.zenoh_config), "hil record: ready", children)
            _wait_alive(session, RigKeys(plan.rig.name).alive_token("recorder"), READY_TIMEOUT_S)
        try:
            if two_processes:
                emulator = _start(emulator_command(plan, args.can, args.trajectory), "hil emulate: ready", children)
                result = _run(plan, open_controller_bus(plan.rig), session)
                emulator_summary = _stop_emulator(emulator)
            else:
                rig, bus, emulator_bus = cohosted_bus(plan.rig, plan.robot, plan.trajectory, plan.start)
                try:
                    result = _run(replace(plan, rig=rig), bus, session)
                    emulator_summary = bus.emulator.summary()
                finally:
                    emulator_bus.shutdown()
        except DriveError as error:
            print(f"hil demo: cannot start: {error}", file=sys.stderr)
            return 1
        result["emulator"] = emulator_summary
        result["realtime_notes"] = notes + result["realtime_notes"]
        if recording is not None:
            _wait_exit(recorder, RECORDER_CLOSE_S, "hil record")
            result["recording"] = str(recording)
            result["report_dir"] = str(out_dir)
    finally:
        for child in children:
            if child.poll() is None:
                child.send_signal(signal.SIGTERM)
                try:
                    child.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    child.kill()
        close_session(session)
    status = report(result, args.json, "hil demo")
    if recording is not None and not args.json:
        from hil.cli.report import main as report_main

        print()
        report_main([str(recording), "--out", str(out_dir)])
        print(f"recording: {recording}\nplots: {out_dir}")
    return status


def _run(plan: RunPlan, bus: can.BusABC, session: Any) -> dict[str, Any]:
    """One run of the controller service on ``bus``; its result (``hil run --json``'s keys)."""
    try:
        service = ControllerService(plan.rig, bus, plan.controller, plan.trajectory,
                                    ideal_sensors=plan.ideal_sensors, start=plan.start)
        endpoint = ServiceEndpoint(service, session)
        endpoint.start()
        try:
            request = LoopRequest("start", payload=(plan.controller, plan.trajectory, {}))
            service.run_once(request)
            if not request.ok:
                raise DriveError(request.message.removeprefix("cannot start: "))
        finally:
            endpoint.close()
    finally:
        bus.shutdown()
    if not service.results:
        raise DriveError(f"the run left no result ({service.stop_reason})")
    result = dict(service.results[-1])
    result.pop("run", None)
    return result


def emulator_command(plan: RunPlan, can_spec: str, trajectory: str | None = None) -> list[str]:
    """The ``python -m plant_emulator`` command line that emulates ``plan``'s rig, starting
    where ``trajectory`` (default: the robot's) starts."""
    command = [sys.executable, "-m", "plant_emulator", "--rig", str(plan.rig.path), "--can", can_spec, "--json"]
    command += ["--realtime" if plan.realtime else "--lockstep", "--start", plan.start]
    command += ["--trajectory", trajectory] if trajectory else []
    if plan.ideal_sensors:
        command.append("--ideal-sensors")
    return command


def _recorder_command(plan: RunPlan, path: Path, endpoint: str, zenoh_config: str | None) -> list[str]:
    command = [sys.executable, "-m", "hil", "record", str(path), "--rig", plan.rig.name, "--until-run-end"]
    command += ["--zenoh-config", zenoh_config] if zenoh_config else ["--zenoh-endpoint", endpoint]
    return command


def _start(command: list[str], ready: str, children: list[subprocess.Popen[str]]) -> subprocess.Popen[str]:
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    children.append(process)
    wait_ready(process, READY_TIMEOUT_S, ready)
    return process


def _stop_emulator(emulator: subprocess.Popen[str]) -> dict[str, Any]:
    emulator.send_signal(signal.SIGTERM)
    try:
        out, _ = emulator.communicate(timeout=30)
    except subprocess.TimeoutExpired:  # it did not stop: kill it, report without its summary
        emulator.kill()
        out, _ = emulator.communicate()
    try:
        return dict(json.loads(out.strip().splitlines()[-1])) if out.strip() else {}
    except json.JSONDecodeError:
        return {}


def _wait_exit(process: subprocess.Popen[str], timeout_s: float, name: str) -> None:
    try:
        process.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        process.send_signal(signal.SIGTERM)
        process.wait(timeout=30)
    if process.returncode != 0:
        err = process.stderr.read() if process.stderr else ""
        print(f"hil demo: {name} exited with status {process.returncode}: {err.strip().splitlines()[-1:] or ''}",
              file=sys.stderr)


def _wait_alive(session: Any, token: str, timeout_s: float) -> None:
    """Wait until ``token`` is visible from ``session``: the recorder declares it after its
    subscriber, so from then on nothing it should record is missed."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if any(r.ok is not None for r in session.liveliness().get(token, timeout=1.0)):
            return
        time.sleep(0.05)
    raise DriveError(f"the recorder's liveliness token {token} did not appear within {timeout_s:g} s")


def wait_ready(process: subprocess.Popen[str], timeout_s: float, ready: str = "hil emulate: ready") -> None:
    """Wait for a child's ready line on its stderr.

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
        if line.startswith(ready):
            return
        if not line and process.poll() is not None:
            raise DriveError(f"{ready.split(':')[0]} exited with status {process.returncode} before it was ready")
    raise DriveError(f"{ready.split(':')[0]} was not ready within {timeout_s:g} s")


def _free_port() -> int:
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def _default_out(plan: RunPlan) -> Path:
    stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    return Path("runs") / f"{plan.rig.name}-{plan.controller.name}-{stamp}"

