"""The emulated ODrive axes against a stand-in plant (``odrive_standins.StandInPlant``, not the
plant emulator: a PlantPort that counts samples, advances plant time one period per sample in
lockstep and returns a fixed pose), frame by frame: heartbeats, the state machine, the watchdog, the estimates and the
bad frames."""

from __future__ import annotations

import math
from dataclasses import replace

import can
import pytest
from odrive_standins import StandInPlant

from drivers.odrive import codec
from drivers.odrive.axis import TRANSITIONS
from drivers.odrive.codec import AxisError, AxisState, CmdId, ControlMode, InputMode, ProcedureResult
from drivers.odrive.emulated import EmulatedOdriveAxes
from drivers.rig import Rig, load_rig
from hil_common.config import ConfigError


@pytest.fixture
def rig() -> Rig:
    return load_rig("scara-odrive")


class Axes:
    """The axes, their stand-in plant and the frames they sent."""

    def __init__(self, rig: Rig, lockstep: bool = True) -> None:
        self.rig = rig
        self.plant = StandInPlant(rig, lockstep)
        self.sent: list[can.Message] = []
        self.axes = EmulatedOdriveAxes(rig, self.plant, self.sent.append)

    def frame(self, index: int, cmd: CmdId, data: bytes = b"", now_s: float = 0.0, remote: bool = False) -> None:
        node = self.rig.joints[index].node_id
        self.axes.handle(
            can.Message(
                arbitration_id=codec.arbitration_id(node, cmd),
                is_extended_id=False,
                data=None if remote else data,
                is_remote_frame=remote,
                dlc=8 if remote else len(data),
            ),
            now_s,
        )

    def arm(self, now_s: float = 0.0) -> None:
        for index in range(2):
            self.frame(
                index,
                CmdId.SET_CONTROLLER_MODE,
                codec.encode_set_controller_mode(ControlMode.TORQUE_CONTROL, InputMode.PASSTHROUGH),
                now_s,
            )
            self.frame(index, CmdId.SET_AXIS_STATE, codec.encode_set_axis_state(AxisState.CLOSED_LOOP_CONTROL), now_s)

    def taken(self) -> list[tuple[int, int, bytes]]:
        out = [(*codec.split_id(m.arbitration_id), bytes(m.data)) for m in self.sent]
        self.sent.clear()
        return out


def test_the_state_machine_is_a_table() -> None:
    assert TRANSITIONS[(AxisState.IDLE, AxisState.CLOSED_LOOP_CONTROL)] is AxisState.CLOSED_LOOP_CONTROL
    assert TRANSITIONS[(AxisState.CLOSED_LOOP_CONTROL, AxisState.IDLE)] is AxisState.IDLE
    assert (AxisState.IDLE, AxisState.FULL_CALIBRATION_SEQUENCE) not in TRANSITIONS


def test_construction_sends_nothing_and_housekeeping_sends_heartbeats_at_their_rate(rig: Rig) -> None:
    emu = Axes(rig)
    assert emu.sent == []
    emu.axes.housekeeping(10.0)
    beats = emu.taken()
    assert [(node, cmd) for node, cmd, _ in beats] == [(1, CmdId.HEARTBEAT), (2, CmdId.HEARTBEAT)]
    assert codec.decode_heartbeat(beats[0][2]) == (0, AxisState.IDLE, ProcedureResult.SUCCESS, True)
    assert emu.axes.next_due_s() == pytest.approx(10.1)
    emu.axes.housekeeping(10.05)
    assert emu.taken() == []
    emu.axes.housekeeping(10.1)
    assert len(emu.taken()) == 2


