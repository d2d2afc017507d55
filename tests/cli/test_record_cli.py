"""``hil record`` as its own process against a 1 kHz stream this test publishes on a real Zenoh
hub: one state sample per cycle, continuous; SIGTERM/SIGINT/SIGHUP close the file properly;
SIGKILL leaves a file readable up to its last complete chunk; bad input is one line with exit
2; an existing file is refused unless ``--overwrite``, and never written by two recorders; a
recorder whose parent (``HIL_PARENT_PID``) is gone stops and closes its file."""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import zenoh
from mcap.reader import make_reader

from drivers.transport import CREATE_VCAN0, socketcan_available
from hil.cli import main as hil_main
from hil.cli.record import main
from hil.recording.reader import read_recording
from hil.recording.synthetic import stats_message, status_message, synthetic_sample
from hil.telemetry import messages, state
from hil.telemetry.keys import RigKeys

RIG = "rigcli"
KEYS = RigKeys(RIG)


def start_recorder(path: Path, endpoint: str, *extra: str, env: dict[str, str] | None = None) -> subprocess.Popen[str]:
    """``python -m hil record`` waiting until it says it is ready."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "hil", "record", str(path), "--rig", RIG, "--zenoh-endpoint", endpoint, *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    assert proc.stderr is not None
    ready, _, _ = select.select([proc.stderr], [], [], 15.0)
    line = proc.stderr.readline() if ready else ""
    if line.strip() != "hil record: ready":
        proc.kill()
        raise AssertionError(f"recorder not ready: {line!r} {proc.communicate()}")
    return proc


def publisher(session: zenoh.Session) -> zenoh.Publisher:
    """The state publisher, once the recorder's subscription has reached the hub."""
    pub = session.declare_publisher(
        KEYS.state, encoding=zenoh.Encoding(state.BINARY_ENCODING), congestion_control=zenoh.CongestionControl.BLOCK
    )
    deadline = time.monotonic() + 5.0
    while not pub.matching_status.matching:
        assert time.monotonic() < deadline, "the recorder's subscriber never matched"
        time.sleep(0.005)
    return pub


def publish_1khz(
    session: zenoh.Session, pub: zenoh.Publisher, cycles: range, run: int = 1, phase: int = state.PHASE_TRAJECTORY
) -> None:
    """State samples paced at 1 kHz, status and stats every 500 cycles."""
    start = time.perf_counter()
    for i, k in enumerate(cycles):
        due = start + i * 0.001
        while time.perf_counter() < due:
            pass
        pub.put(synthetic_sample(run, k, 0.001, time.monotonic_ns(), phase))
        if k % 500 == 0:
            session.put(KEYS.status, status_message(RIG, run, k, time.monotonic_ns()))
            session.put(KEYS.stats, stats_message(500, time.monotonic_ns()))


def alive_tokens(session: zenoh.Session, wanted: list[str], timeout_s: float = 3.0) -> list[str]:
    """The rig's liveliness tokens, asked until they are ``wanted`` or the time is up
    (a token's declaration travels on its own, after the subscriber's)."""
    deadline = time.monotonic() + timeout_s
    while True:
        tokens = sorted(
            str(r.ok.key_expr) for r in session.liveliness().get(KEYS.alive_token("*"), timeout=1.0) if r.ok
        )
        if tokens == wanted or time.monotonic() > deadline:
            return tokens
        time.sleep(0.02)


def event(session: zenoh.Session, kind: str, **data: object) -> None:
    session.put(
        KEYS.events,
        messages.dumps(messages.event(kind, kind, time.monotonic_ns(), **data)),
        encoding=zenoh.Encoding(messages.JSON_ENCODING),
    )


