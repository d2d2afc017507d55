"""Every drive protocol as two processes over a kernel vcan interface, and a candump of the
CiA 402 run decoded independently with cantools.

``hil emulate`` and ``hil run`` run as two processes over ``$HIL_VCAN`` (default vcan0) for each
protocol's SCARA rig, in lockstep; the figures must equal the in-process run's
(:func:`hil.loop.session.run_in_process`) to the last digit. During the cia402 run the test
records the bus (python-can on its own socket, candump ``-L`` format) and decodes every frame
with cantools from the DBC that ``hil drives dbc`` exports for the rig: the RPDOs' ‰ must be the
run's torques and the TPDOs' increments its angles.

Needs a real SocketCAN stack with the interface up; skips itself otherwise. On a host without
CAN in its kernel, ``bash tests/vcan_vm.sh`` runs these in a VM, where Python is ~50× slower:
the runs are short, and the rigs are copied with generous timeouts (only timeouts: nothing
that changes a lockstep figure).
"""

from __future__ import annotations

import json
import re
import statistics
import subprocess
import sys
import time
from pathlib import Path

import pytest
from helpers import CAN_SPEC, CHANNEL, NEEDS_VCAN

from hil.cli.demo import EMULATOR_READY_S, wait_ready

REPO = Path(__file__).resolve().parents[1]

pytestmark = NEEDS_VCAN

#: Of the task, per protocol [s]: 300 cycles of the SCARA at 1 kHz.
DURATION_S = 0.3
#: The result keys that measure the run (not the machine).
FIGURES = (
    "cycles",
    "stop_reason",
    "max_error_m",
    "rms_error_m",
    "var_error_m2",
    "peak_torque_nm",
    "saturated_fraction",
    "rms_joint_error_deg",
    "encoder_misses",
    "rejected_frames",
)
#: Timeouts of the rigs raised for a VM under software emulation: key → value [s]. A key a rig
#: does not have is left out.
VM_TIMEOUTS_S = {
    "lockstep_deadline_s": 5.0,  # the TPDOs / ENCODERs / estimates of one SYNC
    "startup_timeout_s": 30.0,  # the drives' first frames
    "sdo_timeout_s": 5.0,  # cia402: one SDO transfer of the set-up
    "drive_heartbeat_timeout_s": 10.0,  # cia402: a drive's heartbeat, on the monotonic clock
    "heartbeat_timeout_s": 10.0,  # odrive: an axis's heartbeat
    "lockstep_wall_watchdog_s": 10.0,  # the emulator: a controller silent this long on the wall clock
}


def vm_rig(name: str, directory: Path, **changes: object) -> Path:
    """A copy of ``configs/rigs/<name>.toml`` in ``directory`` with :data:`VM_TIMEOUTS_S` and
    ``changes`` (key → value of keys the file has)."""
    text = (REPO / "configs" / "rigs" / f"{name}.toml").read_text()
    for key, value in {**VM_TIMEOUTS_S, **changes}.items():
        new = json.dumps(value) if isinstance(value, str) else repr(value)
        text, n = re.subn(
            rf"^({key}\s*=\s*)(\"[^\"]*\"|[0-9.e_x]+)",
            lambda m: m.group(1) + new,  # noqa: B023 (called in this iteration)
            text,
            flags=re.MULTILINE,
        )
        assert n == 1 or key in VM_TIMEOUTS_S, key
    assert "lockstep_deadline_s = 5.0" in text
    path = directory / f"{name}.toml"
    path.write_text(text)
    return path


