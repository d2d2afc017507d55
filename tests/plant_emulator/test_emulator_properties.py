"""Properties of the emulator service's receive path (``Emulator.handle``): whatever arrives on
its bus (any 11- or 29-bit id, error and remote flags, any data, valid and broken SYNCs and
commands) at whatever time, it never raises, counts each bad frame once (for the bus, or for
the drive addressed) under a kind of ``FRAME_ERROR_KINDS``, keeps its arm state finite and its
currents within the drives' limits, and its summary stays JSON.

The emulator runs on python-can's virtual bus (a channel of its own, no other node) with a fake
clock. A few hundred examples by default, 10 000 with ``pytest -m long`` (``property_settings``).
"""

from __future__ import annotations

import itertools
import json
import math
from typing import Any

import can
import pytest
from helpers import FakeClock
from hypothesis import given
from hypothesis import strategies as st

from drivers.crc import crc8
from drivers.protocol import FRAME_ERROR_KINDS, ControlCommand, DriveState, FunctionCode, NodeCodec, frame_id
from drivers.rig import Rig, load_rig
from hil_common.robots import Robot, load_robot
from plant_emulator.emulator import Emulator

_channels = itertools.count()
Q0 = (0.5, -1.0)


@pytest.fixture(scope="module")
def bus() -> Any:
    bus = can.Bus(interface="virtual", channel=f"test-emulator-properties-{next(_channels)}")
    yield bus
    bus.shutdown()


@pytest.fixture(scope="module")
def robot() -> Robot:
    return load_robot("scara")


@pytest.fixture(scope="module")
def setups() -> list[tuple[Rig, str]]:
    """The SCARA rig in either timing, and with ideal sensors (VELOCITY frames out)."""
    rig = load_rig("scara")
    return [(rig, "lockstep"), (rig, "realtime"), (rig.with_ideal_sensors(Q0), "lockstep")]


def _sign(can_id: int, body: bytes) -> bytes:
    return body + bytes((crc8(can_id.to_bytes(2, "little") + body),))


@st.composite
def messages(draw: st.DrawFn) -> can.Message:
    """What a bus can deliver to the emulator, weighted towards frames that pass the first checks."""
    choice = draw(st.integers(0, 10))
    codec = NodeCodec(draw(st.sampled_from((1, 2, 3))))  # the rig's drives and a node it lacks
    if choice <= 1:
        can_id, data = frame_id(FunctionCode.SYNC, 0), draw(st.binary(min_size=1, max_size=1) | st.binary(max_size=9))
    elif choice <= 3:
        can_id = codec.current_cmd_id
        data = codec.encode_current_cmd(draw(st.integers(-32767, 32767)) * 1e-3, draw(st.integers(0, 15)))
    elif choice == 4:
        can_id = codec.drive_control_id
        data = codec.encode_drive_control(draw(st.sampled_from(list(ControlCommand))))
    elif choice == 5:
        can_id = draw(st.sampled_from((codec.current_cmd_id, codec.drive_control_id)))
        length = 4 if can_id == codec.current_cmd_id else 2
        data = _sign(can_id, draw(st.binary(min_size=length - 1, max_size=length - 1)))
    elif choice == 6:  # node 1's frame under node 2's id or the other way round: a bad CRC
        other = NodeCodec(3 - codec.node) if codec.node < 3 else NodeCodec(1)
        can_id = codec.current_cmd_id
        data = other.encode_current_cmd(draw(st.integers(-32767, 32767)) * 1e-3, draw(st.integers(0, 15)))
    else:
        can_id = draw(
            st.sampled_from((codec.current_cmd_id, codec.drive_control_id, codec.encoder_id, codec.status_id, 0x080))
            | st.integers(0, 0x7FF)
            | st.integers(0, 2**29 - 1)
        )
        data = draw(st.binary(max_size=16))
    flags = draw(st.sampled_from(["plain"] * 7 + ["extended", "error", "remote"]))
    return can.Message(
        arbitration_id=can_id,
        is_extended_id=flags == "extended" or can_id > 0x7FF,
        is_error_frame=flags == "error",
        is_remote_frame=flags == "remote",
        data=data,
    )


def _rejected(emulator: Emulator) -> tuple[dict[str, int], list[dict[str, int]]]:
    summary = emulator.summary()
    return summary["bus_rejected_frames"], [drive["rejected_frames"] for drive in summary["drives"]]