def test_records_a_1khz_run_until_its_end_one_sample_per_cycle(tmp_path, zenoh_endpoint, hub_session):
    hub: zenoh.Session = hub_session  # type: ignore[assignment]
    answer = {
        "rig": {"name": RIG, "period_s": 0.001},
        "robot": "scara",
        "controller": "pd",
        "gains": {"kp": [900.0, 900.0]},
        "trajectory": "synthetic",
    }
    queryable = hub.declare_queryable(KEYS.config, lambda q: q.reply(KEYS.config, json.dumps(answer)))
    path = tmp_path / "run.mcap"
    n = 2000
    try:
        recorder = start_recorder(path, zenoh_endpoint, "--until-run-end", "--json")
        pub = publisher(hub)
        event(
            hub,
            "run-start",
            run=1,
            robot="scara",
            controller="pd",
            space="operational",
            trajectory="synthetic",
            period_s=0.001,
            timing="realtime",
            gains={"kp": [900.0, 900.0]},
            rig=RIG,
        )
        publish_1khz(hub, pub, range(n))
        event(hub, "run-end", run=1, result={"cycles": n})
        publish_1khz(
            hub, pub, range(n, n + 100), phase=state.PHASE_HOLD
        )  # the hold phase goes on; the grace period keeps some of it
        out, err = recorder.communicate(timeout=20)
    finally:
        queryable.undeclare()
    assert recorder.returncode == 0, err
    summary = json.loads(out)
    assert summary["stopped_by"] == "run-end" and summary["config"] == "present"
    assert summary["state_gaps"] == 0 and summary["state_missing"] == 0
    assert summary["state_samples"] >= n and summary["runs"][0]["run_end"] is True
    assert err.strip().splitlines()[-1].startswith(f"hil record: wrote {path}: ")
    recording = read_recording(path)
    assert recording.closed
    (run,) = recording.runs
    cycles = run.state["cycle"].tolist()
    assert cycles == list(range(len(cycles))) and len(cycles) == summary["state_samples"]
    assert run.complete and run.expected_trajectory_samples == n and len(run.state.trajectory) == n
    assert (
        recording.metadata["gains"] == {"kp": [900.0, 900.0]} and recording.metadata["controller"]["robot"] == "scara"
    )
    assert "--until-run-end" in recording.metadata["recording"]["command"]
    assert recording.message_counts[KEYS.status] >= 4 and recording.message_counts[KEYS.stats] >= 4
    assert recording.missing == []


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT, signal.SIGHUP])
def test_a_signal_closes_the_file_properly_and_the_token_goes(tmp_path, zenoh_endpoint, hub_session, sig):
    hub: zenoh.Session = hub_session  # type: ignore[assignment]
    path = tmp_path / "sig.mcap"
    recorder = start_recorder(path, zenoh_endpoint)
    try:
        pub = publisher(hub)
        assert alive_tokens(hub, wanted=[KEYS.alive_token("recorder")]) == [KEYS.alive_token("recorder")]
        publish_1khz(hub, pub, range(500))
        time.sleep(0.2)
        recorder.send_signal(sig)
        _, err = recorder.communicate(timeout=15)
    finally:
        if recorder.poll() is None:
            recorder.kill()
    assert recorder.returncode == 0, err
    assert f"stopped by {signal.Signals(sig).name}" in err
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        assert reader.get_summary() is not None  # summary and footer written
        assert sum(1 for _ in reader.iter_messages(topics=[KEYS.state])) == 500
    recording = read_recording(path)
    assert recording.closed and recording.state["cycle"].tolist() == list(range(500))
    assert recording.metadata["recording-end"]["stopped_by"] == signal.Signals(sig).name
    assert alive_tokens(hub, wanted=[]) == [], "the recorder's token outlived it"


def test_a_killed_recorder_leaves_a_file_readable_up_to_its_last_chunk(tmp_path, zenoh_endpoint, hub_session):
    hub: zenoh.Session = hub_session  # type: ignore[assignment]
    path = tmp_path / "killed.mcap"
    recorder = start_recorder(path, zenoh_endpoint)
    try:
        pub = publisher(hub)
        publish_1khz(hub, pub, range(2500))
    finally:
        recorder.send_signal(signal.SIGKILL)
        recorder.communicate(timeout=10)
    assert recorder.returncode == -signal.SIGKILL
    recording = read_recording(path)
    assert recording.truncated and not recording.closed
    n = len(recording.state)
    assert 1000 < n <= 2500  # at most about a second lost (a chunk, or the last flush interval)
    assert recording.state["cycle"].tolist() == list(range(n))
    assert any("not closed properly" in m for m in recording.missing)
    assert "no 'recording-end' metadata: the recorder did not finish" in recording.missing
    from hil.cli.report import main as report_main

    assert report_main([str(path)]) == 0  # a partial report, not an error


