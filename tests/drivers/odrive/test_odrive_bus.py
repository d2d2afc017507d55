"""OdriveBus against the emulated axes, in memory on a fake clock (``odrive_standins``: a
stand-in PlantPort with a fixed pose, not the plant emulator): the lifecycle, the cycle, the
frames per cycle, and bad input (an axis in error, a wrong identity, a heartbeat that stops, a
frame of the wrong length), each refused with a message naming the node and the frame, the
axes left at zero torque and IDLE."""

from __future__ import annotations

import math
from dataclasses import replace

import can
import pytest
from odrive_standins import StandInBus

from drivers.busload import rig_bus_load, worst_case_frame_bits
from drivers.interface import DriveError, RigMismatchError
from drivers.odrive import codec
from drivers.odrive.bus import OdriveBus
from drivers.odrive.codec import AxisError, AxisState, CmdId
from drivers.odrive.settings import OdriveAxisSettings
from drivers.rig import Rig, load_rig


@pytest.fixture
def rig() -> Rig:
    return load_rig("scara-odrive")


def started(rig: Rig, **kwargs: object) -> tuple[OdriveBus, StandInBus]:
    link = StandInBus(rig, **kwargs)  # type: ignore[arg-type]
    drives = OdriveBus(link, rig, clock=link.clock)
    drives.configure(2.0)
    return drives, link


def cmds(frames: list[can.Message]) -> list[tuple[int, str, bool]]:
    return [
        (*divmod(m.arbitration_id, 32)[:1], CmdId(m.arbitration_id & 31).frame_name, m.is_remote_frame) for m in frames
    ]


def test_configure_checks_identity_sets_torque_control_and_leaves_the_axes_idle(rig: Rig) -> None:
    drives, link = started(rig)
    assert [v.fw_version if v else None for v in drives.versions] == [(0, 6, 10), (0, 6, 10)]
    for axis in link.axes.drives:
        assert axis.control_mode.name == "TORQUE_CONTROL" and axis.input_mode.name == "PASSTHROUGH"
        assert axis.state is AxisState.IDLE
    assert [s.state for s in drives.drive_status()] == ["idle", "idle"]
    assert not drives.fault_reported and drives.drive_faults() == []


def test_enable_arms_and_waits_for_the_heartbeat_feeding_the_watchdog_meanwhile(rig: Rig) -> None:
    drives, link = started(rig)
    link.sent.clear()
    drives.enable(2.0)
    assert all(axis.enabled for axis in link.axes.drives)
    assert [s.state for s in drives.drive_status()] == ["closed loop control"] * 2
    assert not any(axis.in_fault for axis in link.axes.drives)  # 20-ms watchdog, up to 100 ms to the heartbeat
    assert sum(1 for m in link.sent if m.arbitration_id & 31 == CmdId.SET_INPUT_TORQUE) > 4
    drives.disable(2.0)
    assert not any(axis.enabled for axis in link.axes.drives)
    assert [s.state for s in drives.drive_status()] == ["idle", "idle"]


def test_one_lockstep_cycle_is_two_rtrs_two_answers_two_torques(rig: Rig) -> None:
    drives, link = started(rig)
    drives.enable(2.0)
    link.sent.clear()
    samples = link.plant.samples
    reading = drives.read(link.clock() + 0.25)
    assert link.plant.samples == samples + 1
    assert reading.fresh == [True, True] and reading.age_s == [0.0, 0.0]
    assert reading.position_rad == pytest.approx(
        [math.floor(rig.joints[0].counts_from_home(0.5)) / rig.joints[0].counts_per_rad, -1.0], abs=2e-5
    )
    assert reading.velocity_rad_s is None  # velocity_source = "encoder"
    currents = drives.write([100.0, -1000.0])
    assert [(node, name, rtr) for node, name, rtr in cmds(link.sent)] == [
        (1, "Get_Encoder_Estimates", True),
        (2, "Get_Encoder_Estimates", True),
        (1, "Set_Input_Torque", False),
        (2, "Set_Input_Torque", False),
    ]
    assert [m.dlc for m in link.sent] == [8, 8, 4, 4]
    assert codec.decode_set_input_torque(link.sent[2].data) == pytest.approx(1.0)  # 100 N·m / gear 100
    assert codec.decode_set_input_torque(link.sent[3].data) == pytest.approx(157.0 / 100.0)  # saturated, direction -1
    assert currents == pytest.approx((5.0, 7.85))
    a1, a2 = link.axes.drives
    assert a1.torque_nm == pytest.approx(100.0) and a2.torque_nm == pytest.approx(-157.0)


