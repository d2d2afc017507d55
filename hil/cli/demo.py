"""``hil demo``: the whole bench on one machine. It starts the plant emulator, the controller
service and the recorder, runs one trajectory, and ends by printing the report of the
recording (the paper's table, loop timing) and the paths of the MCAP file and the plots.
Default: the SCARA rig, ``pd-fm-lowcost``, the paper's 20-s task, lockstep.

- Emulator: where vcan0 exists, ``hil emulate`` runs as its own process over it, as on a
  bench; where it does not, emulator and controller share this process over python-can's
  virtual bus, and the demo says so. An explicit ``--can socketcan:CHANNEL`` is used or
  refused (exit 2), never replaced by the in-process bus.
- Controller: the same service as ``hil serve`` (Zenoh telemetry on ``hil/<rig>/**``),
  listening on a free loopback port (or ``--zenoh-endpoint``); the demo starts its one run
  itself and disables the drives at its end.
- Recorder: ``hil record`` as its own process, subscribed before the run starts, stopping
  after the run's end; lockstep telemetry is lossless, so the recording has every cycle.

``--no-record`` leaves the recorder and the report out (the result table only).

Run directory: ``runs/<rig>-<controller>-<time>``, made with ``os.mkdir`` so that it is this
demo's alone: when another demo took the name (the same second, another process), ``-2``,
``-3``, … is appended. ``--out DIR`` must be missing or empty unless ``--overwrite``.

SIGINT, SIGTERM and SIGHUP end the run the same way: the recorder and the emulator stop,
the recording is closed (it reads back), ``hil demo: interrupted``, exit status 130. The
children also end by themselves when the demo is killed outright (:mod:`hil.host.parent_watch`).
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import select
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import can

from drivers.interface import DriveError
from drivers.transport import CREATE_VCAN0, socketcan_available
from hil.cli.common import (
    ArgumentParser,
    UsageError,
    input_file,
    on_stop_signals,
    output_directory,
    run,
    zenoh_endpoint,
)
from hil.cli.run import RUN_INPUT_ERRORS, add_run_arguments, checked_can_spec, plan_from_args, realtime_setup, report
from hil.host.parent_watch import child_env
from hil.host.ports import free_tcp_port
from hil.loop.requests import StartRequest
from hil.loop.session import RunPlan, cohosted_bus, open_controller_bus
from hil.service.controller_service import ControllerService
from hil.service.endpoint import ServiceEndpoint
from hil.telemetry.keys import RigKeys
from hil.telemetry.zenoh_session import (
    LISTEN,
    ZenohSetupError,
    close_session,
    default_config,
    load_config,
    open_session,
)

#: How long to wait for a child process's ready line [s] (imports are slow on a slow host or VM).
READY_TIMEOUT_S = 120.0
EMULATOR_READY_S = READY_TIMEOUT_S
#: How long the recorder may take to write its last samples and close the file after the run [s].
RECORDER_CLOSE_S = 120.0
#: Where the run directories go without ``--out``.
RUNS_DIR = Path("runs")
#: Suffixes tried after a taken run-directory name (``-2`` … ``-999``).
MAX_SUFFIX = 999


def build_parser() -> argparse.ArgumentParser:
    """Arguments of ``hil demo``."""
    parser = ArgumentParser(prog="hil demo", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_run_arguments(parser)
    parser.add_argument(
        "--in-process", action="store_true", help="one process over python-can's virtual bus even if vcan0 exists"
    )
    parser.add_argument(
        "--out",
        metavar="DIR",
        type=output_directory,
        help="where the recording and plots go, a new or empty directory "
        "(default: a new runs/<rig>-<controller>-<time>[-N])",
    )
    parser.add_argument(
        "--overwrite", action="store_true", help="--out may hold an earlier run: its recording and plots are replaced"
    )
    parser.add_argument("--no-record", action="store_true", help="no recorder, no report: the result table only")
    group = parser.add_argument_group("zenoh")
    group.add_argument(
        "--zenoh-endpoint",
        metavar="ENDPOINT",
        type=zenoh_endpoint,
        help="the controller listens here, PROTOCOL/HOST:PORT (default: a free loopback port)",
    )
    group.add_argument(
        "--zenoh-config",
        metavar="FILE",
        type=input_file,
        help="Zenoh's own JSON5 config instead (the recorder gets it too)",
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``hil demo``; returns the exit status."""
    args = build_parser().parse_args(argv)
    return run(_demo, args, "hil demo", RUN_INPUT_ERRORS + (ZenohSetupError,))


