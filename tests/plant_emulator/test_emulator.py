"""The emulator service on python-can's virtual bus; the test is the controller node, sending
frames by hand with the controller's codec. Time is a fake monotonic clock that only moves when
the test says so, so every number below is exact."""

from __future__ import annotations

import itertools
import statistics
import time
from dataclasses import replace
from typing import Any, Callable, Iterator

import can
import pytest
from helpers import T0_S, ControllerEnd, FakeClock

from drivers.protocol import (
    ENCODER_MODULUS,
    ControlCommand,
    DriveState,
    EncoderFrame,
    EncoderStatus,
    FaultCode,
    FunctionCode,
    NodeCodec,
    StatusFrame,
    count_step,
    encode_sync,
)
from drivers.rig import Rig, load_rig
from hil_common.models.integrator import Rk4Integrator
from hil_common.robots import Robot, load_robot
from plant_emulator.emulator import Emulator

_CHANNELS = itertools.count()
Q0 = (0.5, -1.0)


class EmulatorUnderTest(ControllerEnd):
    """An emulator and the controller's end of the same virtual bus, the arm at rest at ``q0``."""

    def __init__(self, rig: Rig, robot: Robot, timing: str, q0: tuple[float, float] = Q0) -> None:
        super().__init__(rig, robot, q0, (0.0, 0.0), timing)

    def sync(self, counter: int) -> list[EncoderFrame]:
        self.send(FunctionCode.SYNC, encode_sync(counter))
        return self.encoders()

    def encoders(self) -> list[EncoderFrame]:
        return [
            c.decode_encoder(m.data) for m in self.frames() for c in self.codecs if m.arbitration_id == c.encoder_id
        ]

    def statuses(self) -> dict[int, StatusFrame]:
        return {
            c.node: c.decode_status(m.data)
            for m in self.frames()
            for c in self.codecs
            if m.arbitration_id == c.status_id
        }

    def torques(self, currents_a: tuple[float, float]) -> tuple[float, float]:
        return _torques(self.rig, self.robot, currents_a)


def _torques(rig: Rig, robot: Robot, currents_a: tuple[float, float]) -> tuple[float, float]:
    """The joint torques [N·m] the arm gets for commanded currents [A]: both limits applied."""
    lim1, lim2 = robot.torque_limit_nm
    j1, j2 = rig.joints
    c1 = max(-j1.current_limit_a, min(j1.current_limit_a, currents_a[0]))
    c2 = max(-j2.current_limit_a, min(j2.current_limit_a, currents_a[1]))
    return (max(-lim1, min(lim1, j1.torque_nm(c1))), max(-lim2, min(lim2, j2.torque_nm(c2))))


@pytest.fixture(scope="module")
def scara() -> tuple[Rig, Robot]:
    rig = load_rig("scara")
    return rig, load_robot(rig.robot)


@pytest.fixture
def emulator_end(scara: tuple[Rig, Robot]) -> Iterator[Callable[..., EmulatorUnderTest]]:
    made: list[EmulatorUnderTest] = []

    def make(timing: str = "lockstep", rig: Rig | None = None, q0: tuple[float, float] = Q0) -> EmulatorUnderTest:
        b = EmulatorUnderTest(rig or scara[0], scara[1], timing, q0)
        made.append(b)
        return b

    yield make
    for b in made:
        b.close()


def _hand(robot: Robot, q: Any, dq: Any, tau: tuple[float, float], steps: list[float]) -> tuple[Any, Any]:
    integrator = Rk4Integrator(robot.arm, robot.integrator_substeps)
    for dt in steps:
        q, dq = integrator.step(q, dq, tau, dt)
    return q, dq


# -- STATUS ----------------------------------------------------------------------------------