def test_duration_stops_the_recorder_by_itself(tmp_path, zenoh_endpoint, hub_session):
    path = tmp_path / "d.mcap"
    begun = time.monotonic()
    recorder = start_recorder(path, zenoh_endpoint, "--duration", "0.5", "--json")
    out, err = recorder.communicate(timeout=15)
    assert recorder.returncode == 0, err
    assert time.monotonic() - begun < 10
    summary = json.loads(out)
    assert summary["stopped_by"] == "duration" and summary["state_samples"] == 0
    assert summary["config"].startswith("absent: no answer on hil/rigcli/config")
    assert read_recording(path).closed


def _one_line(capsys: pytest.CaptureFixture[str]) -> str:
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.splitlines()
    assert len(lines) == 1, captured.err
    assert "Traceback" not in lines[0] and lines[0].startswith("hil record: error: ")
    return lines[0]


@pytest.mark.parametrize(
    ("args", "named"),
    [
        (["--can", "nosuchiface:x"], "'nosuchiface'"),
        (["--can", "novalue"], "INTERFACE:CHANNEL"),
        (["--duration", "0"], "--duration"),
        (["--rig", "a/b"], "rig name"),
        (["--zenoh-endpoint", "localhost"], "--zenoh-endpoint"),
        (["--zenoh-config", "/nonexistent/z.json5"], "no such Zenoh config file"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, args, named):
    assert hil_main(["record", str(tmp_path / "x.mcap"), *args]) == 2  # some refused by argparse: SystemExit
    assert named in _one_line(capsys)
    assert not (tmp_path / "x.mcap").exists()


@pytest.mark.skipif(socketcan_available("vcan0"), reason="this host has vcan0")
def test_a_missing_socketcan_channel_is_one_line_with_the_commands_that_create_it(tmp_path, capsys):
    assert main([str(tmp_path / "x.mcap"), "--can", "socketcan:vcan0"]) == 2
    assert CREATE_VCAN0 in _one_line(capsys)


def test_an_output_that_cannot_be_created_is_one_line_and_exit_2(tmp_path, capsys, zenoh_endpoint, hub_session):
    assert hil_main(["record", str(tmp_path / "nodir" / "x.mcap"), "--zenoh-endpoint", zenoh_endpoint]) == 2
    line = _one_line(capsys)
    assert "nodir' of " in line and "does not exist" in line


def test_an_existing_output_is_refused_before_any_work_and_left_as_it_was(tmp_path, capsys):
    path = tmp_path / "x.mcap"
    path.write_bytes(b"an earlier run")
    assert main([str(path), "--zenoh-endpoint", "tcp/127.0.0.1:1"]) == 2  # no session was tried: no hub there
    assert _one_line(capsys) == f"hil record: error: {path} exists (give --overwrite to replace it)"
    assert path.read_bytes() == b"an earlier run"
    assert hil_main(["record", str(tmp_path), "--zenoh-endpoint", "tcp/127.0.0.1:1"]) == 2
    assert "is a directory" in _one_line(capsys)


def test_overwrite_replaces_a_file_but_never_one_another_recorder_writes(tmp_path, capsys, zenoh_endpoint, hub_session):
    hub: zenoh.Session = hub_session  # type: ignore[assignment]
    path = tmp_path / "run.mcap"
    first = start_recorder(path, zenoh_endpoint)
    try:
        publish_1khz(hub, publisher(hub), range(300))
        assert main([str(path), "--rig", RIG, "--zenoh-endpoint", zenoh_endpoint]) == 2
        assert _one_line(capsys).endswith(f"{path} exists (give --overwrite to replace it)")
        assert main([str(path), "--rig", RIG, "--zenoh-endpoint", zenoh_endpoint, "--overwrite"]) == 2
        assert _one_line(capsys) == f"hil record: error: {path} is being written by another process: not replaced"
        time.sleep(0.2)
        first.send_signal(signal.SIGTERM)
        _, err = first.communicate(timeout=15)
    finally:
        if first.poll() is None:
            first.kill()
    assert first.returncode == 0, err
    assert read_recording(path).state["cycle"].tolist() == list(range(300))  # the refused ones left it whole
    second = start_recorder(path, zenoh_endpoint, "--overwrite", "--duration", "0.3")
    _, err = second.communicate(timeout=15)
    assert second.returncode == 0, err
    recording = read_recording(path)
    assert (
        recording.closed and len(recording.state) == 0 and "--overwrite" in recording.metadata["recording"]["command"]
    )


def test_a_recorder_whose_parent_is_gone_stops_and_closes_its_file(tmp_path, zenoh_endpoint, hub_session):
    """``HIL_PARENT_PID`` names a process that is not its parent (as when the parent died
    while the recorder was starting): it stops at once, by itself, with a closed file."""
    path = tmp_path / "orphan.mcap"
    recorder = start_recorder(
        path, zenoh_endpoint, "--json", env=dict(os.environ, HIL_PARENT_PID=str(os.getpid() + 10**6))
    )
    try:
        out, err = recorder.communicate(timeout=15)
    finally:
        if recorder.poll() is None:
            recorder.kill()
    assert recorder.returncode == 0, err
    assert json.loads(out)["stopped_by"] == "parent exited"
    assert read_recording(path).closed


def test_a_real_run_published_and_recorded_reports_the_controllers_figures(tmp_path, zenoh_endpoint, hub_session):
    """A SCARA loop run's samples and events go over Zenoh at 1 kHz through ``hil record``;
    the report of the file has the result's figures exactly."""
    from hil.loop.session import plan_run, resolve_rig, run_in_process
    from hil.recording.synthetic import run_end_event, run_samples, run_start_event
    from hil.report.build import build_report

    hub: zenoh.Session = hub_session  # type: ignore[assignment]
    plan = plan_run(resolve_rig("scara"), duration_s=1.0)
    result, outcome, _ = run_in_process(plan)
    result = json.loads(json.dumps(result))
    keys = RigKeys(plan.rig.name)
    path = tmp_path / "real.mcap"
    recorder = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "hil",
            "record",
            str(path),
            "--rig",
            plan.rig.name,
            "--zenoh-endpoint",
            zenoh_endpoint,
            "--until-run-end",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert recorder.stderr is not None
        ready, _, _ = select.select([recorder.stderr], [], [], 15.0)
        assert ready and recorder.stderr.readline().strip() == "hil record: ready"
        pub = hub.declare_publisher(
            keys.state, encoding=zenoh.Encoding(state.BINARY_ENCODING), congestion_control=zenoh.CongestionControl.BLOCK
        )
        deadline = time.monotonic() + 5.0
        while not pub.matching_status.matching:
            assert time.monotonic() < deadline
            time.sleep(0.005)
        json_encoding = zenoh.Encoding(messages.JSON_ENCODING)
        hub.put(keys.events, run_start_event(plan, 1, time.monotonic_ns()), encoding=json_encoding)
        start = time.perf_counter()
        for k, payload in enumerate(run_samples(plan, outcome, stamp0_ns=time.monotonic_ns(), hold_cycles=200)):
            while time.perf_counter() < start + k * 0.001:
                pass
            pub.put(payload)
            if k == len(outcome.run.time_s) - 1:
                hub.put(keys.events, run_end_event(result, 1, time.monotonic_ns()), encoding=json_encoding)
        _, err = recorder.communicate(timeout=20)
    finally:
        if recorder.poll() is None:
            recorder.kill()
    assert recorder.returncode == 0, err
    report = build_report([path])
    (run,) = report.runs
    assert run.complete and not run.differences, (run.missing, run.differences)
    assert run.result is not None
    for key in ("max_error_m", "rms_error_m", "var_error_m2"):
        assert run.result[key] == pytest.approx(result[key], rel=1e-12, abs=0)
    assert "rms_error_m" in run.equal and "deadline_misses" in run.equal
