"""The emulated drive alone: state machine, watchdog, clipping, encoder and STATUS payloads.

Times are passed in [s]; no bus and no clock. Payloads are built with the controller's codec.
"""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from drivers.hil_drive_device import EmulatedDrive
from drivers.protocol import (
    ENCODER_MODULUS,
    ControlCommand,
    DriveState,
    EncoderStatus,
    FaultCode,
    NodeCodec,
)
from drivers.rig import JointDrive, Rig, load_rig

ENABLE, DISABLE, CLEAR, QUICK = (
    ControlCommand.ENABLE,
    ControlCommand.DISABLE,
    ControlCommand.CLEAR_FAULT,
    ControlCommand.QUICK_STOP,
)
WATCHDOG_S = 0.020


@pytest.fixture(scope="module")
def rig() -> Rig:
    return load_rig("scara")


def make(joint: JointDrive, crc: int = 0xBEEF) -> tuple[EmulatedDrive, NodeCodec]:
    return EmulatedDrive(joint, crc, WATCHDOG_S), NodeCodec(joint.node_id)


def control(drive: EmulatedDrive, codec: NodeCodec, command: ControlCommand, now_s: float = 0.0) -> bool:
    return drive.on_drive_control(codec.encode_drive_control(command), now_s)


def command(drive: EmulatedDrive, codec: NodeCodec, current_a: float, alive: int, now_s: float) -> bool:
    return drive.on_current_cmd(codec.encode_current_cmd(current_a, alive), now_s)


def status(drive: EmulatedDrive, codec: NodeCodec):  # type: ignore[no-untyped-def]
    return codec.decode_status(drive.status_payload())


# -- state machine ---------------------------------------------------------------------------


def test_starts_disabled_with_zero_current_and_reports_its_config_crc(rig):
    drive, codec = make(rig.joints[0], rig.config_crc(rig.joints[0]))
    frame = status(drive, codec)
    assert (frame.state, frame.fault, frame.current_a) == (DriveState.DISABLED, FaultCode.NONE, 0.0)
    assert frame.config_crc == rig.config_crc(rig.joints[0]) and frame.rejected_frames == 0
    assert drive.torque_nm == 0.0 and drive.watchdog_deadline_s is None


@pytest.mark.parametrize(
    "path, state, fault, changes",
    [
        ([ENABLE], DriveState.ENABLED, FaultCode.NONE, [True]),
        ([ENABLE, ENABLE], DriveState.ENABLED, FaultCode.NONE, [True, False]),
        ([ENABLE, DISABLE], DriveState.DISABLED, FaultCode.NONE, [True, True]),
        ([DISABLE], DriveState.DISABLED, FaultCode.NONE, [False]),
        ([CLEAR], DriveState.DISABLED, FaultCode.NONE, [False]),
        ([QUICK], DriveState.FAULT, FaultCode.QUICK_STOP, [True]),
        ([ENABLE, QUICK], DriveState.FAULT, FaultCode.QUICK_STOP, [True, True]),
        ([ENABLE, QUICK, DISABLE], DriveState.FAULT, FaultCode.QUICK_STOP, [True, True, False]),
        ([ENABLE, QUICK, QUICK], DriveState.FAULT, FaultCode.QUICK_STOP, [True, True, False]),
        ([ENABLE, QUICK, CLEAR], DriveState.DISABLED, FaultCode.NONE, [True, True, True]),
        ([ENABLE, QUICK, CLEAR, ENABLE], DriveState.ENABLED, FaultCode.NONE, [True, True, True, True]),
    ],
)
def test_state_machine(rig, path, state, fault, changes):
    drive, codec = make(rig.joints[0])
    assert [control(drive, codec, c) for c in path] == changes
    assert (drive.state, drive.fault) == (state, fault)
    assert drive.refused_commands == 0