def test_any_frame_at_any_time_is_handled_or_counted_once(property_settings, bus, robot, setups):
    seen: set[str] = set()  # what the frames reached: the property is only as good as they are

    @property_settings
    @given(
        setup=st.sampled_from(setups),
        frames=st.lists(
            st.tuples(messages(), st.sampled_from([0.0, 1e-4, 1e-3, 1e-3, 5e-3, 0.021])), min_size=1, max_size=30
        ),
    )
    def check(setup: tuple[Rig, str], frames: list[tuple[can.Message, float]]) -> None:
        rig, timing = setup
        routes = {frame_id(FunctionCode.SYNC, 0)} | {
            frame_id(code, j.node_id)
            for j in rig.joints
            for code in (FunctionCode.CURRENT_CMD, FunctionCode.DRIVE_CONTROL)
        }
        limits = [j.current_limit_a for j in rig.joints]
        clock = FakeClock()
        emulator = Emulator(rig, robot, bus, Q0, (0.0, 0.0), timing=timing, clock=clock)
        emulator.poll(0.0)
        for msg, dt in frames:
            clock.now_s += dt
            (bus_before, drives_before), syncs = _rejected(emulator), emulator.syncs
            emulator.handle(msg, clock.now_s)
            bus_after, drives_after = _rejected(emulator)
            counted = {k: bus_after[k] - bus_before[k] for k in FRAME_ERROR_KINDS}
            for before, after in zip(drives_before, drives_after):
                assert set(after) == set(FRAME_ERROR_KINDS)
                counted = {k: counted[k] + after[k] - before[k] for k in FRAME_ERROR_KINDS}
            assert all(n >= 0 for n in counted.values()) and sum(counted.values()) <= 1
            seen.update(k for k, n in counted.items() if n)
            seen.update(drive.state.name for drive in emulator.drives)
            if emulator.syncs > syncs:
                seen.add("sync")
            if msg.is_error_frame:
                assert counted["error-frame"] == 1
            elif msg.is_remote_frame:
                assert counted["remote"] == 1
            elif msg.is_extended_id or msg.arbitration_id not in routes:
                assert counted["unknown-id"] == 1
            elif msg.arbitration_id == FunctionCode.SYNC:  # taken, or refused (a bad length, say)
                assert emulator.syncs - syncs + sum(counted.values()) == 1
                assert counted["dlc"] == (len(msg.data) != 1)
            assert all(math.isfinite(v) for v in (*emulator.q_rad, *emulator.dq_rad_s, emulator.plant_time_s))
            for drive, limit in zip(emulator.drives, limits):
                assert abs(drive.current_a) <= limit
                assert drive.state is DriveState.ENABLED or drive.current_a == 0.0
        emulator.housekeeping(clock.now_s)
        json.dumps(emulator.summary(), allow_nan=False)

    check()
    # all of them in 10 000 random examples; in the default run's few hundred, which ones depends
    # on the order pytest runs the tests in (Hypothesis derives them from its state)
    if property_settings.max_examples >= 10_000:
        assert seen >= {*FRAME_ERROR_KINDS, "sync", "ENABLED", "FAULT"}, seen
    else:
        assert "sync" in seen and len(seen) >= 4, seen


def test_valid_commands_at_full_current_never_crash_an_ideal_sensor_emulator(bus, robot):
    rig = load_rig("scara").with_ideal_sensors(Q0)
    clock = FakeClock()
    emulator = Emulator(rig, robot, bus, Q0, (0.0, 0.0), timing="lockstep", clock=clock)
    codecs = [NodeCodec(j.node_id) for j in rig.joints]

    def send(can_id: int, data: bytes) -> None:
        emulator.handle(can.Message(arbitration_id=can_id, is_extended_id=False, data=data), clock.now_s)

    for codec in codecs:
        send(codec.drive_control_id, codec.encode_drive_control(ControlCommand.ENABLE))
    for cycle in range(400):  # 0.4 s of plant time at full current on both joints
        send(0x080, bytes((cycle % 256,)))
        for codec, joint in zip(codecs, rig.joints):
            send(codec.current_cmd_id, codec.encode_current_cmd(joint.current_limit_a, (cycle + 1) % 16))
        clock.now_s += 1e-4
    assert all(drive.state is DriveState.ENABLED for drive in emulator.drives)