def test_a_torque_that_is_not_finite_sends_nothing(rig: Rig) -> None:
    drives, link = started(rig)
    link.sent.clear()
    with pytest.raises(ValueError, match="finite"):
        drives.write([1.0, math.nan])
    assert link.sent == []


def test_the_drive_velocity_is_the_estimates_vel_estimate(rig: Rig) -> None:
    fast = replace(rig, velocity_source="drive")
    drives, link = started(fast)
    reading = drives.read(link.clock() + 0.25)
    assert drives.velocity_from_drive and reading.velocity_rad_s == pytest.approx([0.25, -0.5], rel=1e-6)


def test_an_axis_in_error_is_refused_naming_its_errors(rig: Rig) -> None:
    link = StandInBus(rig)
    link.axes.drives[1].error(AxisError.DC_BUS_UNDER_VOLTAGE)
    drives = OdriveBus(link, rig, clock=link.clock)
    with pytest.raises(
        DriveError,
        match=r"ODrive node 2 \(joint2\) is in error: active errors DC_BUS_UNDER_VOLTAGE, "
        r"disarm reason none \(idle\); clear the errors",
    ):
        drives.configure(2.0)
    drives.clear_fault(2.0)
    drives.configure(2.0)


def test_a_wrong_identity_is_refused_naming_node_and_versions(rig: Rig) -> None:
    settings = rig.drive.settings
    other = replace(
        rig,
        drive=replace(
            rig.drive, settings=replace(settings, joints=(settings.joints[0], OdriveAxisSettings(hw_version=(5, 2, 0))))
        ),
    )
    link = StandInBus(other)  # the axes report hardware 5.2.0 on joint 2
    drives = OdriveBus(link, rig, clock=link.clock)
    with pytest.raises(RigMismatchError, match=r"ODrive node 2 \(joint2\) reports hardware 5\.2\.0 \(rig: 4\.4\.58\)"):
        drives.configure(2.0)
    older = replace(rig, drive=replace(rig.drive, settings=replace(settings, fw_version=(0, 6, 9))))
    link = StandInBus(older)
    with pytest.raises(RigMismatchError, match=r"node 1 \(joint1\) reports firmware 0\.6\.9 \(rig: 0\.6\.10\)"):
        OdriveBus(link, rig, clock=link.clock).configure(2.0)


def test_silence_names_the_axes_that_did_not_answer(rig: Rig) -> None:
    link = StandInBus(rig)
    link.axes.silent[0] = True
    drives = OdriveBus(link, rig, clock=link.clock)
    with pytest.raises(
        DriveError, match=r"no heartbeat from ODrive node 1 \(joint1\) within 0\.5 s on socketcan:vcan0"
    ):
        drives.configure(0.5)


def test_a_heartbeat_that_stops_is_a_fault_and_the_run_stops_at_zero_torque(rig: Rig) -> None:
    drives, link = started(rig)
    drives.enable(2.0)
    drives.read(link.clock() + 0.25)
    assert not drives.fault_reported
    link.axes.silent[1] = True  # its transceiver dies: no heartbeat, no answer
    for _ in range(600):  # lockstep: judged against lockstep_wall_watchdog_s (1 s) of wall time
        reading = drives.read(link.clock() + 0.002)
        if drives.fault_reported:
            break
        drives.write([0.0, 0.0])
    assert drives.fault_reported and not reading.fresh[1]
    faults = drives.drive_faults()
    assert len(faults) == 1 and faults[0].startswith("ODrive node 2 (joint2) fault: no heartbeat for 1.0")
    drives.zero()
    with pytest.raises(DriveError, match=r"node 2 \(joint2\) did not confirm IDLE"):
        drives.disable(0.3)
    assert not link.axes.drives[0].enabled and link.axes.drives[0].torque_nm == 0.0


def test_a_watchdog_trip_shows_in_the_next_heartbeat_by_name(rig: Rig) -> None:
    drives, link = started(rig)
    drives.enable(2.0)
    link.clock.now_s += 1.5  # the controller stalls: no setpoint for longer than the wall watchdog (1 s)
    for _ in range(200):
        drives.read(link.clock() + 0.002)
        if drives.fault_reported:
            break
        link.clock.now_s += 0.001
    assert drives.drive_faults() == [
        "ODrive node 1 (joint1) fault: WATCHDOG_TIMER_EXPIRED (idle)",
        "ODrive node 2 (joint2) fault: WATCHDOG_TIMER_EXPIRED (idle)",
    ]
    assert all(s.in_fault and s.fault_code == int(AxisError.WATCHDOG_TIMER_EXPIRED) for s in drives.drive_status())
    drives.disable(0.5)
    drives.clear_fault(0.5)
    assert drives.drive_faults() == [] and not drives.fault_reported
    drives.enable(0.5)
    assert all(axis.enabled for axis in link.axes.drives)