def test_enable_in_fault_is_refused_counted_and_asks_for_a_status(rig):
    drive, codec = make(rig.joints[0])
    control(drive, codec, ENABLE)
    assert command(drive, codec, 1.0, 0, 0.0)
    assert drive.check_watchdog(WATCHDOG_S)
    assert control(drive, codec, ENABLE, 1.0) is True  # a STATUS must follow
    assert (drive.state, drive.fault, drive.refused_commands) == (DriveState.FAULT, FaultCode.WATCHDOG, 1)
    frame = status(drive, codec)
    assert (frame.state, frame.fault, frame.current_a) == (DriveState.FAULT, FaultCode.WATCHDOG, 0.0)


def test_disable_and_quick_stop_zero_the_current(rig):
    for stop, state in ((DISABLE, DriveState.DISABLED), (QUICK, DriveState.FAULT)):
        drive, codec = make(rig.joints[0])
        control(drive, codec, ENABLE)
        command(drive, codec, 2.5, 1, 0.001)
        assert drive.current_a == 2.5 and drive.torque_nm == pytest.approx(2.5 * 0.2 * 100.0)
        control(drive, codec, stop, 0.002)
        assert (drive.state, drive.current_a, drive.torque_nm) == (state, 0.0, 0.0)


# -- current commands ------------------------------------------------------------------------


def test_valid_command_while_disabled_sets_no_current_but_counts_for_the_alive_counter(rig):
    drive, codec = make(rig.joints[0])
    assert command(drive, codec, 3.0, 5, 0.0) is True
    assert drive.current_a == 0.0 and drive.torque_nm == 0.0
    assert command(drive, codec, 3.0, 5, 0.001) is False  # the counter 5 was taken
    assert drive.rejected["repeated"] == 1


def test_enable_resets_the_alive_expectation_and_zeroes_the_current(rig):
    drive, codec = make(rig.joints[0])
    control(drive, codec, ENABLE)
    assert command(drive, codec, 1.0, 7, 0.001)
    control(drive, codec, DISABLE, 0.002)
    control(drive, codec, ENABLE, 0.003)
    assert drive.current_a == 0.0
    assert command(drive, codec, 1.5, 7, 0.004) is True  # the same counter is fine after enable
    assert drive.current_a == 1.5 and drive.rejected_total == 0


@pytest.mark.parametrize(
    "index, demand_a, applied_a, torque_nm",
    [
        (0, 20.0, 16.65, 333.0),  # joint 1: 16.65 A · 0.2 N·m/A · 100
        (0, -20.0, -16.65, -333.0),
        (0, 16.65, 16.65, 333.0),  # at the limit exactly: not limited
        (1, 10.0, 7.85, -157.0),  # joint 2: limit 7.85 A, motor mounted the other way round
        (1, 1.0, 1.0, -20.0),
    ],
)
def test_current_is_clipped_at_the_limit_and_flagged(rig, index, demand_a, applied_a, torque_nm):
    drive, codec = make(rig.joints[index])
    control(drive, codec, ENABLE)
    command(drive, codec, demand_a, 0, 0.0)
    assert drive.current_a == applied_a
    assert drive.torque_nm == pytest.approx(torque_nm, rel=1e-12)
    limited = abs(demand_a) > abs(applied_a)
    assert drive.current_limited is limited
    assert bool(drive.encoder_status() & EncoderStatus.CURRENT_LIMITED) is limited
    assert status(drive, codec).current_a == pytest.approx(applied_a, abs=5e-4)  # 1 mA per bit


def _bad_payloads(codec: NodeCodec, alive: int) -> dict[str, bytes]:
    good = codec.encode_current_cmd(1.0, alive)
    return {
        "crc": good[:3] + bytes((good[3] ^ 0x01,)),
        "dlc": good[:3],
        "value": _with_crc(codec, bytes((good[0], good[1], good[2] | 0x10))),
        "repeated": codec.encode_current_cmd(2.0, alive - 1),  # the last accepted counter again
        "stale": codec.encode_current_cmd(2.0, alive - 3),
        "foreign": NodeCodec(codec.node + 1).encode_current_cmd(2.0, alive),  # another node's CRC
    }


