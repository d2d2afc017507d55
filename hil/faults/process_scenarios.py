"""Fault scenarios that kill, freeze or cut off a process: the controller (SIGKILL, SIGSTOP),
the Zenoh router the service depends on, the recorder.

The controller scenarios need a CAN channel that two processes share (SocketCAN: vcan0 on a
bench; this project's CI runs them in its VM, ``tests/test_vcan_faults.py``): the controller
(``hil run``) and the emulator (``hil emulate``) are separate processes there, on the rig's
protocol. A listener on the same channel counts the loop's sample frames and a woken
controller's commands by their roles (:mod:`drivers.frame_roles`); the drives are judged by the
emulator's own ``--json`` summary (its faults, stamped on the system-wide monotonic clock, and
each drive's ``in_fault``/``enabled``/``torque_nm``), so nothing here decodes a protocol. They
run in lockstep, where the drives' watchdog runs on the wall clock against
``lockstep_wall_watchdog_s`` (a stalled VM is not a dead controller); the realtime bound,
``watchdog_s`` + one period, is scenario 2's.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from drivers.frame_roles import FrameRoles, frame_roles
from drivers.rig import Rig, load_rig
from hil.faults.scenarios import Observation, _clean_run_outcome, cycles_of, fault_cycle, scenario_rig
from hil.faults.stand import ScenarioStand
from hil.host.parent_watch import child_env
from hil.host.ports import free_tcp_port
from hil.loop.outcome import StopKind
from hil.recording.reader import RecordingError, read_recording
from hil.supervisor import Mode

#: Length of scenario 17's runs [s] (4000 cycles at 1 kHz, 1600 at 400 Hz).
ZENOH_RUN_S = 4.0
#: The recorder scenario's run [s]: long enough to be killed in the middle of it.
RECORDED_S = 20.0
#: How long a process may take to come up (a VM under software emulation is slow) [s].
PROCESS_READY_S = 300.0


def _progress(started: float, what: str) -> None:
    """One line on stderr with the seconds since ``started`` (a VM's log shows where time went)."""
    print(f"hil faults: {time.monotonic() - started:7.1f} s  {what}", file=sys.stderr, flush=True)


def _popen(*args: str) -> subprocess.Popen[str]:
    # child_env: an emulator or recorder started here ends by itself if this process is killed
    return subprocess.Popen(
        [sys.executable, "-m", "hil", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=child_env()
    )


def _wait_line(process: subprocess.Popen[str], prefix: str, timeout_s: float) -> None:
    """Read the process's stderr until a line starts with ``prefix``."""
    deadline = time.monotonic() + timeout_s
    assert process.stderr is not None
    while time.monotonic() < deadline:
        line = process.stderr.readline()
        if line.startswith(prefix):
            return
        if not line and process.poll() is not None:
            raise RuntimeError(f"{prefix.split(':')[0]} exited with {process.returncode} before it was ready")
    raise TimeoutError(f"no {prefix!r} line within {timeout_s:g} s")


def _ended_how(process: subprocess.Popen[str]) -> str:
    """', hil run exited with N: <its last line>' for a process that ended, else ''."""
    if process.poll() is None:
        return ""
    _, stderr = process.communicate(timeout=30)
    last = (stderr or "").strip().splitlines()[-1:] or ["nothing on stderr"]
    return f", hil run exited with {process.returncode}: {last[0]}"


def _end(process: subprocess.Popen[str]) -> None:
    if process.poll() is None:
        process.kill()
    process.communicate(timeout=30)


# -- 1 and 3: the controller process killed or frozen ----------------------------------------

#: After SIGCONT, how long the woken controller is watched for resuming [s].
RESUME_WATCH_S = 2.0
#: Samples the loop must have been answered before the controller is silenced (mid-move).
SAMPLES_BEFORE = 50


def watchdog_limit_s(rig: Rig) -> float:
    """The drives' watchdog in a two-process lockstep run [s]: on the wall clock against
    ``lockstep_wall_watchdog_s`` (never shorter than ``watchdog_s``), as the emulator arms it."""
    return max(rig.watchdog_s, rig.emulator.lockstep_wall_watchdog_s)


def emulator_summary(stdout: str) -> dict[str, Any]:
    """The summary ``hil emulate --json`` printed at exit: its last line that is a JSON object.

    Raises
    ------
    ValueError
        When there is none.
    """
    for line in reversed(stdout.splitlines()):
        line = line.strip()
        if line.startswith("{"):
            try:
                summary = json.loads(line)
            except json.JSONDecodeError:
                continue
            if isinstance(summary, dict) and "drives" in summary and "faults" in summary:
                return summary
    raise ValueError(f"hil emulate printed no JSON summary ({len(stdout)} characters on stdout)")


def judge_silenced(
    obs: Observation, summary: dict[str, Any], rig: Rig, silenced_s: float, how: str, slack_s: float
) -> None:
    """Check from the emulator's own summary that every drive of ``rig`` faulted on its own
    watchdog once the controller was silenced at ``silenced_s`` (``time.monotonic()``; the
    summary's ``monotonic_s`` is the same system-wide clock), within the watchdog limit + one
    period + ``slack_s``, with zero torque, and that no fault came before nor a second one after
    (a fault cleared and entered again is a controller that resumed).

    The words are the emulator's and the same on every protocol: ``faults`` entries (``node``,
    ``watchdog``, ``monotonic_s``), per drive ``in_fault``, ``enabled``, ``torque_nm``.
    """
    nodes = [joint.node_id for joint in rig.joints]
    faults = [fault for fault in summary["faults"] if fault["node"] in nodes]
    before = [fault for fault in faults if fault["monotonic_s"] < silenced_s]
    obs.check("no drive faulted before the controller was silenced", not before)
    after = [fault for fault in faults if fault["monotonic_s"] >= silenced_s]
    first = {fault["node"]: fault for fault in reversed(after)}  # each node's first fault after
    obs.check(f"every drive faulted ({len(first)} of {len(nodes)})", sorted(first) == sorted(nodes))
    obs.check("each on its own watchdog", bool(first) and all(fault["watchdog"] for fault in first.values()))
    obs.check("once (no fault cleared and entered again)", len(after) == len(first))
    drives = {drive["node"]: drive for drive in summary["drives"]}
    # in fault, or disabled by the controller's own stop: either way not enabled, no torque
    obs.check(
        "at the end no drive enabled, zero torque",
        all(node in drives and not drives[node]["enabled"] and drives[node]["torque_nm"] == 0.0 for node in nodes),
    )
    limit_s = watchdog_limit_s(rig)
    tripped = max((fault["monotonic_s"] - silenced_s for fault in first.values()), default=float("nan"))
    obs.check(
        f"within the watchdog limit ({limit_s:g} s) + one period + {slack_s:g} s of slack",
        tripped <= limit_s + rig.period_s + slack_s,
    )
    names = sorted({str(fault["fault"]) for fault in first.values()})
    obs.time_to_safe_ms = tripped * 1e3
    obs.time_to_safe = f"{tripped * 1e3:.0f} ms wall after {how} (limit {limit_s * 1e3:g} ms + one period)"
    obs.observed = (
        f"{len(first)} drives in fault ({', '.join(names) or 'none'}; watchdog: "
        f"{all(f['watchdog'] for f in first.values()) if first else False}), "
        f"zero torque, {tripped:.3f} s after {how}"
    )
    obs.details["emulator_faults"] = summary["faults"]


def _controller_silenced(rig_name: str, can_spec: str, how: signal.Signals) -> Observation:
    """Run ``hil run`` against ``hil emulate`` on ``can_spec`` with ``rig_name``; once the loop
    runs, send ``how`` to the controller, and judge the drives from the emulator's summary.

    The faults layer knows no protocol here: the loop's progress is counted in the rig's
    ``sample`` frames and a woken controller's in its ``command`` frames
    (:class:`drivers.frame_roles.FrameRoles`); the drives' state is the emulator's word.
    """
    import can

    obs = Observation()
    interface, _, channel = can_spec.partition(":")
    rig = load_rig(rig_name)
    roles = frame_roles(rig)
    nodes = [joint.node_id for joint in rig.joints]
    # the limit, one period, and what a VM under software emulation adds to both processes
    slack_s = 10.0 if os.environ.get("HIL_IN_VM") else 0.5
    bound_s = watchdog_limit_s(rig) + rig.period_s + slack_s
    began = time.monotonic()
    emulator = _popen("emulate", "--rig", rig_name, "--can", can_spec, "--lockstep", "--no-zenoh", "--json")
    listener = can.Bus(interface=interface, channel=channel)
    controller = None
    summary: dict[str, Any] | None = None
    try:
        _wait_line(emulator, "hil emulate: ready", PROCESS_READY_S)
        _progress(began, f"emulator ready ({rig.name}, {rig.drive.protocol})")
        controller = _popen("run", "--rig", rig_name, "--can", can_spec, "--lockstep", "--duration", "60")
        answered = _samples_answered(listener, roles, nodes, controller)
        if not obs.check(
            f"the controller's loop ran ({answered} sample frames{_ended_how(controller)})", answered >= SAMPLES_BEFORE
        ):
            return obs
        _progress(began, f"controller running: {how.name}")
        os.kill(controller.pid, how)
        silenced = time.monotonic()
        # the emulator is the judge; give its watchdogs their bound (early when both reported)
        _await_reports(
            listener,
            roles,
            nodes,
            silenced + watchdog_limit_s(rig) + rig.period_s,
            silenced + bound_s,
            max(0.2, 0.3 * slack_s),
        )  # a VM may run the emulator seconds behind
        if how == signal.SIGSTOP:  # a frozen controller that wakes up must not drive on
            os.kill(controller.pid, signal.SIGCONT)
            woke, torque = _commands_after_waking(listener, roles, nodes)
            # the command the frozen cycle had computed may still go out, one per drive; a loop
            # that drove on would send one per drive and cycle
            obs.check(
                f"after SIGCONT the loop does not drive on ({torque} of {woke} commands with current)",
                torque <= len(nodes),
            )
            _progress(began, f"after SIGCONT: {woke} commands, {torque} with current")
    finally:
        if controller is not None:
            if how == signal.SIGSTOP and controller.poll() is None:
                os.kill(controller.pid, signal.SIGCONT)
            _end(controller)
        listener.shutdown()
        summary = _emulator_ended(emulator, obs)
        _progress(began, "processes ended")
    if summary is not None:
        judge_silenced(obs, summary, rig, silenced, how.name, slack_s)
    return obs


def _samples_answered(listener: Any, roles: FrameRoles, nodes: list[int], controller: subprocess.Popen[str]) -> int:
    """Count the drives' ``sample`` frames on ``listener`` until :data:`SAMPLES_BEFORE` (the
    loop is running: mid-move), the controller ended, or :data:`PROCESS_READY_S` passed."""
    samples = frozenset().union(*(roles.ids("sample", node) or frozenset() for node in nodes))
    sample_remote = roles.role_remote("sample")
    answered, deadline = 0, time.monotonic() + PROCESS_READY_S
    while answered < SAMPLES_BEFORE and time.monotonic() < deadline and controller.poll() is None:
        msg = listener.recv(1.0)
        answered += (
            msg is not None
            and msg.arbitration_id in samples
            and (sample_remote is None or msg.is_remote_frame == sample_remote)
        )
    return answered


def _commands_after_waking(listener: Any, roles: FrameRoles, nodes: list[int]) -> tuple[int, int]:
    """The ``command`` frames a woken controller sends in :data:`RESUME_WATCH_S`: how many, and
    how many of them ask for a current."""
    commands = frozenset().union(*(roles.ids("command", node) or frozenset() for node in nodes))
    woke, torque = 0, 0
    end = time.monotonic() + RESUME_WATCH_S
    while time.monotonic() < end:
        msg = listener.recv(0.1)
        if msg is not None and msg.arbitration_id in commands:
            decoded = roles.decode_command(msg)
            woke += 1
            torque += decoded is not None and decoded[1] != 0.0
    return woke, torque


def _emulator_ended(emulator: subprocess.Popen[str], obs: Observation) -> dict[str, Any] | None:
    """End ``hil emulate`` (SIGTERM: it prints its summary) and read the summary; None, and a
    failed check saying why, when it printed none."""
    emulator.terminate()
    stdout, _ = emulator.communicate(timeout=60)
    try:
        return emulator_summary(stdout)
    except ValueError as error:
        obs.check(str(error), False)
        return None


def _await_reports(
    listener: Any, roles: FrameRoles, nodes: list[int], due_s: float, latest_s: float, margin_s: float
) -> None:
    """Wait until ``due_s`` and then until every node sent a ``status`` frame (with the
    protocol's ``fault_report_s`` and ``margin_s`` on top), at the latest until ``latest_s``
    (monotonic). Only a shorter wait: the emulator's summary is the judge."""
    statuses = {node: roles.ids("status", node) or frozenset() for node in nodes}
    waiting = set(nodes)
    report_by: float | None = None
    while time.monotonic() < latest_s:
        now = time.monotonic()
        if report_by is not None and now >= report_by:
            return
        msg = listener.recv(0.05)
        if msg is None or time.monotonic() < due_s:
            continue
        waiting -= {node for node, ids in statuses.items() if msg.arbitration_id in ids}
        if not waiting and report_by is None:
            report_by = time.monotonic() + roles.fault_report_s + margin_s


def controller_killed(rig: str, can_spec: str) -> Observation:
    """1: the controller process is SIGKILLed mid-move."""
    return _controller_silenced(rig, can_spec, signal.SIGKILL)


def controller_frozen(rig: str, can_spec: str) -> Observation:
    """3: the controller process is frozen with SIGSTOP mid-move."""
    return _controller_silenced(rig, can_spec, signal.SIGSTOP)


# -- 17: the Zenoh router lost ----------------------------------------------------------------


def zenoh_link_lost(rig: str) -> Observation:
    """17: the router every session goes through is SIGKILLed mid-run; per the rig's
    ``zenoh_loss`` the run goes on (``continue``) or stops into the hold (``stop``)."""
    obs = Observation()
    lines = []
    for policy in ("continue", "stop"):
        base = scenario_rig(rig)
        stand_rig = replace(base, service=replace(base.service, zenoh_loss=policy))
        endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
        router = _popen("router", "--listen", endpoint)
        try:
            _wait_line(router, "hil router: ready", 30.0)
            with ScenarioStand(stand_rig, duration_s=ZENOH_RUN_S, router=endpoint, record=False) as stand:
                stand.start_run()
                publisher = stand.service.publisher
                assert publisher is not None
                kill_at = fault_cycle(rig)
                stand.wait(f"cycle {kill_at}", lambda: (publisher.last_cycle or 0) >= kill_at)  # noqa: B023 (called in this iteration)
                router.kill()
                killed = time.monotonic()
                if policy == "continue":
                    lines.append(_went_on(stand, obs, rig))
                else:
                    lines.append(_held(stand, obs, killed))
        finally:
            _end(router)
    obs.observed = "; ".join(lines)
    return obs


def _went_on(stand: ScenarioStand, obs: Observation, rig: str) -> str:
    """17 under ``zenoh_loss = "continue"``: every cycle ran, none blocked by the lost link."""
    _clean_run_outcome(stand, obs)
    result = stand.service.last_result or {}
    cycles = result.get("cycles")
    obs.check(f"continue: all {cycles} cycles ran", cycles == cycles_of(rig, ZENOH_RUN_S))
    busy_ms = float(result.get("busy_us_max") or 0.0) / 1e3
    bound_ms = stand.rig.loop.lockstep_deadline_s * 1e3 + 10.0
    obs.check(
        f"continue: nothing blocked the loop (longest cycle {busy_ms:.1f} ms < {bound_ms:g} ms)",
        busy_ms < bound_ms,
    )
    return f"continue: {cycles} cycles, longest {busy_ms:.1f} ms"


def _held(stand: ScenarioStand, obs: Observation, killed: float) -> str:
    """17 under ``zenoh_loss = "stop"``: the run stopped into the hold, ``killed`` (monotonic
    [s]) being when the router died."""
    stand.wait("the hold after the loss", lambda: stand.service.holding, 10.0)
    held = time.monotonic() - killed
    obs.check(
        "stop: the run stopped into the hold (drives still under control)",
        stand.service.holding and stand.service.mode == Mode.IDLE,
    )
    stop = stand.service.last_outcome.stop_kind if stand.service.last_outcome else None
    obs.check("stop: by the loss's stop request", stop == StopKind.STOPPED)
    obs.time_to_safe_ms = held * 1e3
    obs.time_to_safe = f"stop: holding {held * 1e3:.0f} ms after the router died"
    return f"stop: holding {held * 1e3:.0f} ms after the router died"


# -- 18: the recorder killed ------------------------------------------------------------------


def recorder_killed(rig: str) -> Observation:
    """18: ``hil record`` is SIGKILLed mid-run: its file reads back up to its last complete
    chunk, and the controller never noticed."""
    obs = Observation()
    workdir = Path(tempfile.mkdtemp(prefix="hil-faults-"))
    path = workdir / "killed.mcap"
    with ScenarioStand(scenario_rig(rig), duration_s=RECORDED_S, record=False, workdir=workdir) as stand:
        recorder = _popen("record", "--rig", stand.rig.name, "--zenoh-endpoint", stand.endpoint_address, str(path))
        try:
            _wait_line(recorder, "hil record: ready", 60.0)
            time.sleep(0.3)
            stand.start_run()
            publisher = stand.service.publisher
            assert publisher is not None
            started = time.monotonic()
            # mid-run, with at least one chunk on disk (the recorder ends a chunk every second)
            stand.wait(
                "1.5 s of the run", lambda: time.monotonic() - started >= 1.5 and (publisher.last_cycle or 0) > 0, 30.0
            )
            recorder.kill()
            killed_at = publisher.last_cycle or 0
            _clean_run_outcome(stand, obs)
            result = stand.service.last_result or {}
            cycles_run = round(RECORDED_S / stand.rig.period_s)
            obs.check(f"killed mid-run (cycle {killed_at} of {cycles_run})", killed_at < cycles_run)
            obs.check(f"the run completed all {result.get('cycles')} cycles", result.get("cycles") == cycles_run)
            obs.check(f"no telemetry dropped ({publisher.dropped})", publisher.dropped == 0)
            try:
                recording = read_recording(path)
                samples = sum(len(run.state["cycle"]) for run in recording.runs if run.state is not None)
                obs.check(f"the killed file reads back ({samples} state samples)", samples > 0)
                cycles = [c for run in recording.runs if run.state is not None for c in run.state["cycle"]]
                contiguous = bool(cycles) and all(b == a + 1 for a, b in zip(cycles, cycles[1:]))
                obs.check("its samples are contiguous up to where it was killed", contiguous)
                obs.observed = (
                    f"file {path.stat().st_size} B read back: {samples} state samples up to cycle "
                    f"{max(cycles) if cycles else None}, contiguous; the run went on to "
                    f"{result.get('cycles')} cycles, {publisher.dropped} dropped"
                )
            except RecordingError as error:
                obs.check(f"the killed file reads back ({error})", False)
        finally:
            _end(recorder)
    return obs
