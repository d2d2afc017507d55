"""The controller service and the plant emulator as two processes over a kernel vcan
interface, steered and watched over a real Zenoh session on loopback.

Needs a real SocketCAN stack with ``$HIL_VCAN`` (default vcan0) up; skips itself otherwise
(``bash tests/vcan_vm.sh`` runs it in a VM, where Python is ~50× slower: short runs, generous
timeouts).
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import zenoh
from helpers import CAN_SPEC, NEEDS_VCAN

from hil.cli.demo import READY_TIMEOUT_S, wait_ready
from hil.loop.session import plan_run, resolve_rig, run_in_process
from hil.telemetry import state
from hil.telemetry.keys import RigKeys
from hil.telemetry.zenoh_session import CONNECT, default_config, open_session
from hil_common import CONFIG_DIR

pytestmark = NEEDS_VCAN


def wait_for(condition, timeout_s: float, what: str):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"{what} not within {timeout_s} s")


def slow_host_rig(tmp_path: Path) -> Path:
    """The SCARA rig with a generous lockstep ENCODER wait and wall-clock watchdog: the VM is
    slow and shares a loaded host, and a stall of a second must not turn into a missed frame or
    a watchdog fault (both processes read this file; this test is about the plumbing)."""
    text = (CONFIG_DIR / "rigs" / "scara.toml").read_text()
    assert "lockstep_deadline_s = 0.25" in text and "lockstep_wall_watchdog_s = 1.0" in text
    path = tmp_path / "scara.toml"
    path.write_text(
        text.replace("lockstep_deadline_s = 0.25", "lockstep_deadline_s = 2.0").replace(
            "lockstep_wall_watchdog_s = 1.0", "lockstep_wall_watchdog_s = 10.0"
        )
    )
    return path


def test_serve_over_vcan_runs_on_start_and_reports_what_the_in_process_run_gives(zenoh_endpoint, tmp_path):
    keys = RigKeys("scara")
    rig_file = str(slow_host_rig(tmp_path))
    emulator = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "plant_emulator",
            "--rig",
            rig_file,
            "--can",
            CAN_SPEC,
            "--lockstep",
            "--zenoh-endpoint",
            zenoh_endpoint,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    service = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "hil",
            "serve",
            "--rig",
            rig_file,
            "--can",
            CAN_SPEC,
            "--lockstep",
            "--duration",
            "0.3",
            "--controller",
            "pd-fm-lowcost",
            "--zenoh-endpoint",
            zenoh_endpoint,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    session = None
    try:
        wait_ready(emulator, READY_TIMEOUT_S)
        wait_ready(service, READY_TIMEOUT_S, "hil serve: ready")
        session = open_session(default_config(zenoh_endpoint, CONNECT))
        events = session.declare_subscriber(keys.events, zenoh.handlers.FifoChannel(1024))
        samples = session.declare_subscriber(keys.state, zenoh.handlers.FifoChannel(8192))
        seen: set[str] = set()

        def both_alive() -> bool:
            seen.update(str(r.ok.key_expr) for r in session.liveliness().get(keys.alive, timeout=5.0) if r.ok)
            return seen >= {keys.alive_token("controller"), keys.alive_token("emulator")}

        try:
            wait_for(both_alive, 120.0, "both liveliness tokens")
        except AssertionError:
            for process in (service, emulator):
                process.send_signal(signal.SIGTERM)
            raise AssertionError(
                f"tokens seen: {seen}; peers {len(session.info.peers_zid())}; service stderr: "
                f"{service.communicate(timeout=60)[1][-1500:]}; emulator stderr: "
                f"{emulator.communicate(timeout=60)[1][-1500:]}"
            ) from None
        time.sleep(0.5)  # the subscribers' declarations reach the service
        replies = list(session.get(keys.command("start"), payload=b"{}", timeout=120.0))
        assert len(replies) == 1 and replies[0].ok is not None, [r.err.payload.to_string() for r in replies if r.err]
        assert json.loads(replies[0].ok.payload.to_bytes())["ok"] is True
        received: list[dict] = []

        def run_end():
            while (sample := events.try_recv()) is not None:
                event = json.loads(sample.payload.to_bytes())
                if event["kind"] == "run-end":
                    return event["data"]["result"]
            return None

        result = wait_for(run_end, 300.0, "run-end event")
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline and len(received) < 300:  # the hold phase follows
            sample = samples.try_recv()
            if sample is None:
                time.sleep(0.05)
            else:
                received.append(state.decode(sample.payload.to_bytes()))
    finally:
        if session is not None:
            session.close()
        for process in (service, emulator):
            process.send_signal(signal.SIGTERM)
        service_rc = service.wait(timeout=120)
        emulator.wait(timeout=120)
    assert service_rc == 0
    assert result["stop_reason"] is None and result["cycles"] == 300 and result["can"] == CAN_SPEC
    trajectory = [s for s in received if s["phase"] == state.PHASE_TRAJECTORY]
    assert [s["cycle"] for s in trajectory] == list(range(300))
    rig = resolve_rig(rig_file, CAN_SPEC, realtime=False)
    in_process, _, _ = run_in_process(plan_run(rig, "pd-fm-lowcost", None, 0.3))
    for key in ("max_error_m", "rms_error_m", "var_error_m2", "peak_torque_nm", "encoder_misses"):
        assert result[key] == in_process[key], key