def test_first_poll_sends_every_drives_status_then_every_status_period(emulator_end):
    b = emulator_end()
    assert b.frames() == []  # constructing sends nothing
    b.emulator.poll(0.0)
    first = b.statuses()
    assert sorted(first) == [1, 2]
    for joint in b.rig.joints:
        frame = first[joint.node_id]
        assert (frame.state, frame.fault, frame.rejected_frames) == (DriveState.DISABLED, FaultCode.NONE, 0)
        assert frame.config_crc == b.rig.config_crc(joint)
    b.clock.advance(0.05)
    b.emulator.poll(0.0)
    assert b.frames() == []
    b.clock.advance(0.05)
    b.emulator.poll(0.0)
    assert sorted(b.statuses()) == [1, 2]
    b.clock.advance(1.0)  # a stall: one STATUS each, not ten, then the period again
    b.emulator.poll(0.0)
    assert sorted(b.statuses()) == [1, 2]
    b.clock.advance(0.099)
    b.emulator.poll(0.0)
    assert b.frames() == []


def test_state_changes_and_refused_enable_send_status_at_once(emulator_end):
    b = emulator_end()
    b.emulator.poll(0.0)
    b.frames()
    b.control(ControlCommand.ENABLE, 0)
    assert {n: s.state for n, s in b.statuses().items()} == {1: DriveState.ENABLED}
    b.control(ControlCommand.QUICK_STOP, 0)
    assert {n: (s.state, s.fault) for n, s in b.statuses().items()} == {1: (DriveState.FAULT, FaultCode.QUICK_STOP)}
    b.control(ControlCommand.ENABLE, 0)  # refused: STATUS still shows the fault
    assert {n: (s.state, s.fault) for n, s in b.statuses().items()} == {1: (DriveState.FAULT, FaultCode.QUICK_STOP)}
    b.control(ControlCommand.DISABLE, 1)  # no change, no STATUS
    assert b.frames() == []
    summary = b.emulator.summary()
    assert summary["refused_commands"] == 1 and summary["drives"][0]["refused_commands"] == 1
    assert summary["faults"] == [
        {
            "joint": "joint1",
            "node": 1,
            "fault": "quick_stop",
            "watchdog": False,
            "plant_time_s": 0.0,
            "monotonic_s": T0_S,
        }
    ]


# -- lockstep --------------------------------------------------------------------------------


def test_lockstep_equals_rk4_by_hand_under_a_constant_command(emulator_end):
    b = emulator_end()
    b.control(ControlCommand.ENABLE)
    b.frames()
    first = b.sync(0)  # plant time starts here, no integration
    drives = b.emulator.drives
    assert [f.count for f in first] == [drives[i].encoder_count(Q0[i]) for i in range(2)]
    assert b.emulator.q_rad == Q0 and b.emulator.plant_time_s == 0.0
    currents = (3.0, -2.0)
    q, dq = Q0, (0.0, 0.0)
    for k in range(1, 6):
        b.command(currents)
        frames = b.sync(k)
        q, dq = _hand(b.robot, q, dq, b.torques(currents), [b.rig.period_s])
        assert b.emulator.q_rad == q and b.emulator.dq_rad_s == dq  # bit for bit
        assert [f.count for f in frames] == [drives[i].encoder_count(q[i]) for i in range(2)]
        assert [f.sync_counter for f in frames] == [k, k]
        assert [f.status for f in frames] == [EncoderStatus.ENABLED] * 2
    assert b.emulator.plant_time_s == pytest.approx(0.005, abs=1e-15)
    assert b.emulator.syncs == 6
    assert q != Q0


def test_lockstep_plant_saturates_torque_at_the_robot_limits(emulator_end, scara):
    rig = scara[0]
    strong = replace(rig, joints=(replace(rig.joints[0], current_limit_a=30.0), rig.joints[1]))  # 600 N·m > 333
    b = emulator_end(rig=strong)
    b.control(ControlCommand.ENABLE)
    b.sync(0)
    b.command((30.0, 0.0))
    b.sync(1)
    q, _ = _hand(b.robot, Q0, (0.0, 0.0), (333.0, 0.0), [rig.period_s])
    assert b.emulator.drives[0].torque_nm == pytest.approx(600.0)
    assert b.emulator.q_rad == q