def test_arming_applies_torque_at_once_clipped_at_the_axis_limit_and_in_joint_units(rig: Rig) -> None:
    emu = Axes(rig)
    emu.arm()
    a1, a2 = emu.axes.drives
    assert a1.enabled and a2.enabled and a1.torque_nm == 0.0
    emu.frame(0, CmdId.SET_INPUT_TORQUE, codec.encode_set_input_torque(1.5))
    assert a1.torque_nm == pytest.approx(150.0)  # direction +1, gear 100
    emu.frame(1, CmdId.SET_INPUT_TORQUE, codec.encode_set_input_torque(0.5) + bytes(4))  # the DBC's 8-byte form
    assert a2.torque_nm == pytest.approx(-50.0)  # direction -1
    emu.frame(0, CmdId.SET_INPUT_TORQUE, codec.encode_set_input_torque(-100.0))
    assert a1.torque_nm == pytest.approx(-333.0)  # 16.65 A · 0.2 N·m/A at the motor, · 100
    assert emu.plant.changed == [0, 1]


def test_torque_needs_torque_control_and_passthrough(rig: Rig) -> None:
    emu = Axes(rig)
    emu.frame(0, CmdId.SET_AXIS_STATE, codec.encode_set_axis_state(AxisState.CLOSED_LOOP_CONTROL))
    emu.frame(0, CmdId.SET_INPUT_TORQUE, codec.encode_set_input_torque(1.0))
    axis = emu.axes.drives[0]
    assert axis.enabled and axis.torque_nm == 0.0 and axis.ignored_setpoints == 1  # ODrive's default: position control


def test_the_watchdog_trips_on_missing_setpoints_not_on_polls(rig: Rig) -> None:
    emu = Axes(rig)
    emu.arm(now_s=0.0)
    axis = emu.axes.drives[0]
    emu.frame(0, CmdId.SET_INPUT_TORQUE, codec.encode_set_input_torque(1.0), now_s=0.010)
    assert axis.watchdog_deadline_s == pytest.approx(0.030)
    emu.frame(0, CmdId.GET_ENCODER_ESTIMATES, remote=True, now_s=0.025)  # a poll does not feed it (0.6)
    assert not axis.check_watchdog(0.0299)
    assert axis.check_watchdog(0.030)
    assert not axis.enabled and axis.torque_nm == 0.0
    assert axis.disarm_reason == axis.active_errors == int(AxisError.WATCHDOG_TIMER_EXPIRED)
    assert axis.procedure_result is ProcedureResult.DISARMED
    emu.axes.housekeeping(1.0)
    beat = codec.decode_heartbeat(emu.taken()[-2][2])
    assert beat.axis_error == int(AxisError.WATCHDOG_TIMER_EXPIRED) and beat.axis_state is AxisState.IDLE


def test_lockstep_watchdog_on_plant_time_and_the_wall_clock_before_a_setpoint(rig: Rig) -> None:
    emu = Axes(rig)
    emu.arm(now_s=0.0)
    axis = emu.axes.drives[0]
    assert not axis.check_watchdog(0.0, plant_s=0.019)
    assert axis.check_watchdog(0.0, plant_s=0.020)
    emu2 = Axes(rig)
    emu2.arm(now_s=0.0)
    emu2.frame(0, CmdId.SET_INPUT_TORQUE, codec.encode_set_input_torque(1.0), now_s=0.5)  # too late on the wall clock
    assert emu2.axes.drives[0].disarm_reason == int(AxisError.WATCHDOG_TIMER_EXPIRED)
    assert emu2.axes.drives[0].torque_nm == 0.0


def test_an_error_is_left_by_clear_errors_only_and_then_rearming(rig: Rig) -> None:
    emu = Axes(rig)
    emu.arm()
    emu.frame(1, CmdId.ESTOP)
    axis = emu.axes.drives[1]
    assert not axis.enabled and axis.in_fault and axis.axis_error == int(AxisError.ESTOP_REQUESTED)
    emu.frame(1, CmdId.SET_AXIS_STATE, codec.encode_set_axis_state(AxisState.CLOSED_LOOP_CONTROL))
    assert not axis.enabled and axis.refused_requests == 1  # disarmed: Clear_Errors first
    emu.frame(1, CmdId.GET_ERROR, remote=True)
    ((node, cmd, data),) = emu.taken()
    assert (node, cmd) == (2, CmdId.GET_ERROR)
    assert codec.decode_error(data) == (int(AxisError.ESTOP_REQUESTED), int(AxisError.ESTOP_REQUESTED))
    emu.frame(1, CmdId.CLEAR_ERRORS, codec.encode_clear_errors())
    assert not axis.in_fault and not axis.enabled
    emu.frame(1, CmdId.SET_AXIS_STATE, codec.encode_set_axis_state(AxisState.CLOSED_LOOP_CONTROL))
    assert axis.enabled