def _demo(args: argparse.Namespace) -> int:
    can_spec, two_processes = demo_bus(args.can, args.in_process)
    args.can = can_spec
    out_dir = RUNS_DIR  # the parent of a new run directory, unless --out
    if args.out is not None and not args.no_record:
        out_dir = check_out_dir(Path(args.out), args.overwrite)
    plan = plan_from_args(args)
    # one run, then the drives off: the demo ends (hil serve's default is to hold)
    plan = replace(plan, rig=replace(plan.rig, service=replace(plan.rig.service, end_of_run="disable")))
    notes = realtime_setup(args)  # the controller's process (in-process: both nodes')
    endpoint = args.zenoh_endpoint or f"tcp/127.0.0.1:{free_tcp_port()}"
    zenoh_config = load_config(args.zenoh_config) if args.zenoh_config else default_config(endpoint, LISTEN)
    if two_processes:
        print(f"hil demo: emulator and controller as two processes over {args.can}", file=sys.stderr)
    else:
        why = "--in-process" if args.in_process else f"no vcan0 on this host ({CREATE_VCAN0} would create one)"
        print(
            f"hil demo: {why}: emulator and controller run in this process over python-can's virtual bus",
            file=sys.stderr,
        )
    recording: Path | None = None
    made = False  # whether this demo made out_dir (removed again if the run left it empty)
    try:
        with on_stop_signals(_interrupt):  # SIGTERM and SIGHUP end the demo as Ctrl-C does
            if not args.no_record:
                if args.out is None:
                    out_dir = claim_run_dir(out_dir, f"{plan.rig.name}-{plan.controller.name}-{_stamp()}")
                    made = True
                else:
                    made = _make_out_dir(out_dir)
                recording = out_dir / "run.mcap"
            try:
                result = _demo_run(args, plan, notes, endpoint, zenoh_config, recording, two_processes)
            except DriveError as error:
                print(f"hil demo: cannot start: {error}", file=sys.stderr)
                return 1
            if recording is not None:
                result["recording"] = str(recording)
                result["report_dir"] = str(out_dir)
            status = report(result, args.json, "hil demo")
            if recording is not None and not args.json:
                from hil.cli.report import main as report_main

                print()
                report_main([str(recording), "--out", str(out_dir)])
                print(f"recording: {recording}\nplots: {out_dir}")
            return status
    except KeyboardInterrupt:
        if recording is not None and recording.exists():
            print(f"hil demo: the recording up to the interruption: {recording}", file=sys.stderr)
        raise
    finally:
        if made:
            _remove_if_empty(out_dir)


def _demo_run(
    args: argparse.Namespace,
    plan: RunPlan,
    notes: list[str],
    endpoint: str,
    zenoh_config: Any,
    recording: Path | None,
    two_processes: bool,
) -> dict[str, Any]:
    """The recorder (unless ``recording`` is None), the emulator and one run; the run's result."""
    session = open_session(zenoh_config, "hil demo")
    children: list[subprocess.Popen[str]] = []
    try:
        if recording is not None:
            command = _recorder_command(plan, recording, endpoint, args.zenoh_config, args.overwrite)
            recorder = _start(command, "hil record: ready", children)
            _wait_alive(session, RigKeys(plan.rig.name).alive_token("recorder"), READY_TIMEOUT_S)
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
        result["emulator"] = emulator_summary
        result["realtime_notes"] = notes + result["realtime_notes"]
        if recording is not None:
            _wait_exit(recorder, RECORDER_CLOSE_S, "hil record")
        return result
    finally:
        for child in children:  # a run that failed or was interrupted: each child stops as on SIGTERM
            if child.poll() is None:
                child.send_signal(signal.SIGTERM)
                try:
                    child.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    child.kill()
                    child.wait()
        close_session(session)


