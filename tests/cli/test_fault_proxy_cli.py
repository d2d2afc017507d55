"""``hil fault-proxy`` as a user meets it: one-line errors with exit 2 for bad input, and a run
between two python-can virtual channels in this process, stopped by SIGINT."""

from __future__ import annotations

import json
import os
import signal
import threading
import time

import can
import pytest

from drivers.protocol import FunctionCode, NodeCodec, encode_sync
from hil.cli.fault_proxy import READY, format_summary, main
from hil_common import CONFIG_DIR

N1 = NodeCodec(1)


def _one_line_error(capsys: pytest.CaptureFixture[str]) -> str:
    captured = capsys.readouterr()
    err = captured.err.strip()
    assert captured.out == ""
    assert "\n" not in err and "Traceback" not in err and err.startswith("hil fault-proxy: error:"), err
    return err


SIDES = ["--controller-side", "virtual:fp-cli-a", "--drive-side", "virtual:fp-cli-b"]


@pytest.mark.parametrize(
    "fault, words",
    [
        ("nope", ["'nope'", "unknown fault kind"]),
        ("drop:frm=sync", ["frm", "unknown key"]),
        ("drop:p=2", ["drop:p=2", "p:", "at most 1"]),
        ("drop:direction=up", ["direction"]),
        ("drop:p", ["'p' is not key=value"]),
    ],
)
def test_a_bad_fault_is_one_line_exit_2_naming_it(capsys, fault, words):
    assert main(SIDES + ["--fault", "drop:frame=sync", "--fault", fault]) == 2
    err = _one_line_error(capsys)
    assert all(word in err for word in words), err


def test_a_bad_scenario_file_names_file_and_key(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text('[[fault]]\nkind = "drop"\nnode = 1\nbrust = 3\n')
    assert main(SIDES + ["--faults", str(path)]) == 2
    err = _one_line_error(capsys)
    assert str(path) in err and "fault[0]" in err and "brust" in err


@pytest.mark.parametrize(
    "sides, words",
    [
        (["--controller-side", "vcan0", "--drive-side", "socketcan:vcan1"], ["--controller-side", "INTERFACE:CHANNEL"]),
        (["--controller-side", "nosuch:vcan0", "--drive-side", "socketcan:vcan1"], ["'nosuch'"]),
        (["--controller-side", "virtual:x", "--drive-side", "virtual:x"], ["loop"]),
        (["--controller-side", "socketcan:nonexistent0", "--drive-side", "socketcan:nonexistent1"], ["nonexistent0"]),
    ],
)
def test_unusable_channels_are_one_line_exit_2(capsys, sides, words):
    assert main(sides) == 2
    err = _one_line_error(capsys)
    assert all(word in err for word in words), err


def test_proxy_runs_between_virtual_channels_until_sigint(capsys):
    name = f"fp-cli-{time.monotonic_ns()}"
    controller = can.Bus(interface="virtual", channel=f"{name}-c")
    drives = can.Bus(interface="virtual", channel=f"{name}-d")
    seen: list[can.Message] = []

    def user() -> None:
        """Send SYNCs until one comes through (the proxy is serving), then a few more, then ^C."""
        deadline = time.monotonic() + 30.0
        while not seen and time.monotonic() < deadline:
            controller.send(can.Message(arbitration_id=FunctionCode.SYNC, is_extended_id=False, data=encode_sync(0)))
            msg = drives.recv(0.05)
            if msg is not None:
                seen.append(msg)
        for k in range(1, 4):
            drives.send(
                can.Message(arbitration_id=N1.encoder_id, is_extended_id=False, data=N1.encode_encoder(k, k, 1))
            )
        time.sleep(0.1)
        os.kill(os.getpid(), signal.SIGINT)

    thread = threading.Thread(target=user, daemon=True)
    thread.start()
    try:
        status = main(
            [
                "--controller-side",
                f"virtual:{name}-c",
                "--drive-side",
                f"virtual:{name}-d",
                "--json",
                "--faults",
                str(CONFIG_DIR / "faults" / "bus-drop-encoder.toml"),
                "--fault",
                "drop:frame=encoder,node=1,burst=2",
            ]
        )
    finally:
        thread.join(10.0)
        controller.shutdown()
        drives.shutdown()
    assert status == 0 and seen
    captured = capsys.readouterr()
    assert captured.err.startswith(READY) and "faults: drop, drop, drop" in captured.err
    summary = json.loads(captured.out)
    assert [f["source"].rsplit(": ", 1)[-1] for f in summary["faults"]] == [
        "fault[0]",
        "fault[1]",
        "--fault 'drop:frame=encoder,node=1,burst=2'",
    ]
    assert summary["faults"][2]["dropped"] == 2
    assert summary["directions"]["to-controller"]["received"] == 3
    assert summary["directions"]["to-controller"]["sent"] == 1
    assert "to-controller" in format_summary(summary) and "burst=2" in format_summary(summary)