def test_internal_trip_and_unsupported_states(rig: Rig) -> None:
    emu = Axes(rig)
    emu.arm()
    axis = emu.axes.drives[0]
    assert axis.trip_internal() and not axis.enabled and axis.axis_error == int(AxisError.DRV_FAULT)
    assert not axis.trip_internal() or axis.axis_error == int(AxisError.DRV_FAULT)
    emu.frame(1, CmdId.SET_AXIS_STATE, codec.encode_set_axis_state(AxisState.FULL_CALIBRATION_SEQUENCE))
    assert emu.axes.drives[1].procedure_result is ProcedureResult.INVALID_STATE
    assert emu.axes.drives[1].refused_requests == 1


def test_lockstep_samples_once_per_cycle_at_the_first_axis_rtr(rig: Rig) -> None:
    emu = Axes(rig)
    for _cycle in range(3):
        emu.frame(0, CmdId.GET_ENCODER_ESTIMATES, remote=True)
        emu.frame(1, CmdId.GET_ENCODER_ESTIMATES, remote=True)
    assert emu.plant.samples == 3 and emu.plant.time_s == pytest.approx(2 * rig.period_s)
    answers = emu.taken()
    assert [(n, c) for n, c, _ in answers] == [(1, CmdId.GET_ENCODER_ESTIMATES), (2, CmdId.GET_ENCODER_ESTIMATES)] * 3
    j1, j2 = rig.joints
    pos1, vel1 = codec.decode_encoder_estimates(answers[0][2])
    assert pos1 == pytest.approx(math.floor(j1.counts_from_home(0.5)) / 4096, abs=1e-6)  # motor turns, whole counts
    assert vel1 == pytest.approx(100 * 0.25 / (2 * math.pi), rel=1e-6)
    pos2, vel2 = codec.decode_encoder_estimates(answers[1][2])
    assert pos2 == pytest.approx(math.floor(j2.counts_from_home(-1.0)) / 4096, abs=1e-6)
    assert vel2 == pytest.approx(-100 * -0.5 / (2 * math.pi), rel=1e-6)  # direction -1


def test_sensor_faults_freeze_and_shift_the_estimates(rig: Rig) -> None:
    emu = Axes(rig)
    axis = emu.axes.drives[0]
    axis.encoder_faults.freeze()
    first = axis.estimates(0.5, 1.0)
    assert axis.estimates(0.7, 1.0) == first and first[1] == 0.0
    axis.encoder_faults.release()
    axis.encoder_faults.shift(100)
    assert axis.estimates(0.5, 0.0)[0] == pytest.approx(first[0] + 100 / 4096)
    with pytest.raises(RuntimeError, match="released without a freeze"):
        axis.encoder_faults.release()


def test_a_silent_axis_neither_receives_nor_sends_but_the_plant_is_still_sampled(rig: Rig) -> None:
    emu = Axes(rig)
    emu.axes.silent[0] = True
    emu.frame(0, CmdId.GET_ENCODER_ESTIMATES, remote=True)
    emu.frame(1, CmdId.GET_ENCODER_ESTIMATES, remote=True)
    emu.frame(0, CmdId.SET_AXIS_STATE, codec.encode_set_axis_state(AxisState.CLOSED_LOOP_CONTROL))
    emu.axes.housekeeping(0.0)
    assert emu.plant.samples == 1
    assert [(n, c) for n, c, _ in emu.taken()] == [(2, CmdId.GET_ENCODER_ESTIMATES), (2, CmdId.HEARTBEAT)]
    assert emu.axes.lost_frames == [2, 0] and not emu.axes.drives[0].enabled