def _remove_if_empty(path: Path) -> None:
    """Remove the run directory this demo made if the run left nothing in it."""
    try:
        path.rmdir()  # fails when it holds anything
    except OSError:
        pass


def _interrupt(signal_name: str) -> None:
    """SIGTERM and SIGHUP as SIGINT: a KeyboardInterrupt in the main thread, whose way out
    stops the children, closes the recording and the session."""
    raise KeyboardInterrupt(signal_name)


def demo_bus(can: str | None, in_process: bool) -> tuple[str, bool]:
    """The CAN spec the demo's run is planned on, and whether the emulator is a process of
    its own over it.

    Without ``--can``: vcan0 where it exists (and not ``--in-process``), else this process
    over python-can's virtual bus. An explicit ``--can`` is used or refused: a socketcan
    channel of this host, never the in-process bus in its place.

    Raises
    ------
    UsageError
        For an explicit ``--can`` that is malformed, not socketcan, not on this host, or given
        with ``--in-process``; one line naming it.
    """
    if can is None:
        return "socketcan:vcan0", not in_process and socketcan_available("vcan0")
    interface, channel = checked_can_spec(can)
    if in_process:
        raise UsageError(
            f"--can {can} with --in-process: the in-process demo runs over python-can's virtual bus; give one of them"
        )
    if interface == "virtual":
        raise UsageError(
            f"--can {can}: python-can's virtual bus does not reach the emulator's process; "
            "leave --can out to run both in this process"
        )
    if interface != "socketcan":
        raise UsageError(
            f"--can {can}: hil demo puts its emulator on a socketcan channel (e.g. socketcan:vcan0); "
            "for real drives use hil run"
        )
    if not socketcan_available(channel):
        raise UsageError(
            f"--can {can}: no CAN interface {channel} on this host (make one: modprobe vcan; "
            f"ip link add dev {channel} type vcan; ip link set up {channel}); "
            "or leave --can out to run in this process"
        )
    return can, True


def check_out_dir(path: Path, overwrite: bool) -> Path:
    """``--out DIR`` checked before any work: a missing directory (made later), an empty one
    or, with ``overwrite``, any directory.

    Raises
    ------
    UsageError
        When it is not a directory, or holds files and ``overwrite`` is false.
    """
    if not path.exists():
        return path
    if not path.is_dir():
        raise UsageError(f"--out {path} exists and is not a directory")
    if not overwrite and any(path.iterdir()):
        raise UsageError(
            f"--out {path} is not empty (give --overwrite to replace its recording and plots, "
            "or leave --out out for a new run directory)"
        )
    return path


def _make_out_dir(path: Path) -> bool:
    """Make ``--out DIR`` (and its parents) unless it exists; whether this call made it. One
    that another demo made meanwhile is used: its recording then refuses to be shared."""
    try:
        path.mkdir(parents=True)
    except FileExistsError:
        return False
    except OSError as error:
        raise UsageError(f"cannot write the recording to {path}: {error.strerror} (give --out DIR)") from None
    return True


def claim_run_dir(parent: Path, name: str, max_suffix: int = MAX_SUFFIX) -> Path:
    """A new directory ``parent/name``, or ``parent/name-2``, ``-3``, … when the name is taken.

    ``os.mkdir`` makes the directory or fails, atomically, so two demos (the same second,
    two processes) never share one.

    Raises
    ------
    UsageError
        When ``parent`` cannot be written or every suffix up to ``max_suffix`` is taken.
    """
    try:
        parent.mkdir(parents=True, exist_ok=True)
        for suffix in range(1, max_suffix + 1):
            path = parent / (name if suffix == 1 else f"{name}-{suffix}")
            try:
                os.mkdir(path)
            except FileExistsError:
                continue
            return path
    except OSError as error:
        raise UsageError(f"cannot make a run directory in {parent}: {error.strerror} (give --out DIR)") from None
    raise UsageError(f"{parent / name} and its suffixes up to -{max_suffix} are taken (give --out DIR)")