def test_lockstep_runs_are_deterministic(emulator_end, scara):
    rig = replace(scara[0], emulator=replace(scara[0].emulator, encoder_noise_counts=3.0, seed=11))
    runs = []
    for _ in range(2):
        b = emulator_end(rig=rig)
        b.control(ControlCommand.ENABLE)
        frames = b.sync(0)
        for k in range(1, 40):
            b.command((2.0 * (k % 3), -1.0))
            frames += b.sync(k)
        runs.append((frames, b.emulator.q_rad, b.emulator.dq_rad_s))
    assert runs[0] == runs[1] and len(runs[0][0]) == 80


def test_lockstep_watchdog_trips_on_plant_time_when_syncs_come_without_commands(emulator_end):
    b = emulator_end()
    b.control(ControlCommand.ENABLE)
    b.sync(0)
    b.command((1.0, 1.0))  # accepted at plant time 0
    seen = [{f.status for f in b.sync(k)} for k in range(1, 20)]
    assert seen[0] == {EncoderStatus.ENABLED}  # the command came after SYNC 0
    assert all(bits == {EncoderStatus.ENABLED | EncoderStatus.COMMAND_STALE} for bits in seen[1:])
    b.send(FunctionCode.SYNC, encode_sync(20))  # plant time 0.020: trip, STATUS before ENCODER
    frames = b.frames()
    codec = b.codecs[0]
    kinds = [m.arbitration_id for m in frames]
    assert kinds == [codec.status_id, b.codecs[1].status_id, codec.encoder_id, b.codecs[1].encoder_id]
    status = codec.decode_status(frames[0].data)
    assert (status.state, status.fault) == (DriveState.FAULT, FaultCode.WATCHDOG)
    assert codec.decode_encoder(frames[2].data).status == EncoderStatus.FAULT | EncoderStatus.COMMAND_STALE
    faults = b.emulator.summary()["faults"]
    assert [(f["node"], f["fault"], f["monotonic_s"]) for f in faults] == [(1, "watchdog", T0_S), (2, "watchdog", T0_S)]
    assert faults[0]["plant_time_s"] == pytest.approx(0.020, abs=1e-12)
    # The torque was held over [0, 0.020] and is zero from there on.
    q, dq = _hand(b.robot, Q0, (0.0, 0.0), b.torques((1.0, 1.0)), [0.001] * 20)
    assert b.emulator.q_rad == q
    b.sync(21)
    q, dq = _hand(b.robot, q, dq, (0.0, 0.0), [0.001])
    assert b.emulator.q_rad == q


def test_lockstep_watchdog_also_runs_on_the_wall_clock_with_its_own_limit(emulator_end):
    b = emulator_end()
    wall_s = b.emulator.rig.emulator.lockstep_wall_watchdog_s
    assert wall_s == 1.0 > b.emulator.rig.watchdog_s  # a busy host's stall is not a fault
    b.control(ControlCommand.ENABLE)
    b.command((1.0, 1.0))
    b.frames()
    b.clock.advance(wall_s - 0.0001)
    b.emulator.poll(0.0)  # periodic STATUS only, still enabled
    assert {n: (s.state, s.fault) for n, s in b.statuses().items()} == {
        n: (DriveState.ENABLED, FaultCode.NONE) for n in (1, 2)
    }
    b.clock.advance(0.0001)
    b.emulator.poll(0.0)
    assert {n: s.fault for n, s in b.statuses().items()} == {1: FaultCode.WATCHDOG, 2: FaultCode.WATCHDOG}
    assert b.emulator.summary()["faults"][0]["monotonic_s"] == pytest.approx(T0_S + wall_s)


def test_a_command_arriving_after_the_wall_clock_deadline_is_too_late(emulator_end):
    b = emulator_end()
    b.control(ControlCommand.ENABLE)
    b.clock.advance(1.005)  # no poll meanwhile: the watchdog is judged before the frame
    b.command((1.0, 1.0))
    assert [d.state for d in b.emulator.drives] == [DriveState.FAULT] * 2
    assert [d.current_a for d in b.emulator.drives] == [0.0, 0.0]


