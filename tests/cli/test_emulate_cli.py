"""``hil emulate`` / ``python -m plant_emulator`` as a user meets them."""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import threading
import time

import can
import pytest

from drivers.protocol import ControlCommand, DriveState, FunctionCode, NodeCodec, encode_sync
from drivers.rig import load_rig
from drivers.transport import CREATE_VCAN0
from hil.cli.emulate import READY, format_summary, main
from hil_common import CONFIG_DIR

#: python-can alone takes ~12 s to import in an emulated VM.
READY_TIMEOUT_S = 120.0


def _one_line_error(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "Traceback" not in err and err.startswith("hil emulate: error:")
    return err


def test_missing_rig_file_is_one_line_exit_2(tmp_path, capsys):
    path = tmp_path / "nope.toml"
    assert main(["--rig", str(path)]) == 2
    assert str(path) in _one_line_error(capsys)


def test_bad_rig_key_is_one_line_exit_2_naming_file_and_key(tmp_path, capsys):
    text = (CONFIG_DIR / "rigs" / "scara.toml").read_text()
    assert "watchdog_s = 0.020" in text
    path = tmp_path / "rig.toml"
    path.write_text(text.replace("watchdog_s = 0.020", "watchdog_s = 0.0001"))
    assert main(["--rig", str(path)]) == 2
    err = _one_line_error(capsys)
    assert str(path) in err and "watchdog_s" in err


def test_missing_socketcan_channel_names_the_vcan_commands(capsys):
    assert main(["--rig", "scara", "--can", "socketcan:nonexistent0"]) == 2
    err = _one_line_error(capsys)
    assert "socketcan:nonexistent0" in err and CREATE_VCAN0 in err


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--can", "vcan0"], "INTERFACE:CHANNEL"),
        (["--start", "1,2,3"], "Q1,Q2"),
        (["--trajectory", "no-such-trajectory"], "no-such-trajectory"),
    ],
)
def test_unusable_arguments_exit_2_with_one_line(capsys, extra, message):
    assert main(["--rig", "scara", *extra]) == 2
    assert message in _one_line_error(capsys)


def test_realtime_and_lockstep_exclude_each_other(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["--rig", "scara", "--realtime", "--lockstep"])
    assert exit_info.value.code == 2


def test_in_process_run_serves_frames_until_sigterm_and_prints_json(capsys):
    """The emulator runs in this (main) thread; a helper thread is the controller on the same
    virtual channel, then sends this process SIGTERM."""
    channel = f"test-emulate-cli-{os.getpid()}"
    rig = load_rig("cicese")
    codecs = [NodeCodec(j.node_id) for j in rig.joints]
    bus = can.Bus(interface="virtual", channel=channel)
    seen: dict[str, object] = {}
    before = signal.getsignal(signal.SIGTERM)

    def controller() -> None:
        try:
            deadline = time.monotonic() + 30.0
            statuses = set()
            while len(statuses) < 2 and time.monotonic() < deadline:  # the emulator is up
                msg = bus.recv(0.1)
                if msg is not None and msg.arbitration_id in (c.status_id for c in codecs):
                    statuses.add(msg.arbitration_id)
            seen["statuses"] = len(statuses)
            for c in codecs:
                bus.send(
                    can.Message(
                        arbitration_id=c.drive_control_id,
                        is_extended_id=False,
                        data=c.encode_drive_control(ControlCommand.QUICK_STOP),
                    )
                )
            answers = 0
            for k in range(5):
                bus.send(can.Message(arbitration_id=FunctionCode.SYNC, is_extended_id=False, data=encode_sync(k)))
                until = time.monotonic() + 5.0
                got = 0
                while got < 2 and time.monotonic() < until:
                    msg = bus.recv(0.1)
                    if msg is not None and msg.arbitration_id in (c.encoder_id for c in codecs):
                        got += 1
                answers += got
            seen["encoders"] = answers
        finally:
            if signal.getsignal(signal.SIGTERM) is not before:  # only once main() handles it
                os.kill(os.getpid(), signal.SIGTERM)

    helper = threading.Thread(target=controller)
    helper.start()
    try:
        status = main(["--rig", "cicese", "--can", f"virtual:{channel}", "--start", "0.3,0.2", "--json"])
    finally:
        helper.join(timeout=60)
        bus.shutdown()
    assert status == 0 and seen == {"statuses": 2, "encoders": 10}
    captured = capsys.readouterr()
    assert captured.err.startswith(READY) and "cicese" in captured.err.splitlines()[0]
    summary = json.loads(captured.out)
    assert summary["syncs"] == 5 and summary["timing"] == "lockstep"
    assert summary["plant_time_s"] == pytest.approx(4 * 0.0025)
    assert [d["state"] for d in summary["drives"]] == ["fault", "fault"]
    assert [f["fault"] for f in summary["faults"]] == ["quick_stop", "quick_stop"]
    assert summary["q_rad"] != [0.3, 0.2]  # under gravity, no torque: the arm falls
    assert signal.getsignal(signal.SIGTERM) is before  # handlers restored
    assert DriveState.FAULT.name.lower() in format_summary(summary)