def _run(plan: RunPlan, bus: can.BusABC, session: Any) -> dict[str, Any]:
    """One run of the controller service on ``bus``; its result (``hil run --json``'s keys)."""
    try:
        service = ControllerService(
            plan.rig, bus, plan.controller, plan.trajectory, ideal_sensors=plan.ideal_sensors, start=plan.start
        )
        endpoint = ServiceEndpoint(service, session)
        endpoint.start()
        try:
            request = StartRequest(plan.controller, plan.trajectory)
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


def _recorder_command(
    plan: RunPlan, path: Path, endpoint: str, zenoh_config: str | None, overwrite: bool = False
) -> list[str]:
    command = [sys.executable, "-m", "hil", "record", str(path), "--rig", plan.rig.name, "--until-run-end"]
    command += ["--overwrite"] if overwrite else []
    command += ["--zenoh-config", zenoh_config] if zenoh_config else ["--zenoh-endpoint", endpoint]
    return command


def _start(command: list[str], ready: str, children: list[subprocess.Popen[str]]) -> subprocess.Popen[str]:
    """``command`` started as a child that ends with this process (:func:`child_env`), once it
    printed ``ready``; a child that refused its input (exit 2) is this demo's bad input."""
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=child_env())
    children.append(process)
    try:
        wait_ready(process, READY_TIMEOUT_S, ready)
    except ChildExited as error:
        if error.status == 2 and error.said:  # its input refused, e.g. the recording exists (another demo's)
            name = ready.split(":")[0]
            raise UsageError(f"{name} refused: {error.said.removeprefix(f'{name}: error: ')}") from None
        raise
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
        print(
            f"hil demo: {name} exited with status {process.returncode}: {err.strip().splitlines()[-1:] or ''}",
            file=sys.stderr,
        )


def _wait_alive(session: Any, token: str, timeout_s: float) -> None:
    """Wait until ``token`` is visible from ``session``: the recorder declares it after its
    subscriber, so from then on nothing it should record is missed."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if any(r.ok is not None for r in session.liveliness().get(token, timeout=1.0)):
            return
        time.sleep(0.05)
    raise DriveError(f"the recorder's liveliness token {token} did not appear within {timeout_s:g} s")


class ChildExited(DriveError):
    """A child process exited before it was ready.

    Attributes
    ----------
    status
        Its exit status.
    said
        The last line it printed on stderr ('' if none).
    """

    def __init__(self, name: str, status: int, said: str) -> None:
        super().__init__(f"{name} exited with status {status} before it was ready" + (f": {said}" if said else ""))
        self.status, self.said = status, said


def wait_ready(process: subprocess.Popen[str], timeout_s: float, ready: str = "hil emulate: ready") -> None:
    """Wait for a child's ready line on its stderr.

    Raises
    ------
    ChildExited
        When the process exits first.
    DriveError
        When it stays silent for ``timeout_s`` [s].
    """
    assert process.stderr is not None
    deadline = time.monotonic() + timeout_s
    said = ""
    while (remaining := deadline - time.monotonic()) > 0:
        if not select.select([process.stderr], [], [], remaining)[0]:
            break
        line = process.stderr.readline()
        if line.startswith(ready):
            return
        said = line.strip() or said
        if not line:  # end of its stderr: it is exiting
            try:
                process.wait(timeout=min(remaining, 10.0))
            except subprocess.TimeoutExpired:
                break
            raise ChildExited(ready.split(":")[0], process.returncode, said)
    raise DriveError(f"{ready.split(':')[0]} was not ready within {timeout_s:g} s")


def _stamp() -> str:
    """The local time to the second, as in a run directory's name."""
    return datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
