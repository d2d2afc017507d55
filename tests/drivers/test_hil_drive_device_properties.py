"""Properties of the emulated drive's receive path (``EmulatedDrive.on_current_cmd`` and
``on_drive_control``): any payload at any time, interleaved with watchdog checks and SYNCs,
never raises; a bad frame is counted once under its kind and changes nothing else; and the
drive follows its documented state machine (``drivers/hil_drive_device.py``), which a small
reference model here restates.

A few hundred examples by default, 10 000 with ``pytest -m long`` (``property_settings``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st

from drivers.crc import crc8
from drivers.hil_drive_device import WATCHDOG_SLACK_S, EmulatedDrive
from drivers.protocol import (
    FRAME_ERROR_KINDS,
    ControlCommand,
    DriveState,
    FaultCode,
    FrameError,
    NodeCodec,
    alive_accepted,
)
from drivers.rig import JointDrive, load_rig

WATCHDOG_S = 0.020


@pytest.fixture(scope="module")
def joints() -> tuple[JointDrive, ...]:
    return load_rig("scara").joints


def _sign(can_id: int, body: bytes) -> bytes:
    return body + bytes((crc8(can_id.to_bytes(2, "little") + body),))


@st.composite
def payloads(draw: st.DrawFn, codec: NodeCodec, kind: str) -> bytes:
    """Payloads for ``kind`` (``cmd`` or ``ctl``) of ``codec``'s node: arbitrary bytes, bodies
    with a good CRC, valid frames (any current, any alive counter, any command byte) and valid
    frames of another node."""
    can_id = codec.current_cmd_id if kind == "cmd" else codec.drive_control_id
    length = 4 if kind == "cmd" else 2
    choice = draw(st.integers(0, 5))
    if choice == 0:
        return draw(st.binary(max_size=16))
    if choice == 1:
        return _sign(can_id, draw(st.binary(min_size=length - 1, max_size=length - 1)))
    if choice == 2:  # another node's frame: a CRC error here
        other = NodeCodec(codec.node % 127 + 1)
        if kind == "cmd":
            return other.encode_current_cmd(draw(st.integers(-32767, 32767)) * 1e-3, draw(st.integers(0, 15)))
        return other.encode_drive_control(draw(st.sampled_from(list(ControlCommand))))
    if kind == "cmd":
        return codec.encode_current_cmd(draw(st.integers(-32767, 32767)) * 1e-3, draw(st.integers(0, 15)))
    return codec.encode_drive_control(draw(st.sampled_from(list(ControlCommand))))


@st.composite
def operations(draw: st.DrawFn, codec: NodeCodec) -> list[tuple[str, Any, float]]:
    """A session: (``cmd`` | ``ctl`` | ``watchdog`` | ``sync``, argument, seconds since the last)."""
    ops = []
    for _ in range(draw(st.integers(1, 30))):
        kind = draw(st.sampled_from(["cmd", "cmd", "ctl", "ctl", "watchdog", "sync"]))
        dt = draw(st.sampled_from([0.0, 0.001, 0.001, 0.005, 0.019, 0.020, 0.021, 0.5]))
        if kind in ("cmd", "ctl"):
            arg: Any = draw(payloads(codec, kind))
        elif kind == "sync":
            arg = (draw(st.floats(-10.0, 10.0)), draw(st.integers(0, 255)))
        else:
            arg = None
        ops.append((kind, arg, dt))
    return ops


@dataclass
class Model:
    """The drive's documented behaviour, restated (times on one clock)."""

    limit_a: float
    state: DriveState = DriveState.DISABLED
    fault: FaultCode = FaultCode.NONE
    current_a: float = 0.0
    last_alive: int | None = None
    fed_s: float = 0.0
    refused: int = 0

    def enter(self, state: DriveState, fault: FaultCode) -> None:
        self.state, self.fault, self.current_a = state, fault, 0.0

    def control(self, command: ControlCommand, now_s: float) -> bool:
        enabled, faulted = self.state is DriveState.ENABLED, self.state is DriveState.FAULT
        if command is ControlCommand.ENABLE:
            if faulted:
                self.refused += 1
                return True
            if enabled:
                return False
            self.enter(DriveState.ENABLED, FaultCode.NONE)
            self.last_alive, self.fed_s = None, now_s
            return True
        if command is ControlCommand.DISABLE:
            if enabled:
                self.enter(DriveState.DISABLED, FaultCode.NONE)
            return enabled
        if command is ControlCommand.CLEAR_FAULT:
            if faulted:
                self.enter(DriveState.DISABLED, FaultCode.NONE)
            return faulted
        if faulted:  # quick-stop keeps the first fault code
            return False
        self.enter(DriveState.FAULT, FaultCode.QUICK_STOP)
        return True

    def command(self, current_a: float, alive: int, now_s: float) -> str | None:
        verdict = alive_accepted(self.last_alive, alive)
        if verdict is not None:
            return verdict
        self.last_alive = alive
        if self.state is DriveState.ENABLED:
            self.current_a = max(-self.limit_a, min(self.limit_a, current_a))
            self.fed_s = now_s
        return None

    def watchdog(self, now_s: float) -> bool:
        if self.state is DriveState.ENABLED and now_s - self.fed_s >= WATCHDOG_S - WATCHDOG_SLACK_S:
            self.enter(DriveState.FAULT, FaultCode.WATCHDOG)
            return True
        return False