def test_summary_table_lists_drives_bus_counters_and_faults():
    summary = {
        "rig": "scara",
        "timing": "realtime",
        "syncs": 12,
        "plant_time_s": 1.5,
        "q_rad": [0.1, -0.2],
        "drives": [
            {
                "joint": "joint1",
                "node": 1,
                "state": "fault",
                "fault": "watchdog",
                "current_a": 0.0,
                "rejected_frames": {"dlc": 1, "crc": 2, "value": 3, "stale": 4, "repeated": 5},
                "refused_commands": 6,
            }
        ],
        "bus_rejected_frames": {"unknown-id": 7, "error-frame": 8, "remote": 9, "dlc": 10},
        "faults": [{"joint": "joint1", "node": 1, "fault": "watchdog", "plant_time_s": 0.25, "monotonic_s": 3.5}],
        "send_errors": 0,
    }
    text = format_summary(summary)
    assert "12 SYNCs" in text and "1/2/3/4/5" in text and "unknown ids 7" in text and "remote frames 9" in text
    assert "watchdog at plant time 0.2500 s" in text


def test_process_prints_ready_and_exits_0_on_sigterm():
    process = subprocess.Popen(
        [sys.executable, "-m", "plant_emulator", "--rig", "scara", "--can", "virtual:x", "--json"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert process.stderr is not None
        ready, _, _ = select.select([process.stderr], [], [], READY_TIMEOUT_S)
        assert ready, "no ready line"
        line = process.stderr.readline()
        assert line.startswith("hil emulate: ready"), line
        process.send_signal(signal.SIGTERM)
        out, err = process.communicate(timeout=60)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    assert process.returncode == 0, err
    summary = json.loads(out)
    assert summary["rig"] == "scara" and summary["syncs"] == 0 and summary["faults"] == []
    assert [d["state"] for d in summary["drives"]] == ["disabled", "disabled"]


def test_the_emulator_holds_a_liveliness_token_that_goes_when_it_is_killed(hub_session, zenoh_endpoint):
    import subprocess
    import sys
    import time

    token = "hil/scara/alive/emulator"

    def alive() -> set[str]:
        return {str(r.ok.key_expr) for r in hub_session.liveliness().get("hil/scara/alive/*", timeout=2.0) if r.ok}

    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "hil",
            "emulate",
            "--rig",
            "scara",
            "--can",
            "virtual:token-test",
            "--zenoh-endpoint",
            zenoh_endpoint,
        ],
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert process.stderr is not None and process.stderr.readline().startswith("hil emulate: ready")
        deadline = time.monotonic() + 10.0
        while token not in alive() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert token in alive()
    finally:
        process.kill()
        process.wait()
    deadline = time.monotonic() + 5.0
    while token in alive() and time.monotonic() < deadline:
        time.sleep(0.02)
    assert token not in alive()