def test_identity_answers_the_rigs_versions(rig: Rig) -> None:
    emu = Axes(rig)
    emu.frame(1, CmdId.GET_VERSION, remote=True)
    ((_, _, data),) = emu.taken()
    version = codec.decode_version(data)
    assert version.fw_version == (0, 6, 10) and version.hw_version == (4, 4, 58) and version.protocol_version == 2


def test_bad_frames_are_counted_never_acted_on(rig: Rig) -> None:
    emu = Axes(rig)
    emu.arm()
    axis = emu.axes.drives[0]
    emu.frame(0, CmdId.SET_INPUT_TORQUE, codec.encode_set_input_torque(1.0))
    emu.frame(0, CmdId.SET_INPUT_TORQUE, b"\x00\x00\xc0")  # 3 bytes
    emu.frame(0, CmdId.SET_INPUT_TORQUE, b"\x00\x00\xc0\x7f")  # NaN
    emu.frame(0, CmdId.SET_AXIS_STATE, bytes.fromhex("63000000"))
    emu.frame(0, CmdId.SET_INPUT_POS, bytes(8))
    emu.frame(0, CmdId.HEARTBEAT, bytes(8))  # another device under node 1's id
    emu.frame(0, CmdId.SET_INPUT_TORQUE, remote=True)
    emu.axes.handle(
        can.Message(
            arbitration_id=codec.arbitration_id(9, CmdId.SET_INPUT_TORQUE), is_extended_id=False, data=bytes(4)
        ),
        0.0,
    )
    emu.axes.handle(can.Message(arbitration_id=0x02E, is_extended_id=True, data=bytes(4)), 0.0)
    emu.axes.handle(can.Message(is_error_frame=True), 0.0)
    assert axis.torque_nm == pytest.approx(100.0) and axis.enabled
    assert axis.rejected == {"dlc": 1, "value": 2, "unsupported": 1}
    assert emu.axes.bus_rejected == {"unknown-id": 2, "error-frame": 1, "remote": 1, "foreign": 1}


def test_realtime_frames_arrive_first_and_cyclic_estimates_go_out_on_their_own(rig: Rig) -> None:
    emu = Axes(rig, lockstep=False)
    emu.frame(0, CmdId.SET_AXIS_STATE, codec.encode_set_axis_state(AxisState.IDLE))
    assert emu.plant.arrivals == 1
    emu.axes.housekeeping(5.0)
    sent = emu.taken()
    assert sorted((n, c) for n, c, _ in sent) == [
        (1, CmdId.HEARTBEAT),
        (1, CmdId.GET_ENCODER_ESTIMATES),
        (2, CmdId.HEARTBEAT),
        (2, CmdId.GET_ENCODER_ESTIMATES),
    ]
    assert emu.axes.next_due_s() == pytest.approx(5.001)
    emu.axes.housekeeping(5.001)
    assert [(n, c) for n, c, _ in emu.taken()] == [(1, CmdId.GET_ENCODER_ESTIMATES), (2, CmdId.GET_ENCODER_ESTIMATES)]
    polled = Axes(load_rig("cicese-odrive"), lockstep=False)
    polled.axes.housekeeping(5.0)
    assert {c for _, c, _ in polled.taken()} == {CmdId.HEARTBEAT}


def test_a_node_id_beyond_six_bits_is_refused_naming_the_rig_and_key(rig: Rig) -> None:
    wide = replace(rig, joints=(replace(rig.joints[0], node_id=64), rig.joints[1]))
    with pytest.raises(ConfigError, match=r"joints\[0\]\.node_id.*0\.\.63"):
        EmulatedOdriveAxes(wide, StandInPlant(rig), lambda msg: None)