# -- realtime --------------------------------------------------------------------------------


def test_realtime_plant_follows_the_clock_in_whole_periods_and_a_remainder(emulator_end):
    b = emulator_end("realtime")
    b.control(ControlCommand.ENABLE)
    b.command((2.0, 1.0))
    assert b.emulator.q_rad == Q0
    b.clock.advance(0.0025)
    b.emulator.poll(0.0)  # no frame: housekeeping advances the plant
    tau = b.torques((2.0, 1.0))
    q, dq = _hand(b.robot, Q0, (0.0, 0.0), tau, [0.001, 0.001, 0.0025 - 0.002])
    assert b.emulator.q_rad == pytest.approx(q, abs=1e-15) and b.emulator.dq_rad_s == pytest.approx(dq, abs=1e-13)
    assert b.emulator.plant_time_s == pytest.approx(0.0025)


def test_realtime_command_takes_effect_when_received_and_sync_latches_now(emulator_end):
    b = emulator_end("realtime")
    b.control(ControlCommand.ENABLE)
    b.command((2.0, 0.0))
    b.clock.advance(0.002)
    b.command((-3.0, 1.0))  # the plant first runs 2 ms under the first command
    b.clock.advance(0.003)
    frames = b.sync(7)
    q, dq = _hand(b.robot, Q0, (0.0, 0.0), b.torques((2.0, 0.0)), [0.001, 0.001])
    q, dq = _hand(b.robot, q, dq, b.torques((-3.0, 1.0)), [0.001] * 3)
    assert b.emulator.q_rad == pytest.approx(q, abs=1e-15)
    drives = b.emulator.drives
    assert [f.count for f in frames] == [drives[i].encoder_count(b.emulator.q_rad[i]) for i in range(2)]
    assert [f.sync_counter for f in frames] == [7, 7]


def test_realtime_frames_take_effect_at_their_timestamp_however_late_they_are_handled(scara):
    """A co-hosted emulator handles the controller's last commands only at its next read, just
    after the next SYNC: the command must still act from when it was sent, and the SYNC must
    latch when it was sent, not when the late command moved the plant on."""
    rig, robot = scara
    clock, wall = FakeClock(), FakeClock(T0_S + 5000.0)  # python-can stamps on wall-clock time
    channel = f"test-emulator-{next(_CHANNELS)}"
    bus, controller = can.Bus(interface="virtual", channel=channel), can.Bus(interface="virtual", channel=channel)
    try:
        emulator = Emulator(rig, robot, bus, Q0, (0.0, 0.0), timing="realtime", clock=clock, wall_clock=wall)
        codecs = [NodeCodec(j.node_id) for j in rig.joints]

        def frame(arbitration_id: int, data: bytes, sent_after_s: float) -> can.Message:
            stamp = wall.now_s - (clock.now_s - T0_S) + sent_after_s  # the wall time of T0_S + sent_after_s
            return can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False, timestamp=stamp)

        for codec in codecs:
            emulator.handle(
                frame(codec.drive_control_id, codec.encode_drive_control(ControlCommand.ENABLE), 0.0), clock()
            )
        for codec, current in zip(codecs, (2.0, 0.0)):
            emulator.handle(frame(codec.current_cmd_id, codec.encode_current_cmd(current, 0), 0.0), clock())
        clock.advance(0.0029)
        wall.advance(0.0029)
        # sent at 2.0 ms and 2.5 ms, both handled now, at 2.9 ms
        for codec, current in zip(codecs, (-3.0, 1.0)):
            emulator.handle(frame(codec.current_cmd_id, codec.encode_current_cmd(current, 1), 0.002), clock())
        emulator.handle(frame(FunctionCode.SYNC, encode_sync(1), 0.0025), clock())
        q, dq = _hand(robot, Q0, (0.0, 0.0), _torques(rig, robot, (2.0, 0.0)), [0.001, 0.001])
        q, dq = _hand(robot, q, dq, _torques(rig, robot, (-3.0, 1.0)), [0.0005])
        assert emulator.plant_time_s == pytest.approx(0.0025)
        assert emulator.q_rad == pytest.approx(q, abs=1e-12)  # handled as it came: 2e-5 rad off
        counts = [
            codec.decode_encoder(m.data).count
            for m in iter(lambda: controller.recv(0.0), None)
            for codec in codecs
            if m.arbitration_id == codec.encoder_id
        ]
        assert counts == [emulator.drives[i].encoder_count(q[i]) for i in range(2)]
    finally:
        bus.shutdown()
        controller.shutdown()


