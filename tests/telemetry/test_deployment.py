"""An authenticated bench on loopback: certificates and passwords made in the test, ``hil router``
on TLS with user/password authentication and access control, ``hil serve --in-process`` as its
client. A read-only user watches the telemetry but its ``start`` and ``clear-fault`` (and its
attempts to publish status or answer commands) are dropped by the router, which logs them; sessions without the right password, without TLS or without
trusting the bench's CA never open; the operator's ``start`` runs, and the recorder records it.
(docs/deployment.md, "An authenticated bench".)
"""

from __future__ import annotations

import json
import re
import shutil
import stat
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import zenoh
from hil_process import HilProcess

from hil.cli.cmd import main as cmd_main
from hil.cli.router import main as router_main
from hil.cli.router import multicast_warning
from hil.telemetry.deployment import USERS, Deployment, DeploymentError, make_deployment
from hil.telemetry.zenoh_session import ZenohSetupError, close_session, load_config, open_session

needs_openssl = pytest.mark.skipif(shutil.which("openssl") is None, reason="the openssl command makes the certificates")


@pytest.fixture
def tls_endpoint(zenoh_endpoint: str) -> str:
    """``tls/127.0.0.1:<free port>`` (the port of conftest's ``zenoh_endpoint``)."""
    return zenoh_endpoint.replace("tcp/", "tls/", 1)


def json_of(path: Path, key: str) -> Any:
    return json.loads(load_config(path).get_json(key))


# -- the deployment's files ---------------------------------------------------------------------


@needs_openssl
def test_a_deployment_is_private_files_and_zenoh_configs_without_scouting(tmp_path, tls_endpoint):
    made = make_deployment(tmp_path / "bench", tls_endpoint)
    endpoint = made.endpoint
    names = sorted(p.name for p in made.directory.iterdir())
    assert names == [
        "ca-cert.pem",
        "operator.json5",
        "passwords.txt",
        "reader.json5",
        "recorder.json5",
        "router-cert.pem",
        "router-key.pem",
        "router.json5",
        "service.json5",
    ]  # no CA key: thrown away
    for name in names:  # the key, the passwords and the configs (which hold passwords): the owner's only
        mode = stat.S_IMODE((made.directory / name).stat().st_mode)
        assert name.endswith("-cert.pem") or mode == 0o600, (name, oct(mode))
    lines = (made.directory / "passwords.txt").read_text().splitlines()
    assert lines == [f"{user}:{made.passwords[user]}" for user in USERS]
    assert len(set(made.passwords.values())) == len(USERS)

    assert json_of(made.router, "mode") == "router" and json_of(made.router, "listen/endpoints") == [endpoint]
    assert json_of(made.router, "access_control/enabled") is True
    assert json_of(made.router, "access_control/default_permission") == "deny"
    assert {s["id"] for s in json_of(made.router, "access_control/subjects")} == set(USERS)
    for user, path in made.clients.items():
        assert json_of(path, "mode") == "client" and json_of(path, "connect/endpoints") == [endpoint]
        assert json_of(path, "listen/endpoints") == []
        assert json_of(path, "transport/auth/usrpwd/user") == user
        assert json_of(path, "transport/link/tls/root_ca_certificate") == str(made.ca_certificate)
        assert re.search(r"@[A-Z]+@|^//@", path.read_text(), re.MULTILINE) is None  # all filled in
    for path in (made.router, *made.clients.values()):
        assert (
            json_of(path, "scouting/multicast/enabled") is False and json_of(path, "scouting/gossip/enabled") is False
        )

    verified = subprocess.run(
        ["openssl", "verify", "-CAfile", str(made.ca_certificate), str(made.directory / "router-cert.pem")],
        capture_output=True,
        text=True,
    )
    assert verified.returncode == 0, verified.stderr
    text = subprocess.run(
        ["openssl", "x509", "-noout", "-ext", "subjectAltName", "-in", str(made.directory / "router-cert.pem")],
        capture_output=True,
        text=True,
    ).stdout
    assert "IP Address:127.0.0.1" in text and "DNS:localhost" in text


@pytest.mark.parametrize(
    ("endpoint", "reason"),
    [
        ("tcp/127.0.0.1:7447", "is not tls/HOST:PORT"),
        ("tls/127.0.0.1", "is not tls/HOST:PORT"),
        ("tls/0.0.0.0:7447", "not a wildcard address"),
    ],
)
def test_a_deployment_needs_a_tls_endpoint_the_clients_can_reach(tmp_path, endpoint, reason):
    with pytest.raises(DeploymentError, match=reason):
        make_deployment(tmp_path, endpoint)
    assert list(tmp_path.iterdir()) == []