def start_emulator(rig: Path, timing: str = "--lockstep") -> subprocess.Popen[str]:
    process = subprocess.Popen(
        [sys.executable, "-m", "hil", "emulate", "--rig", str(rig), "--can", CAN_SPEC, timing, "--json", "--no-zenoh"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    wait_ready(process, EMULATOR_READY_S)
    return process


def stop(process: subprocess.Popen[str]) -> dict[str, object]:
    process.terminate()
    out, err = process.communicate(timeout=120)
    assert process.returncode == 0, err
    summary: dict[str, object] = json.loads(out)
    return summary


def hil_run(rig: Path, *args: str) -> dict[str, object]:
    """``hil run`` over the interface, lockstep for DURATION_S unless ``args`` say otherwise."""
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "hil",
            "run",
            "--rig",
            str(rig),
            "--can",
            CAN_SPEC,
            *(args or ("--lockstep",)),
            "--duration",
            str(DURATION_S),
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert done.returncode == 0, done.stderr
    result: dict[str, object] = json.loads(done.stdout)
    return result


class Candump:
    """Every frame on the interface, from a socket of its own, to a candump ``-L`` log
    (python-can's ``can.Logger`` on a Notifier thread: can-utils may be absent)."""

    def __init__(self, path: Path) -> None:
        import can

        self.path = path
        self.bus = can.Bus(interface="socketcan", channel=CHANNEL, receive_own_messages=False)
        self.logger = can.Logger(str(path))
        self.notifier = can.Notifier(self.bus, [self.logger], timeout=0.1)

    def close(self) -> list[object]:
        import can

        self.notifier.stop()
        self.logger.stop()
        self.bus.shutdown()
        return list(can.LogReader(str(self.path)))


@pytest.mark.parametrize("name", ["scara", "scara-cia402", "scara-odrive"])
def test_each_protocol_over_vcan_as_two_processes_matches_the_in_process_run(name, tmp_path):
    from hil.loop.session import plan_run, resolve_rig, run_in_process

    rig_path = vm_rig(name, tmp_path)
    candump = Candump(tmp_path / "bus.log") if name.endswith("cia402") else None
    try:
        emulator = start_emulator(rig_path)
        try:
            over_vcan = hil_run(rig_path)
        finally:
            summary = stop(emulator)
    finally:
        frames = candump.close() if candump is not None else []
    rig = resolve_rig(str(rig_path))
    in_process, outcome, in_process_emulator = run_in_process(plan_run(rig, None, None, DURATION_S))
    assert over_vcan["cycles"] == 300 and over_vcan["stop_reason"] is None
    assert over_vcan["can"] == CAN_SPEC and summary["protocol"] == rig.drive.protocol
    assert {key: over_vcan[key] for key in FIGURES} == {key: in_process[key] for key in FIGURES}
    assert summary["q_rad"] == in_process_emulator["q_rad"] and summary["syncs"] == in_process_emulator["syncs"]
    assert summary["faults"] == [] and not any(summary["bus_rejected_frames"].values())  # type: ignore[attr-defined]
    print(
        f"{name}: over {CAN_SPEC} max error {over_vcan['max_error_m']!r} m = in-process; wall {over_vcan['wall_s']:.1f} s"
    )
    if candump is not None:
        check_candump(rig, frames, outcome, summary, tmp_path)


def check_candump(rig, frames, outcome, summary, tmp_path):  # type: ignore[no-untyped-def]
    """Decode every recorded frame with cantools from ``hil drives dbc``'s DBC of the rig."""
    import cantools

    dbc = tmp_path / "rig.dbc"
    done = subprocess.run(
        [sys.executable, "-m", "hil", "drives", "dbc", "--rig", rig.path.as_posix(), "--out", str(dbc)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    if done.returncode != 0:  # `hil drives dbc` not hooked into `hil drives` yet: the module itself
        from drivers.cia402.dbc import rig_dbc

        dbc.write_text(rig_dbc(rig))
    db = cantools.database.load_file(str(dbc), strict=True)
    decoded = [
        (m.arbitration_id, db.decode_message(m.arbitration_id, m.data, scaling=False, decode_choices=False))
        for m in frames
    ]  # every frame is in the DBC, of its length: none raises
    names = {db.get_message_by_frame_id(i).name for i, _ in decoded}
    assert {
        "NMT",
        "SYNC",
        "SDO_RX_joint1",
        "SDO_TX_joint1",
        "HEARTBEAT_Controller",
        "HEARTBEAT_joint2",
        "RPDO1_joint1",
        "TPDO1_joint2",
    } <= names, names
    syncs = sum(i == rig.drive.settings.sync_cob_id for i, _ in decoded)
    cycles = len(outcome.run.time_s)
    for j, joint in enumerate(rig.joints):
        n = joint.node_id
        per_nm = 1000.0 / (joint.gear_ratio * rig.drive.settings.joints[j].rated_torque_nm)
        permille = [d["target_torque"] for i, d in decoded if i == 0x200 + n]
        assert permille[:cycles] == [round(joint.direction * tau * per_nm) for tau in outcome.run.torque_nm[:, j]]
        assert set(permille[cycles:]) == {0}  # zero() at the end
        positions = [d["position_actual"] for i, d in decoded if i == 0x180 + n]
        assert len(positions) == syncs  # one TPDO1 per SYNC, none lost by the recorder
        assert [joint.joint_rad(c - joint.home_count) for c in positions[:cycles]] == list(outcome.run.q_rad[:, j])
        assert positions[-1] == int(joint.counts_from_home(summary["q_rad"][j])) + joint.home_count
        states = [d["nmt_state"] for i, d in decoded if i == 0x700 + n]
        assert states[0] == 0 and 5 in states  # boot-up, then operational
    print(f"candump: {len(frames)} frames decoded by cantools, {syncs} SYNCs, {len(names)} kinds of frame")


#: The kernel-SYNC run: a 10-Hz SCARA (Python under TCG cannot keep 1 kHz, and the emulator
#: answers a SYNC in tens of ms there; only the mechanism is checked here, not its timing), a
#: soft PD that is stable at that rate, 2 s of the task.
KERNEL_PERIOD_S = 0.1
KERNEL_DURATION_S = 2.0
SOFT_PD = (
    'name = "pd-soft"\nlaw = "pd"\nrobot = "scara"\ndescription = "soft PD, stable at 10 Hz"\n'
    "[gains]\nkp_n_per_m = 500.0\nkd_ns_per_m = 5.0\n"
)


def test_sync_from_the_kernels_broadcast_manager_runs_the_loop_and_stops_with_it(tmp_path):
    """Realtime over vcan0 with ``sync_source = "kernel"``: the SYNCs come one per period from
    the broadcast manager, the loop completes on their TPDOs, and the periodic task is gone
    before the drives are disabled (no SYNC after zero()'s own)."""
    rig_path = vm_rig(
        "scara-cia402",
        tmp_path,
        timing="realtime",
        period_s=KERNEL_PERIOD_S,
        watchdog_s=2.0,
        controller_heartbeat_s=0.1,
        encoder_deadline_s=0.8 * KERNEL_PERIOD_S,
        frozen_window_s=2 * KERNEL_PERIOD_S,
    )
    text = rig_path.read_text().replace("sync_cob_id = 0x80", 'sync_cob_id = 0x80\nsync_source = "kernel"')
    # the supervisor's per-period jump limit (50 rad/s at 1 kHz) is 0.5 rad/s at 10 Hz: keep it at 10 rad/s
    text = re.sub(r"^encoder_jump_rad = .*$", "encoder_jump_rad = [1.0, 1.0]", text, flags=re.MULTILINE)
    rig_path.write_text(text)
    law = tmp_path / "pd-soft.toml"
    law.write_text(SOFT_PD)
    candump = Candump(tmp_path / "bus.log")
    try:
        emulator = start_emulator(rig_path, "--realtime")
        try:
            done = subprocess.run(
                [
                    sys.executable,
                    "-m",
                    "hil",
                    "run",
                    "--rig",
                    str(rig_path),
                    "--controller",
                    str(law),
                    "--can",
                    CAN_SPEC,
                    "--realtime",
                    "--rt-priority",
                    "0",
                    "--duration",
                    str(KERNEL_DURATION_S),
                    "--json",
                ],
                capture_output=True,
                text=True,
                timeout=900,
            )
            ended = time.time()
            time.sleep(20 * KERNEL_PERIOD_S)  # a periodic task left running would show now
        finally:
            summary = stop(emulator)
    finally:
        frames = candump.close()
    ids = [m.arbitration_id for m in frames]  # type: ignore[attr-defined]
    stamps = [m.timestamp for m in frames]  # type: ignore[attr-defined]
    cyclic = [(f"{t - stamps[0]:.3f}", hex(i)) for i, t in zip(ids, stamps) if i in (0x080, 0x181, 0x182, 0x201)]
    result = json.loads(done.stdout) if done.stdout.strip() else {}
    loop = {
        key: result.get(key)
        for key in (
            "cycles",
            "encoder_misses",
            "rejected_frames",
            "deadline_misses",
            "lateness_us_max",
            "latency_us_max",
        )
    }
    assert done.returncode == 0, f"{done.stderr}; {loop}; SYNC/TPDO1/RPDO1 on the bus [s, id]: {cyclic[:60]}"
    cycles = round(KERNEL_DURATION_S / KERNEL_PERIOD_S)
    assert result["cycles"] == cycles and result["stop_reason"] is None, result["stop_reason"]
    assert [d["state"] for d in summary["drives"]] == ["switch on disabled"] * 2  # type: ignore[index]
    last_rpdo = max(k for k, i in enumerate(ids) if i == 0x201)  # zero()'s
    disable = next(k for k in range(last_rpdo, len(ids)) if ids[k] == 0x601)  # the SDO "disable voltage"
    kernel = [stamps[k] for k in range(last_rpdo) if ids[k] == 0x080]  # the first is read()'s own
    assert cycles <= len(kernel) <= cycles + 2, len(kernel)  # one per cycle (started at the first, stopped at zero)
    spacing = statistics.median(b - a for a, b in zip(kernel, kernel[1:]))
    assert abs(spacing - KERNEL_PERIOD_S) < 0.2 * KERNEL_PERIOD_S, spacing  # the broadcast manager's period
    assert [k for k in range(last_rpdo, disable) if ids[k] == 0x080] != []  # zero()'s own SYNC
    assert [k for k in range(disable, len(ids)) if ids[k] == 0x080] == []  # the task was stopped
    assert not [t for i, t in zip(ids, stamps) if i == 0x080 and t > ended]  # none after the process ended
    tpdos = sum(i == 0x181 for i in ids[:last_rpdo])
    assert tpdos >= len(kernel) - 1  # the drives answered the kernel's SYNCs
    print(
        f"kernel SYNC: {len(kernel)} SYNCs for {cycles} cycles, median spacing {1e3 * spacing:.2f} ms "
        f"(period {1e3 * KERNEL_PERIOD_S:g} ms), {tpdos} TPDO1s of node 1, encoder misses {result['encoder_misses']}, "
        f"{stamps[-1] - stamps[disable]:.2f} s of bus after the disable without a SYNC; loop {loop}"
    )
