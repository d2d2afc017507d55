"""The controller and the plant emulator as two processes over a kernel vcan interface.

Needs a real SocketCAN stack with ``$HIL_VCAN`` (default vcan0) up; skips itself otherwise.
On a host without CAN in its kernel: ``bash tests/vcan_vm.sh`` runs these in a VM, where
Python is ~50× slower, so the runs are short and the timeouts generous.
"""

from __future__ import annotations

import subprocess
import sys
import time
from dataclasses import replace

import can
import pytest
from helpers import CAN_SPEC, CHANNEL, NEEDS_VCAN

from drivers.client import CONTROLLER_FILTERS, DriveClient
from drivers.protocol import DriveState, FaultCode, FunctionCode, NodeCodec
from drivers.transport import open_bus
from hil.cli.demo import EMULATOR_READY_S, wait_ready
from hil.loop.session import plan_run, resolve_rig, run_in_process, run_plan

pytestmark = NEEDS_VCAN

#: Keys that measure the machine rather than the run.
MACHINE_KEYS = ("wall_s", "compute_us_median", "rss_mb_start", "rss_mb_end", "can")


def start_emulator(*extra: str) -> subprocess.Popen[str]:
    process = subprocess.Popen(
        [sys.executable, "-m", "plant_emulator", "--rig", "scara", "--can", CAN_SPEC, "--json", *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    wait_ready(process, EMULATOR_READY_S)
    return process


def stop(process: subprocess.Popen[str]) -> str:
    process.terminate()
    out, _ = process.communicate(timeout=60)
    return out


def test_two_processes_over_vcan_match_the_in_process_run():
    rig = resolve_rig("scara", CAN_SPEC, realtime=False)
    # a generous ENCODER wait: the VM is slow and a stall must not turn into a missed frame
    rig = replace(rig, loop=replace(rig.loop, lockstep_deadline_s=2.0))
    plan = plan_run(rig, "pd-fm-lowcost", None, 0.3)
    emulator = start_emulator("--lockstep")
    try:
        bus = open_bus("socketcan", CHANNEL, filters=CONTROLLER_FILTERS)
        try:
            over_vcan, _ = run_plan(plan, bus)
        finally:
            bus.shutdown()
    finally:
        stop(emulator)
    in_process, _, _ = run_in_process(plan)
    assert over_vcan["stop_reason"] is None and over_vcan["cycles"] == 300
    for key in ("max_error_m", "rms_error_m", "var_error_m2", "peak_torque_nm", "encoder_misses", "rejected_frames"):
        assert over_vcan[key] == in_process[key], key


def test_the_watchdog_trips_when_the_controller_is_killed():
    emulator = start_emulator("--lockstep")
    listener = can.Bus(interface="socketcan", channel=CHANNEL)
    controller = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "hil",
            "run",
            "--rig",
            "scara",
            "--controller",
            "pd",
            "--can",
            CAN_SPEC,
            "--lockstep",
            "--duration",
            "20",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    codecs = {FunctionCode.STATUS + n: NodeCodec(n) for n in (1, 2)}
    try:
        encoders = 0
        deadline = time.monotonic() + EMULATOR_READY_S
        while encoders < 20 and time.monotonic() < deadline:  # the loop is running
            msg = listener.recv(1.0)
            encoders += msg is not None and msg.arbitration_id in (0x181, 0x182)
        if encoders < 20:
            controller.kill()
            pytest.fail(f"the controller never ran its loop: {controller.communicate()[1]}")
        controller.kill()
        killed = time.monotonic()
        faults: dict[int, object] = {}
        while len(faults) < 2 and time.monotonic() < killed + 30:
            msg = listener.recv(1.0)
            if msg is not None and msg.arbitration_id in codecs:
                status = codecs[msg.arbitration_id].decode_status(msg.data)
                if status.state == DriveState.FAULT:
                    faults[msg.arbitration_id] = status
        tripped = time.monotonic() - killed
        assert len(faults) == 2, "no watchdog fault after the controller was killed"
        assert all(s.fault == FaultCode.WATCHDOG and s.current_a == 0.0 for s in faults.values())
        # lockstep: the wall-clock watchdog limit (1 s) plus the VM's slowness
        assert tripped < 10.0
        print(f"watchdog tripped {tripped:.3f} s after SIGKILL (lockstep)")
    finally:
        controller.kill()
        listener.shutdown()
        summary = stop(emulator)
    assert '"watchdog"' in summary


def test_error_frames_and_foreign_frames_are_counted_not_acted_on():
    rig = resolve_rig("scara", CAN_SPEC)
    bus = open_bus("socketcan", CHANNEL, filters=CONTROLLER_FILTERS)
    sender = can.Bus(interface="socketcan", channel=CHANNEL)
    try:
        client = DriveClient(bus, rig)
        sender.send(can.Message(arbitration_id=0x040, is_error_frame=True, is_extended_id=False, dlc=8))  # bus-off
        sender.send(can.Message(arbitration_id=0x183, data=NodeCodec(3).encode_encoder(5, 0, 0), is_extended_id=False))
        sender.send(can.Message(arbitration_id=0x181, data=bytes(6), is_extended_id=False))  # bad CRC
        sender.send(can.Message(arbitration_id=0x201, data=bytes(4), is_extended_id=False))  # filtered by the kernel
        client.send_sync()
        client.collect_encoders(time.monotonic() + 2.0)
        assert client.rejected["error-frame"] == 1
        assert client.rejected["unknown-id"] == 1 and client.foreign_nodes == {3}
        assert client.rejected["crc"] == 1
        assert sum(client.rejected.values()) == 3  # the CURRENT_CMD never reached the controller
        assert list(client.received) == [False, False]
    finally:
        bus.shutdown()
        sender.shutdown()


def test_demo_runs_two_processes_where_vcan0_exists(tmp_path):
    import json

    done = subprocess.run(
        [sys.executable, "-m", "hil", "demo", "--can", CAN_SPEC, "--duration", "0.2", "--json", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr
    assert f"hil demo: emulator and controller as two processes over {CAN_SPEC}" in done.stderr
    result = json.loads(done.stdout)
    assert result["cycles"] == 200 and result["stop_reason"] is None
    emulator = result["emulator"]  # the emulator process's own summary, from its --json
    assert emulator["syncs"] == 200 and [d["state"] for d in emulator["drives"]] == ["disabled", "disabled"]
    assert emulator["rss_mb_end"] < 200 and result["rss_mb_end"] < 200
    from hil.recording.reader import read_recording

    (run,) = read_recording(result["recording"]).runs  # the recorder, a third process, got every cycle
    assert (
        list(run.state.trajectory["cycle"]) == list(range(200)) and run.result["max_error_m"] == result["max_error_m"]
    )
    print(
        f"RSS controller process {result['rss_mb_start']:.1f} → {result['rss_mb_end']:.1f} MB, "
        f"emulator process {emulator['rss_mb_start']:.1f} → {emulator['rss_mb_end']:.1f} MB"
    )


@pytest.mark.slow
def test_the_paper_task_over_vcan_keeps_memory_flat():
    """The SCARA's full 20-s task as two processes over vcan0 (minutes under TCG): the
    measurement behind ``benchmarks/results/vcan_vm.md``. Not in the default VM stage."""
    import json

    done = subprocess.run(
        [sys.executable, "-m", "hil", "demo", "--can", CAN_SPEC, "--json", "--no-record"],
        capture_output=True,
        text=True,
        timeout=3000,
    )
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout)
    emulator = result["emulator"]
    assert result["cycles"] == 20000 and result["stop_reason"] is None and emulator["syncs"] == 20000
    assert result["rss_mb_end"] - result["rss_mb_start"] < 5 and emulator["rss_mb_end"] - emulator["rss_mb_start"] < 5
    print(
        "MEASURED",
        json.dumps(
            {
                "max_error_m": result["max_error_m"],
                "rms_error_m": result["rms_error_m"],
                "wall_s": result["wall_s"],
                "controller_rss_mb": [result["rss_mb_start"], result["rss_mb_end"]],
                "emulator_rss_mb": [emulator["rss_mb_start"], emulator["rss_mb_end"]],
                "encoder_misses": result["encoder_misses"],
                "rejected": sum(result["rejected_frames"].values()),
            }
        ),
    )