def test_a_frame_of_the_wrong_length_is_counted_and_not_used(rig: Rig) -> None:
    drives, link = started(rig)
    good = drives.read(link.clock() + 0.25).position_rad[:]

    def shorten(msg: can.Message) -> can.Message:
        if msg.arbitration_id == codec.arbitration_id(2, CmdId.GET_ENCODER_ESTIMATES):
            return can.Message(arbitration_id=msg.arbitration_id, is_extended_id=False, data=bytes(msg.data[:6]))
        return msg

    link.mangle = shorten
    link.plant.q = [0.6, -1.1]
    reading = drives.read(link.clock() + 0.01)
    assert reading.fresh == [True, False] and reading.position_rad[1] == good[1] and reading.age_s[1] > 0
    assert drives.health.rejected["dlc"] == 1 and drives.health.corrupted == 1
    link.mangle = lambda msg: (
        can.Message(arbitration_id=msg.arbitration_id, is_extended_id=False, data=b"\x00\x00\xc0\x7f" + bytes(4))
        if msg.arbitration_id & 31 == CmdId.GET_ENCODER_ESTIMATES
        else msg
    )  # NaN position
    reading = drives.read(link.clock() + 0.01)
    assert reading.fresh == [False, False] and drives.health.rejected["value"] == 2


def test_a_late_answer_is_taken_as_not_fresh_and_the_next_cycle_is_its_own(rig: Rig) -> None:
    drives, link = started(rig)
    held: list[can.Message] = []
    link.mangle = lambda msg: held.append(msg) if msg.arbitration_id & 31 == CmdId.GET_ENCODER_ESTIMATES else msg
    reading = drives.read(link.clock() + 0.004)
    assert reading.fresh == [False, False]
    link.mangle = None
    link.queue.extend(held)  # they arrive after the deadline
    reading = drives.read(link.clock() + 0.01)
    assert reading.fresh == [True, True] and drives.late_estimates == 2


def test_frames_of_other_nodes_are_foreign(rig: Rig) -> None:
    drives, link = started(rig)
    link.queue.append(
        can.Message(
            arbitration_id=codec.arbitration_id(9, CmdId.HEARTBEAT),
            is_extended_id=False,
            data=codec.encode_heartbeat(0, AxisState.IDLE),
        )
    )
    drives.discard_pending()
    assert drives.health.foreign_nodes == {9} and drives.health.rejected["unknown-id"] == 1


def test_receive_filters_pass_what_axes_send_of_any_node(rig: Rig) -> None:
    filters = OdriveBus.receive_filters(rig)
    assert filters is not None
    passes = {cmd for cmd in range(32) if any((cmd & f["can_mask"]) == f["can_id"] for f in filters)}
    assert passes == {CmdId.GET_VERSION, CmdId.HEARTBEAT, CmdId.GET_ERROR, CmdId.GET_ENCODER_ESTIMATES}


def test_bus_load_cyclic_at_1_khz_polled_at_400_hz() -> None:
    scara, cicese = load_rig("scara-odrive"), load_rig("cicese-odrive")
    assert worst_case_frame_bits(0) == 55 and worst_case_frame_bits(4) == 95 and worst_case_frame_bits(8) == 135
    assert rig_bus_load(scara).load == pytest.approx((2 * (95 + 135) * 1000 + 2 * 10 * 135) / 1e6)  # 46.27 %
    assert rig_bus_load(cicese).load == pytest.approx((2 * (55 + 135 + 95) * 400 + 2 * 10 * 135) / 1e6)  # 23.07 %
    polled = replace(scara, drive=replace(scara.drive, settings=replace(scara.drive.settings, estimates="polled")))
    assert rig_bus_load(polled).load == pytest.approx(0.5727)  # why the SCARA does not poll in realtime


def test_realtime_cyclic_estimates_are_fresh_with_their_age(rig: Rig) -> None:
    realtime = replace(rig, timing="realtime")
    link = StandInBus(realtime, lockstep=False, step_s=0.0002)
    drives = OdriveBus(link, realtime, clock=link.clock)
    drives.configure(2.0)
    link.sent.clear()
    reading = drives.read(link.clock() + 0.0015)
    assert reading.fresh == [True, True] and all(0.0 <= age < 0.0015 for age in reading.age_s)
    assert not any(m.is_remote_frame for m in link.sent)  # no RTRs