def _take_frame(drive: EmulatedDrive, model: Model, codec: NodeCodec, kind: str, payload: bytes, now: float) -> str:
    """Give a CURRENT_CMD (``cmd``) or DRIVE_CONTROL (``ctl``) payload to the drive and to the
    model; the drive must take or refuse it as the model does, counting a refusal once under
    the decoder's kind. Returns what the frame reached (its error kind, or ``<kind> taken``)."""
    rejected = dict(drive.rejected)
    decode = codec.decode_current_cmd if kind == "cmd" else codec.decode_drive_control
    try:
        decoded = decode(payload)
    except FrameError as error:
        expected_kind: str | None = error.kind
    else:
        expected_kind = None
    if kind == "cmd":
        accepted = drive.on_current_cmd(payload, now)
        if expected_kind is None:
            expected_kind = model.command(decoded.current_a, decoded.alive, now)
        assert accepted == (expected_kind is None)
    else:
        needs_status = drive.on_drive_control(payload, now)
        assert needs_status == (expected_kind is None and model.control(decoded, now))
    counted = {k: drive.rejected[k] - rejected[k] for k in FRAME_ERROR_KINDS}
    assert counted == {k: int(k == expected_kind) for k in FRAME_ERROR_KINDS}
    return expected_kind or f"{kind} taken"


def _assert_drive_is_model(drive: EmulatedDrive, model: Model, codec: NodeCodec, joint: JointDrive) -> set[str]:
    """The drive's state, fault, current and STATUS agree with the model's and with each other.
    Returns what the drive is in (its state or fault, ``current``, ``refused``)."""
    assert set(drive.rejected) == set(FRAME_ERROR_KINDS)
    assert (drive.state, drive.fault, drive.refused_commands) == (model.state, model.fault, model.refused)
    assert drive.current_a == pytest.approx(model.current_a, abs=1e-12)
    assert abs(drive.current_a) <= joint.current_limit_a
    assert drive.torque_nm == joint.torque_nm(drive.current_a)
    assert (drive.fault is FaultCode.NONE) == (drive.state is not DriveState.FAULT)
    assert drive.state is DriveState.ENABLED or drive.current_a == 0.0
    status = codec.decode_status(drive.status_payload())  # always encodable
    assert (status.state, status.fault) == (drive.state, drive.fault)
    assert status.rejected_frames == min(255, drive.rejected_total)
    reached = {drive.fault.name if drive.fault is not FaultCode.NONE else drive.state.name}
    if drive.current_a:
        reached.add("current")
    if drive.refused_commands:
        reached.add("refused")
    return reached


def test_any_payload_at_any_time_follows_the_state_machine(property_settings, joints):
    seen: set[str] = set()  # what the sessions reached: the property is only as good as they are

    @property_settings
    @given(data=st.data(), start_s=st.floats(0.0, 1e6))
    def check(data: st.DataObject, start_s: float) -> None:
        joint = data.draw(st.sampled_from(joints))
        codec = NodeCodec(joint.node_id)
        ops = data.draw(operations(codec))
        drive = EmulatedDrive(joint, 0xBEEF, WATCHDOG_S)
        model = Model(joint.current_limit_a)
        now = start_s
        for kind, arg, dt in ops:
            now += dt
            if kind == "watchdog":
                assert drive.check_watchdog(now) == model.watchdog(now)
            elif kind == "sync":
                payload = drive.on_sync(*arg)
                assert codec.decode_encoder(payload).sync_counter == arg[1]
            else:
                seen.add(_take_frame(drive, model, codec, kind, arg, now))
            seen.update(_assert_drive_is_model(drive, model, codec, joint))

    check()
    assert seen >= {
        "dlc",
        "crc",
        "value",
        "stale",
        "repeated",
        "cmd taken",
        "ctl taken",
        "DISABLED",
        "ENABLED",
        "WATCHDOG",
        "QUICK_STOP",
        "current",
        "refused",
    }, seen
