"""``hil serve`` as a process: bad input is one line on stderr and exit status 2; on a virtual
CAN channel with no emulator behind it the service still starts, says it is ready, shows up
through its liveliness token, refuses ``start`` naming the drives that do not answer, and
exits 0 on SIGTERM.

(The rig's own bus is socketcan:vcan0, which this host does not have; a two-process run over
vcan0 is in the VM stage, tests/test_vcan_service.py.)
"""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from hil_process import HilProcess

from drivers.transport import socketcan_available

ROOT = Path(__file__).resolve().parents[2]
SERVE = [sys.executable, "-m", "hil", "serve"]


def serve(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*SERVE, *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout)


def one_line_error(done: subprocess.CompletedProcess[str], *parts: str) -> None:
    """Exit status 2, nothing on stdout, one line on stderr: ``hil serve: error: …`` with ``parts``."""
    assert done.returncode == 2, done.stderr
    assert done.stdout == ""
    lines = done.stderr.splitlines()
    assert len(lines) == 1, done.stderr
    assert lines[0].startswith("hil serve: error: ") and "Traceback" not in done.stderr
    for part in parts:
        assert part in lines[0]


def test_a_bad_zenoh_endpoint_is_a_one_line_error(zenoh_endpoint):
    one_line_error(
        serve("--can", "virtual:x", "--zenoh-endpoint", "nonsense"),
        "--zenoh-endpoint 'nonsense' is not PROTOCOL/HOST:PORT",
    )
    one_line_error(serve("--can", "virtual:x", "--zenoh-endpoint", "tcp/127.0.0.1"), "is not PROTOCOL/HOST:PORT")


def test_a_taken_zenoh_port_is_a_one_line_error(zenoh_endpoint):
    port = int(zenoh_endpoint.rsplit(":", 1)[1])
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", port))
        taken.listen()
        one_line_error(
            serve("--can", "virtual:x", "--zenoh-endpoint", zenoh_endpoint), "cannot open the Zenoh session (rig scara)"
        )


def test_a_missing_zenoh_config_file_is_a_one_line_error(tmp_path):
    missing = tmp_path / "nowhere.json5"
    one_line_error(
        serve("--can", "virtual:x", "--zenoh-config", str(missing)), str(missing), "no such Zenoh config file"
    )


def test_an_invalid_zenoh_config_file_is_a_one_line_error(tmp_path):
    bad = tmp_path / "bad.json5"
    bad.write_text('{mode: "peer", bogus_key: 1}\n')
    one_line_error(serve("--can", "virtual:x", "--zenoh-config", str(bad)), str(bad), "not a valid Zenoh config")


@pytest.mark.parametrize(
    ("can", "reason"),
    [
        ("vcan0", "--can expects INTERFACE:CHANNEL"),
        ("bogus:x", "unknown CAN interface 'bogus'"),
        ("socketcan:hil-no-such0", "CAN channel socketcan:hil-no-such0 does not exist on this host"),
    ],
)
def test_a_bad_can_bus_is_a_one_line_error(can, reason):
    one_line_error(serve("--can", can), reason)


@pytest.mark.skipif(socketcan_available("vcan0"), reason="this host has vcan0: the rig's own bus opens")
def test_the_rigs_own_bus_missing_is_a_one_line_error():
    one_line_error(serve(), "CAN channel socketcan:vcan0 does not exist on this host")


@pytest.mark.parametrize(
    ("args", "reason"),
    [
        (("--rig", "no-such-rig"), "no-such-rig.toml"),
        (("--duration", "0"), "argument --duration: must be a number in (0, 600] s; got '0'"),
        (("--controller", "pd-ff"), "has gains for robot 'cicese', not 'scara'"),
    ],
)
def test_other_bad_input_is_a_one_line_error(args, reason):
    one_line_error(serve("--can", "virtual:x", *args), reason)


# -- a service with no drives behind it ---------------------------------------------------------