def test_realtime_stalled_controller_leaves_the_arm_moving_until_the_watchdog(emulator_end):
    b = emulator_end("realtime")
    b.control(ControlCommand.ENABLE)
    b.command((2.0, -1.0))
    b.clock.advance(0.030)  # the controller stalls; the watchdog trips at 0.020 exactly
    b.emulator.poll(0.0)
    q, dq = _hand(b.robot, Q0, (0.0, 0.0), b.torques((2.0, -1.0)), [0.001] * 20)
    q, dq = _hand(b.robot, q, dq, (0.0, 0.0), [0.001] * 10)
    assert b.emulator.q_rad == pytest.approx(q, abs=1e-14) and b.emulator.dq_rad_s == pytest.approx(dq, abs=1e-12)
    faults = b.emulator.summary()["faults"]
    assert [f["fault"] for f in faults] == ["watchdog", "watchdog"]
    assert [f["plant_time_s"] for f in faults] == pytest.approx([0.020, 0.020])
    assert [f["monotonic_s"] for f in faults] == pytest.approx([T0_S + 0.020] * 2)


def test_realtime_watchdog_is_not_fed_by_bad_frames_or_other_traffic(emulator_end):
    b = emulator_end("realtime")
    b.control(ControlCommand.ENABLE)
    b.command((1.0, 1.0))
    codec = b.codecs[0]
    good = codec.encode_current_cmd(1.5, b.alive)
    repeated = codec.encode_current_cmd(1.5, b.alive - 1)
    junk = [
        (codec.current_cmd_id, good[:3] + bytes((good[3] ^ 0x5A,))),  # bad CRC
        (codec.current_cmd_id, good[:3]),  # wrong DLC
        (codec.current_cmd_id, repeated),  # repeated alive counter
        (FunctionCode.SYNC, encode_sync(1)),
        (codec.drive_control_id, codec.encode_drive_control(ControlCommand.ENABLE)),
        (codec.status_id, bytes(8)),  # someone else's STATUS under our node id
    ]
    for arbitration_id, data in junk:
        b.clock.advance(0.003)
        b.send(arbitration_id, data)
    assert b.emulator.drives[0].state is DriveState.ENABLED  # 18 ms
    b.clock.advance(0.002)
    b.emulator.poll(0.0)
    assert b.emulator.drives[0].fault is FaultCode.WATCHDOG
    assert b.emulator.drives[0].rejected_total == 3
    assert b.emulator.summary()["bus_rejected_frames"]["unknown-id"] == 1


# -- bad frames ------------------------------------------------------------------------------


def _with_crc(can_id: int, body: bytes) -> bytes:
    from drivers.crc import CRC8_XOR_OUT, crc8_register, id_register

    return body + bytes((crc8_register(body, id_register(can_id)) ^ CRC8_XOR_OUT,))