@needs_openssl
def test_a_deployment_that_fails_half_way_leaves_nothing_behind(tmp_path, tls_endpoint):
    templates = tmp_path / "templates"
    templates.mkdir()
    (templates / "router.json5").write_text("{}")
    with pytest.raises(DeploymentError, match=r"service.json5: cannot read the template"):
        make_deployment(tmp_path / "bench", tls_endpoint, template_dir=templates)
    assert list((tmp_path / "bench").iterdir()) == []


@needs_openssl
def test_make_deployment_on_the_command_line_and_never_over_existing_files(tmp_path, capsys):
    assert router_main(["--make-deployment", str(tmp_path), "--listen", "tls/localhost:7448"]) == 0
    out = capsys.readouterr().out
    assert f"hil router --zenoh-config {tmp_path / 'router.json5'}" in out and "tls/localhost:7448" in out
    assert json_of(tmp_path / "reader.json5", "connect/endpoints") == ["tls/localhost:7448"]
    before = (tmp_path / "passwords.txt").read_text()
    assert router_main(["--make-deployment", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("hil router: error: ") and "already holds ca-cert.pem" in err and err.count("\n") == 1
    assert (tmp_path / "passwords.txt").read_text() == before


# -- the bench running --------------------------------------------------------------------------


@pytest.fixture
def processes() -> Iterator[list[HilProcess]]:
    """Processes a test starts; whatever still runs at its end is terminated, then killed."""
    started: list[HilProcess] = []
    try:
        yield started
    finally:
        for proc in reversed(started):
            if proc.process.poll() is None:
                proc.process.terminate()
                try:
                    proc.process.wait(10.0)
                except subprocess.TimeoutExpired:
                    proc.process.kill()
                    proc.process.wait(10.0)


class Watcher:
    """A session's status and events of rig scara, with their arrival times."""

    def __init__(self, session: zenoh.Session) -> None:
        self.status: list[tuple[float, dict[str, Any]]] = []
        self.events: list[dict[str, Any]] = []
        self._subscribers = [
            session.declare_subscriber(
                "hil/scara/status", lambda s: self.status.append((time.monotonic(), json.loads(s.payload.to_bytes())))
            ),
            session.declare_subscriber(
                "hil/scara/events", lambda s: self.events.append(json.loads(s.payload.to_bytes()))
            ),
        ]

    def wait_for_mode(self, mode: str, after_s: float, timeout_s: float = 5.0) -> dict[str, Any]:
        """The first status received after ``after_s`` (monotonic) whose mode is ``mode``."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for at, status in list(self.status):
                if at > after_s and status["mode"] == mode:
                    return status
            time.sleep(0.02)
        raise AssertionError(f"no status with mode {mode!r} after {after_s}: {[s['mode'] for _, s in self.status]}")

    def commands(self) -> list[dict[str, Any]]:
        """The ``command`` events: the service logs one for every command it was given."""
        return [event for event in self.events if event.get("kind") == "command"]


def _start_bench(
    made: Deployment, tmp_path: Path, processes: list[HilProcess]
) -> tuple[HilProcess, HilProcess, HilProcess]:
    """The router (ready, no warning), the service on it and the recorder: (router, served, recorder)."""
    router = HilProcess("router", "--zenoh-config", str(made.router))
    processes.append(router)
    assert router.wait_for(r"^hil router: ready") == (
        f"hil router: ready, listening on {made.endpoint} ({made.router}); logging refusals"
    )
    assert len(router.lines) == 1  # no warning (multicast scouting is off)
    served = HilProcess("serve", "--in-process", "--rig", "scara", "--zenoh-config", str(made.clients["service"]))
    processes.append(served)
    served.wait_for(r"^hil serve: ready rig scara")
    recording = tmp_path / "bench.mcap"
    recorder = HilProcess("record", str(recording), "--rig", "scara", "--zenoh-config", str(made.clients["recorder"]))
    processes.append(recorder)
    return router, served, recorder


def _reader_commands_are_dropped(reader: zenoh.Session, router: HilProcess, reader_config: str, capsys) -> None:
    """(a) the reader's commands: no reply, the service never sees them, the router logs them."""
    assert list(reader.get("hil/scara/cmd/start", payload=b"{}", timeout=5.0)) == []
    router.wait_for(r"^hil router: denied: user reader .* on hil/scara/cmd/start$")
    for verb in ("start", "clear-fault"):
        since, t0 = len(router.lines), time.monotonic()
        assert cmd_main([verb, "--rig", "scara", "--zenoh-config", reader_config, "--timeout", "5"]) == 3
        assert time.monotonic() - t0 < 3.0  # dropped at the router: zenoh ends the query at once
        captured = capsys.readouterr()
        assert captured.out == ""
        assert captured.err == (
            f"hil cmd: no controller answering on hil/scara/cmd/{verb}: the query got no reply "
            "at all (no queryable there, or a router's access control refused it: "
            "see the router's log)\n"
        )
        router.wait_for(
            rf"^hil router: denied: user reader \(session [0-9a-f]{{8}}\): "
            rf"Query \(ingress\) on hil/scara/cmd/{verb}$",
            since=since,
        )


def _reader_cannot_pose_as_the_controller(made: Deployment, router: HilProcess) -> None:
    """... nor may it pose as the controller: its telemetry and its queryable go nowhere."""
    impostor = open_session(load_config(made.clients["reader"]), "impostor")
    try:
        since = len(router.lines)
        impostor.put("hil/scara/status", json.dumps({"mode": "spoofed", "run": 0}))
        router.wait_for(r"^hil router: denied: user reader .*: Put \(ingress\) on hil/scara/status$", since=since)
        impostor.declare_queryable("hil/scara/cmd/*", lambda query: None)
        router.wait_for(
            r"^hil router: denied: user reader .*: Declare Queryable \(ingress\) on hil/scara/cmd/\*$", since=since
        )
    finally:
        close_session(impostor)


def _bad_credentials_open_no_session(made: Deployment, router: HilProcess, tmp_path: Path, capsys) -> None:
    """(b) wrong password, unknown user, no credentials: no session at all."""
    bad = tmp_path / "bad.json5"
    for key, value, refusal in [
        ("transport/auth/usrpwd/password", '"not-the-password"', "wrong password"),
        ("transport/auth/usrpwd/user", '"intruder"', "unknown user"),
        ("transport/auth/usrpwd", "{}", "no user name and password given"),
    ]:
        config = load_config(made.clients["reader"])
        config.insert_json5(key, value)
        with pytest.raises(ZenohSetupError, match=r"cannot open the Zenoh session: Unable to connect"):
            open_session(config)
        router.wait_for(rf"^hil router: refused a session: {refusal}$")
    bad.write_text(made.clients["reader"].read_text().replace(made.passwords["reader"], "not-the-password"))
    assert cmd_main(["start", "--rig", "scara", "--zenoh-config", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("hil cmd: error: cannot open the Zenoh session (hil cmd): Unable to connect")
    assert err.count("\n") == 1


def _plain_tcp_and_an_untrusted_ca_open_no_session(made: Deployment, router: HilProcess) -> None:
    """(c) plain TCP to the TLS port, and TLS without trusting the bench's CA: no session either."""
    config = load_config(made.clients["operator"])
    config.insert_json5("connect/endpoints", json.dumps([made.endpoint.replace("tls/", "tcp/")]))
    with pytest.raises(ZenohSetupError, match="Unable to connect"):
        open_session(config)
    router.wait_for(r"^hil router: refused a connection that is not TLS")
    config = load_config(made.clients["operator"])
    config.insert_json5("transport/link/tls/root_ca_certificate", "null")  # the system's CAs instead
    with pytest.raises(ZenohSetupError, match="Unable to connect"):
        open_session(config)
    router.wait_for(
        r"^hil router: a client broke off the TLS handshake \(received fatal alert: UnknownCA: "
        r"it does not trust the router's certificate\)$"
    )


def _operator_starts_and_stops_a_run(watcher: Watcher, recorder: HilProcess, operator_config: str, capsys) -> float:
    """(d) the operator's start runs; its stop is obeyed; the reader saw both commands. Returns
    when the start was sent (monotonic) [s]."""
    assert watcher.commands() == []
    recorder.wait_for(r"^hil record: ready")
    t0 = time.monotonic()  # a long run (lockstep runs it faster than real time), stopped once seen running
    assert cmd_main(["start", "duration_s=60", "--rig", "scara", "--zenoh-config", operator_config]) == 0
    assert capsys.readouterr().out.startswith("ok: run 1 started: ")
    assert watcher.wait_for_mode("running", after_s=t0)["run"] == 1
    stopped = time.monotonic()
    assert cmd_main(["stop", "--rig", "scara", "--zenoh-config", operator_config]) == 0
    assert capsys.readouterr().out.startswith("ok: ")
    watcher.wait_for_mode("idle", after_s=stopped)
    deadline = time.monotonic() + 3.0
    while len(watcher.commands()) < 2 and time.monotonic() < deadline:
        time.sleep(0.02)
    assert [(e["data"]["verb"], e["data"]["ok"]) for e in watcher.commands()] == [("start", True), ("stop", True)]
    return t0


def _assert_telemetry_flowed(watcher: Watcher, first_refusal: float, started: float) -> None:
    """Telemetry reached the reader all along: status (1 Hz and on every change) from before the
    first refusal to after the operator's start, never a second and a half without one; the
    impostor's never."""
    assert "spoofed" not in [status["mode"] for _, status in watcher.status]
    arrivals = [at for at, _ in watcher.status]
    gaps = [b - a for a, b in zip(arrivals, arrivals[1:])]
    assert arrivals[0] < first_refusal and arrivals[-1] > started and max(gaps) < 1.5, gaps


def _assert_the_bench_ends_cleanly(router: HilProcess, served: HilProcess, recorder: HilProcess) -> None:
    """The recorder recorded the operator's run, every process exits 0, and the router's log holds
    exactly the reader's five denials, every line of it read as the router's."""
    assert recorder.stop() == 0
    summary = recorder.wait_for(r"^hil record: wrote ")
    run = re.search(r"; run 1: (\d+) samples, 0 gaps\b", summary)  # from start to the operator's stop
    assert run is not None and int(run.group(1)) > 0 and "config present" in summary, summary
    assert served.stop() == 0
    assert router.stop() == 0
    denials = [line for line in router.lines if line.startswith("hil router: denied:")]
    assert [line.split(": ", 3)[3] for line in denials] == ["Query (ingress) on hil/scara/cmd/start"] * 2 + [
        "Query (ingress) on hil/scara/cmd/clear-fault",
        "Put (ingress) on hil/scara/status",
        "Declare Queryable (ingress) on hil/scara/cmd/*",
    ]
    assert all(" user reader " in line for line in denials), denials
    assert all(line.startswith("hil router: ") for line in router.lines), router.lines  # zenoh's lines all read


@needs_openssl
def test_only_the_operator_commands_and_refusals_are_logged_while_telemetry_flows(
    tmp_path, tls_endpoint, processes, capsys
):
    begun = time.monotonic()
    made = make_deployment(tmp_path / "bench", tls_endpoint)
    router, served, recorder = _start_bench(made, tmp_path, processes)
    timings = {"up": time.monotonic() - begun}
    reader = open_session(load_config(made.clients["reader"]), "reader")
    try:
        watcher = Watcher(reader)
        watcher.wait_for_mode("idle", after_s=0.0)
        first_refusal = time.monotonic()
        _reader_commands_are_dropped(reader, router, str(made.clients["reader"]), capsys)
        _reader_cannot_pose_as_the_controller(made, router)
        refused_at = time.monotonic()
        assert watcher.wait_for_mode("idle", after_s=refused_at, timeout_s=3.0)["run"] in (0, None)
        assert watcher.commands() == []
        timings["refused"] = time.monotonic() - begun
        _bad_credentials_open_no_session(made, router, tmp_path, capsys)
        _plain_tcp_and_an_untrusted_ca_open_no_session(made, router)
        timings["intruders"] = time.monotonic() - begun
        started = _operator_starts_and_stops_a_run(watcher, recorder, str(made.clients["operator"]), capsys)
        timings["operator"] = time.monotonic() - begun
        _assert_telemetry_flowed(watcher, first_refusal, started)
    finally:
        close_session(reader)
    _assert_the_bench_ends_cleanly(router, served, recorder)
    timings["total"] = time.monotonic() - begun
    print("timings [s]:", {k: round(v, 2) for k, v in timings.items()}, file=sys.__stderr__)


def test_a_router_config_that_leaves_multicast_scouting_on_is_warned_about(tmp_path):
    # checked on the config only: a router with multicast scouting on is not started here
    config = tmp_path / "router.json5"
    config.write_text('{mode: "router", listen: {endpoints: ["tcp/127.0.0.1:7447"]}}')  # zenoh's default: on
    assert multicast_warning(load_config(config), str(config)) == (
        f"{config} leaves multicast scouting on: peers that find each other that way can talk around this router "
        "and its access control (scouting/multicast/enabled: false)"
    )
    config.write_text('{mode: "router", scouting: {multicast: {enabled: false}}}')
    assert multicast_warning(load_config(config), str(config)) is None