@pytest.fixture
def client(zenoh_endpoint: str) -> Iterator[object]:
    from hil.telemetry.zenoh_session import CONNECT, default_config, open_session

    session = open_session(default_config(zenoh_endpoint, CONNECT))
    try:
        yield session
    finally:
        session.close()


def alive(client: object, timeout_s: float = 10.0, want: bool = True) -> list[str]:
    """The rig's liveliness tokens, once they are (``want``) or are not there any more."""
    deadline = time.monotonic() + timeout_s
    while True:
        tokens = sorted(
            str(r.ok.key_expr)
            for r in client.liveliness().get("hil/scara/alive/*", timeout=2.0)  # type: ignore[attr-defined]
            if r.ok is not None
        )
        if bool(tokens) == want or time.monotonic() > deadline:
            return tokens
        time.sleep(0.05)


def test_serve_without_drives_starts_refuses_start_and_exits_0_on_sigterm(zenoh_endpoint, client):
    served = HilProcess(
        "serve",
        "--rig",
        "scara",
        "--can",
        "virtual:hil-serve-test-no-drives",
        "--zenoh-endpoint",
        zenoh_endpoint,
        stdout=subprocess.PIPE,
    )
    try:
        ready = served.wait_for(r"^hil serve: ready", timeout_s=30.0)
        assert ready == (
            f"hil serve: ready rig scara on virtual:hil-serve-test-no-drives, zenoh {zenoh_endpoint}, mode idle"
        )
        assert alive(client) == ["hil/scara/alive/controller"]

        config = [
            json.loads(r.ok.payload.to_bytes()) for r in client.get("hil/scara/config", timeout=5.0) if r.ok is not None
        ]
        assert len(config) == 1 and config[0]["rig"]["bus"] == {
            "interface": "virtual",
            "channel": "hil-serve-test-no-drives",
            "bitrate_bit_s": 1_000_000,
        }

        begun = time.monotonic()
        replies = list(client.get("hil/scara/cmd/start", payload=b"", timeout=15.0))
        waited = time.monotonic() - begun
        assert len(replies) == 1 and replies[0].err is not None
        reply = json.loads(replies[0].err.payload.to_bytes())
        assert (reply["ok"], reply["verb"], reply["mode"]) == (False, "start", "idle")
        assert reply["reason"] == (
            "cannot start: no STATUS from drive node 1 (joint1), node 2 (joint2) within 2 s on "
            "virtual:hil-serve-test-no-drives: is the emulator (or the drive) running?"
        )
        assert 1.9 < waited < 10.0  # the rig's startup_timeout_s = 2 s
        # still up and idle, and a stop is answered
        replies = list(client.get("hil/scara/cmd/stop", payload=b"", timeout=5.0))
        assert len(replies) == 1 and replies[0].ok is not None
        assert json.loads(replies[0].ok.payload.to_bytes())["message"] == "nothing to stop (mode idle, drives disabled)"

        assert served.stop() == 0
        assert alive(client, want=False) == []
        assert served.process.stdout is not None and served.process.stdout.read() == ""
        assert not any("Traceback" in line or "error" in line for line in served.lines), served.lines
        assert served.lines[-1].startswith("hil serve: ready")  # no run, so no run lines after it
    finally:
        served.kill()


def test_serve_exits_0_on_sigint_too(zenoh_endpoint, client):
    served = HilProcess(
        "serve", "--can", "virtual:hil-serve-test-sigint", "--zenoh-endpoint", zenoh_endpoint, stdout=subprocess.PIPE
    )
    try:
        served.wait_for(r"^hil serve: ready", timeout_s=30.0)
        assert alive(client) == ["hil/scara/alive/controller"]
        served.process.send_signal(signal.SIGINT)
        assert served.process.wait(20.0) == 0
        assert alive(client, want=False) == []
    finally:
        served.kill()


def test_serve_help_describes_the_service():
    done = serve("--help")
    assert done.returncode == 0
    for option in ("--rig", "--can", "--zenoh-endpoint", "--zenoh-config", "--state-encoding", "--start"):
        assert option in done.stdout
    assert done.stderr == ""