N1 = NodeCodec(1)
_GOOD_CMD = N1.encode_current_cmd(5.0, 9)
_GOOD_CTL = N1.encode_drive_control(ControlCommand.DISABLE)
BAD_FRAMES = [
    # (name, message, node counter or None for the bus, kind)
    ("cmd wrong dlc", dict(arbitration_id=0x201, data=_GOOD_CMD[:3]), 1, "dlc"),
    ("cmd bad crc", dict(arbitration_id=0x201, data=_GOOD_CMD[:3] + bytes((_GOOD_CMD[3] ^ 1,))), 1, "crc"),
    (
        "cmd of node 2 sent to node 1",
        dict(arbitration_id=0x201, data=NodeCodec(2).encode_current_cmd(5.0, 9)),
        1,
        "crc",
    ),
    (
        "cmd reserved bits",
        dict(arbitration_id=0x201, data=_with_crc(0x201, _GOOD_CMD[:2] + bytes((0x19,)))),
        1,
        "value",
    ),
    ("cmd repeated alive", dict(arbitration_id=0x201, data=N1.encode_current_cmd(5.0, 0)), 1, "repeated"),
    ("cmd stale alive", dict(arbitration_id=0x201, data=N1.encode_current_cmd(5.0, 12)), 1, "stale"),
    ("control wrong dlc", dict(arbitration_id=0x301, data=_GOOD_CTL[:1]), 1, "dlc"),
    ("control bad crc", dict(arbitration_id=0x301, data=bytes((2, _GOOD_CTL[1] ^ 4))), 1, "crc"),
    ("control unknown command", dict(arbitration_id=0x301, data=_with_crc(0x301, bytes((7,)))), 1, "value"),
    ("sync wrong dlc", dict(arbitration_id=0x080, data=bytes(2)), None, "dlc"),
    ("sync empty", dict(arbitration_id=0x080, data=b""), None, "dlc"),
    ("unknown id", dict(arbitration_id=0x123, data=bytes(4)), None, "unknown-id"),
    (
        "node not in the rig",
        dict(arbitration_id=0x205, data=NodeCodec(5).encode_current_cmd(5.0, 9)),
        None,
        "unknown-id",
    ),
    ("extended id", dict(arbitration_id=0x201, data=_GOOD_CMD, is_extended_id=True), None, "unknown-id"),
    ("encoder of node 1", dict(arbitration_id=0x181, data=N1.encode_encoder(5, 0, 0)), None, "unknown-id"),
    ("error frame", dict(arbitration_id=0x201, data=_GOOD_CMD, is_error_frame=True), None, "error-frame"),
    ("remote frame", dict(arbitration_id=0x201, is_remote_frame=True, dlc=4, is_extended_id=False), None, "remote"),
    ("remote sync", dict(arbitration_id=0x080, is_remote_frame=True, dlc=1, is_extended_id=False), None, "remote"),
]


@pytest.mark.parametrize("name, fields, node, kind", BAD_FRAMES, ids=[f[0] for f in BAD_FRAMES])
def test_each_bad_frame_is_counted_by_kind_and_not_acted_on(emulator_end, name, fields, node, kind):
    b = emulator_end()
    b.control(ControlCommand.ENABLE)
    b.sync(0)
    b.command((1.0, 1.0))  # alive counter 0 accepted
    b.frames()
    q, currents = b.emulator.q_rad, [d.current_a for d in b.emulator.drives]
    fields = {"is_extended_id": False, **fields}
    b.controller.send(can.Message(**fields))
    b.emulator.poll(0.0)
    assert b.frames() == []  # no answer, no STATUS
    summary = b.emulator.summary()
    node_counts = summary["drives"][0]["rejected_frames"]
    bus_counts = summary["bus_rejected_frames"]
    counted = node_counts if node == 1 else bus_counts
    assert counted[kind] == 1
    assert sum(node_counts.values()) + sum(bus_counts.values()) == 1
    assert summary["syncs"] == 1 and b.emulator.q_rad == q
    assert [d.state for d in b.emulator.drives] == [DriveState.ENABLED] * 2
    assert [d.current_a for d in b.emulator.drives] == currents
    b.clock.advance(0.1)
    b.emulator.poll(0.0)
    assert b.statuses()[1].rejected_frames == (1 if node == 1 else 0)


# -- encoders --------------------------------------------------------------------------------