def _with_crc(codec: NodeCodec, body: bytes) -> bytes:
    from drivers.crc import CRC8_XOR_OUT, crc8_register, id_register

    return body + bytes((crc8_register(body, id_register(codec.current_cmd_id)) ^ CRC8_XOR_OUT,))


@pytest.mark.parametrize("kind", ["crc", "dlc", "value", "repeated", "stale", "foreign"])
def test_bad_command_frames_are_counted_and_not_acted_on(rig, kind):
    drive, codec = make(rig.joints[0])
    control(drive, codec, ENABLE)
    command(drive, codec, 1.0, 4, 0.0)
    bad = _bad_payloads(codec, 5)[kind]
    assert drive.on_current_cmd(bad, 0.001) is False
    counted = "crc" if kind == "foreign" else kind
    assert drive.rejected[counted] == 1 and drive.rejected_total == 1
    assert drive.current_a == 1.0
    assert status(drive, codec).rejected_frames == 1


def test_rejected_total_saturates_at_255_in_status(rig):
    drive, codec = make(rig.joints[0])
    for _ in range(300):
        drive.on_current_cmd(b"\x00", 0.0)
    assert drive.rejected["dlc"] == 300 and status(drive, codec).rejected_frames == 255


def test_bad_drive_control_frames_are_counted_and_not_acted_on(rig):
    drive, codec = make(rig.joints[0])
    good = codec.encode_drive_control(ENABLE)
    assert drive.on_drive_control(good[:1] + bytes((good[1] ^ 0xFF,)), 0.0) is False
    assert drive.on_drive_control(good + b"\x00", 0.0) is False
    from drivers.crc import CRC8_XOR_OUT, crc8_register, id_register

    unknown = bytes((9, crc8_register(b"\x09", id_register(codec.drive_control_id)) ^ CRC8_XOR_OUT))
    assert drive.on_drive_control(unknown, 0.0) is False
    assert drive.state is DriveState.DISABLED
    assert (drive.rejected["crc"], drive.rejected["dlc"], drive.rejected["value"]) == (1, 1, 1)


# -- watchdog --------------------------------------------------------------------------------


def test_watchdog_trips_after_watchdog_s_without_a_valid_command(rig):
    drive, codec = make(rig.joints[0])
    control(drive, codec, ENABLE, 10.0)
    assert drive.watchdog_deadline_s == pytest.approx(10.020)
    command(drive, codec, 2.0, 0, 10.005)
    assert drive.watchdog_deadline_s == pytest.approx(10.025)
    assert drive.check_watchdog(10.0249) is False and drive.state is DriveState.ENABLED
    assert drive.check_watchdog(10.025) is True
    assert (drive.state, drive.fault, drive.current_a, drive.torque_nm) == (
        DriveState.FAULT,
        FaultCode.WATCHDOG,
        0.0,
        0.0,
    )
    assert drive.check_watchdog(11.0) is False  # trips once


def test_watchdog_runs_on_plant_time_too():
    rig = load_rig("scara")
    drive, codec = make(rig.joints[0])
    drive.on_drive_control(codec.encode_drive_control(ENABLE), 0.0, plant_s=0.003)
    # 0.023 - 0.003 is 0.019999999999999997 in floating point: still 20 ms.
    assert drive.check_watchdog(0.0, plant_s=22 * 0.001) is False
    assert drive.check_watchdog(0.0, plant_s=23 * 0.001) is True


def test_watchdog_is_not_fed_by_bad_frames_or_other_commands(rig):
    drive, codec = make(rig.joints[0])
    control(drive, codec, ENABLE, 0.0)
    command(drive, codec, 1.0, 0, 0.0)
    t = 0.0
    for payload in _bad_payloads(codec, 1).values():
        t += 0.002
        drive.on_current_cmd(payload, t)
        control(drive, codec, ENABLE, t)  # enable while enabled: no effect, no feeding
        assert drive.check_watchdog(t) is False
    assert drive.check_watchdog(0.0199) is False
    assert drive.check_watchdog(0.020) is True
    assert drive.rejected_total == 6


def test_recovery_from_a_watchdog_trip_needs_clear_fault_then_enable(rig):
    drive, codec = make(rig.joints[0])
    control(drive, codec, ENABLE, 0.0)
    assert drive.check_watchdog(0.020)
    assert command(drive, codec, 1.0, 0, 0.021) is True  # valid, but no current in FAULT
    assert drive.current_a == 0.0 and drive.state is DriveState.FAULT
    control(drive, codec, DISABLE, 0.022)
    control(drive, codec, ENABLE, 0.023)
    assert drive.state is DriveState.FAULT and drive.refused_commands == 1
    assert control(drive, codec, CLEAR, 0.024) and drive.state is DriveState.DISABLED
    assert drive.fault is FaultCode.NONE
    assert control(drive, codec, ENABLE, 0.025) and drive.state is DriveState.ENABLED
    assert command(drive, codec, 1.0, 1, 0.026) and drive.current_a == 1.0
    assert drive.check_watchdog(0.045) is False and drive.check_watchdog(0.046) is True


# -- encoder ---------------------------------------------------------------------------------


def test_encoder_quantises_down_from_home_with_the_direction_sign(rig):
    j1, j2 = rig.joints
    d1, _ = make(j1)
    d2, _ = make(j2)
    cpr = j1.counts_per_rad  # 4096 · 100 / 2π = 65 189.86 counts per rad
    assert cpr == pytest.approx(65189.8647, abs=1e-3)
    assert d1.encoder_count(10.7 / cpr) == 10
    assert d1.encoder_count(1.0) == 65189
    assert d2.encoder_count(1.0) == ENCODER_MODULUS - 65190  # −65 189.86 floors to −65 190
    assert d1.encoder_count(-0.3 / cpr) == ENCODER_MODULUS - 1  # wraps below zero
    assert d1.encoder_count(0.0, noise_counts=2.6) == 2
    assert d1.encoder_count(0.0, noise_counts=-0.4) == ENCODER_MODULUS - 1


def test_encoder_starts_at_home_count_and_wraps_modulo_2_24(rig):
    joint = replace(rig.joints[0], home_count=ENCODER_MODULUS - 100)
    drive, codec = make(joint)
    assert drive.encoder_count(0.0) == ENCODER_MODULUS - 100
    q = 250.5 / joint.counts_per_rad
    assert drive.encoder_count(q) == 150  # (250 + 2**24 − 100) mod 2**24
    frame = codec.decode_encoder(drive.on_sync(q, 42))
    assert (frame.count, frame.sync_counter) == (150, 42)
    assert joint.joint_rad(frame.count - joint.home_count + ENCODER_MODULUS) == pytest.approx(
        q, abs=1 / joint.counts_per_rad
    )


def test_encoder_status_bits_and_command_staleness(rig):
    drive, codec = make(rig.joints[0])
    stale, enabled, fault = EncoderStatus.COMMAND_STALE, EncoderStatus.ENABLED, EncoderStatus.FAULT
    assert codec.decode_encoder(drive.on_sync(0.0, 0)).status == stale
    control(drive, codec, ENABLE)
    command(drive, codec, 1.0, 0, 0.0)
    assert codec.decode_encoder(drive.on_sync(0.0, 1)).status == enabled  # fresh command
    assert codec.decode_encoder(drive.on_sync(0.0, 2)).status == enabled | stale  # none since
    command(drive, codec, 30.0, 1, 0.001)
    bits = codec.decode_encoder(drive.on_sync(0.0, 3)).status
    assert bits == enabled | EncoderStatus.CURRENT_LIMITED
    control(drive, codec, QUICK)
    assert codec.decode_encoder(drive.on_sync(0.0, 4)).status == fault | stale
    assert math.isclose(drive.current_a, 0.0)