def test_seeded_noise_is_reproducible_and_has_the_configured_deviation(emulator_end, scara):
    def counts(seed: int, std: float) -> list[int]:
        rig = replace(scara[0], emulator=replace(scara[0].emulator, encoder_noise_counts=std, seed=seed))
        b = emulator_end(rig=rig)
        out = [f.count for k in range(400) for f in b.sync(k)]
        assert b.emulator.q_rad == Q0  # disabled drives, horizontal arm: at rest
        return out

    ideal = counts(7, 0.0)
    assert len(set(ideal[0::2])) == 1 and len(set(ideal[1::2])) == 1  # exact without noise
    first, again, other = counts(7, 50.0), counts(7, 50.0), counts(8, 50.0)
    assert first == again and first != other
    deviation = [count_step(i, c) for i, c in zip(ideal, first)]
    assert abs(statistics.fmean(deviation)) < 6.0  # 3σ of the mean of 800 draws is 5.3 counts
    assert 45.0 < statistics.pstdev(deviation) < 55.0


def test_encoder_latency_in_cycles(emulator_end, scara):
    rig = replace(scara[0], emulator=replace(scara[0].emulator, encoder_latency_cycles=3))
    b = emulator_end(rig=rig)
    b.control(ControlCommand.ENABLE)
    history = []
    reported = []
    for k in range(10):
        if k:
            b.command((5.0, -3.0))
        reported.append([f.count for f in b.sync(k)])
        history.append(b.emulator.q_rad)
    drives = b.emulator.drives
    for k in range(10):
        q = history[k - 3] if k >= 3 else Q0
        assert reported[k] == [drives[i].encoder_count(q[i]) for i in range(2)]
    assert reported[9] != reported[3]


def test_encoder_direction_and_home_count_on_the_wire(emulator_end, scara):
    rig = scara[0]
    homed = replace(rig, joints=(replace(rig.joints[0], home_count=ENCODER_MODULUS - 1000), rig.joints[1]))
    b = emulator_end(rig=homed, q0=(0.01, 0.01))
    frames = b.sync(0)
    j1, j2 = rig.joints
    assert frames[0].count == 651 - 1000 + ENCODER_MODULUS  # floor(0.01 · 65 189.86) = 651 above home
    assert frames[1].count == ENCODER_MODULUS - 652  # motor 2 turns the other way: −651.9 floors to −652
    assert j2.joint_rad(count_step(0, frames[1].count)) == pytest.approx(0.01, abs=1 / j2.counts_per_rad)


# -- serving ---------------------------------------------------------------------------------


def test_serve_handles_frames_until_told_to_stop(emulator_end):
    b = emulator_end()
    b.send(FunctionCode.SYNC, encode_sync(3), poll=False)
    b.send(FunctionCode.SYNC, encode_sync(4), poll=False)
    calls = []

    def should_stop() -> bool:
        calls.append(1)
        return len(calls) > 2

    b.emulator.serve(should_stop)
    assert b.emulator.syncs == 2 and len(calls) == 3
    assert [f.sync_counter for f in b.encoders()] == [3, 3, 4, 4]


def test_next_timeout_is_bounded_by_period_status_and_watchdog(emulator_end):
    b = emulator_end()
    assert b.emulator.next_timeout_s() == 0.0  # the first STATUS is due
    b.emulator.poll(0.0)
    assert b.emulator.next_timeout_s() == pytest.approx(0.001)
    b.clock.advance(0.0996)
    assert b.emulator.next_timeout_s() == pytest.approx(0.0004)  # the next STATUS, before a period
    slow = emulator_end(
        rig=replace(
            b.rig,
            period_s=0.5,
            watchdog_s=0.5,
            status_period_s=1.0,
            emulator=replace(b.rig.emulator, lockstep_wall_watchdog_s=0.5),
        )
    )
    slow.emulator.poll(0.0)
    slow.control(ControlCommand.ENABLE)
    slow.clock.advance(0.2)
    assert slow.emulator.next_timeout_s() == pytest.approx(0.3)  # the watchdog deadline


def test_unknown_timing_is_refused(scara):
    bus = can.Bus(interface="virtual", channel="test-emulator-timing")
    try:
        with pytest.raises(ValueError, match="lockstep, realtime"):
            Emulator(scara[0], scara[1], bus, Q0, (0.0, 0.0), timing="sometimes")
    finally:
        bus.shutdown()


@pytest.mark.slow
def test_lockstep_throughput_of_the_emulator_alone(scara):
    """20 000 cycles of SYNC + two commands through the emulator's own code (a bus that drops
    what it is sent), for the budget of the in-process 20-s SCARA task."""

    class NullBus(can.BusABC):
        def __init__(self) -> None:
            super().__init__(channel="null")

        def send(self, msg: can.Message, timeout: float | None = None) -> None:
            pass

        def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
            return None, False

    bus = NullBus()
    emulator = Emulator(scara[0], scara[1], bus, Q0, (0.0, 0.0), clock=FakeClock())
    codecs = [NodeCodec(j.node_id) for j in scara[0].joints]
    for c in codecs:
        emulator.handle(
            can.Message(
                arbitration_id=c.drive_control_id,
                data=c.encode_drive_control(ControlCommand.ENABLE),
                is_extended_id=False,
            ),
            T0_S,
        )
    syncs = [can.Message(arbitration_id=0x80, data=encode_sync(k), is_extended_id=False) for k in range(256)]
    cmds = [
        [
            can.Message(arbitration_id=c.current_cmd_id, data=c.encode_current_cmd(1.0, k), is_extended_id=False)
            for k in range(16)
        ]
        for c in codecs
    ]
    started = time.perf_counter()
    for k in range(20_000):
        emulator.handle(syncs[k & 255], T0_S)
        emulator.handle(cmds[0][k & 15], T0_S)
        emulator.handle(cmds[1][k & 15], T0_S)
        emulator.housekeeping(T0_S)
    elapsed = time.perf_counter() - started
    bus.shutdown()
    assert emulator.syncs == 20_000 and emulator.summary()["faults"] == []
    assert elapsed < 1.0, f"{elapsed:.2f} s for 20 000 cycles"


def test_lockstep_with_exact_state_feedback_reproduces_the_offline_simulation(emulator_end, scara):
    """The law of ``hil simulate`` fed the emulator's exact state, its torque sent as CURRENT_CMD
    frames: only the 1 mA current quantisation (0.02 N·m) separates the two runs."""
    import numpy as np

    from hil.control import load_controller
    from hil.run.start import start_state
    from hil.sim.simulate import simulate
    from hil.trajectories import load_trajectory

    rig, robot = scara
    controller = load_controller("pd", robot)
    trajectory = load_trajectory(robot.trajectory, 0.5)
    q0, dq0 = start_state(robot.arm, trajectory, robot.start)
    offline = simulate(robot, controller, trajectory, q0, dq0, 0.5, rig.period_s, robot.integrator_substeps)
    b = emulator_end(q0=q0)
    b.control(ControlCommand.ENABLE)
    memory = controller.initial_memory()
    lim = robot.torque_limit_nm
    q_rows, tau_rows = [], []
    for k in range(len(offline.time_s)):
        b.sync(k)
        q, dq = b.emulator.q_rad, b.emulator.dq_rad_s
        demand, memory = controller.law(q, dq, trajectory.sample(k * rig.period_s), controller.params, memory)
        tau = [min(max(demand[j], -lim[j]), lim[j]) for j in (0, 1)]
        b.command((rig.joints[0].current_a(tau[0]), rig.joints[1].current_a(tau[1])))
        q_rows.append(q)
        tau_rows.append(tau)
    assert b.emulator.syncs == 500 and b.emulator.summary()["faults"] == []
    assert np.max(np.abs(np.array(q_rows) - offline.q_rad)) < 1e-5  # rad (1.9e-6 measured)
    assert np.max(np.abs(np.array(tau_rows) - offline.torque_nm)) < 0.01  # N·m (0.0017 measured)
