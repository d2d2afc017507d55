"""Bad input at the cia402 controller: heartbeats that stop (either way), EMCY, a PDO of the
wrong length, and arbitrary bytes on every id the controller listens to — a clear message
naming node and frame, zero torque and drives disabled, nothing acted on."""

from __future__ import annotations

import time

import can
import pytest
from cia402_helpers import CoHosted, cia402_rig
from hypothesis import given
from hypothesis import strategies as st

from drivers.cia402.bus import Cia402Bus
from drivers.cia402.emcy import encode_emcy


@pytest.fixture
def running():
    rig = cia402_rig()
    hosted = CoHosted(rig, wall_watchdog_s=rig.emulator.lockstep_wall_watchdog_s)  # as the emulator in lockstep
    bus = Cia402Bus(hosted.bus, rig)
    bus.configure(2.0)
    bus.enable(2.0)
    bus.read(10.0)
    yield rig, hosted, bus
    hosted.close()


def test_lost_controller_heartbeat_faults_the_drive_on_plant_time(running, monkeypatch):
    rig, hosted, bus = running
    monkeypatch.setattr(bus, "_send_heartbeat", lambda now_s: None)  # the controller falls silent
    bus.write([20.0, 0.0])
    for _ in range(round(rig.watchdog_s / rig.period_s) + 6):
        bus.read(10.0)
        bus.write([20.0, 0.0])
        if bus.fault_reported:
            break
    assert bus.fault_reported
    assert all(d.in_fault and d.torque_nm == 0.0 for d in hosted.drives.drives)
    faults = bus.drive_faults()
    assert faults[0].startswith("drive node 1 (joint1) fault: EMCY 0x8130 life guard error or heartbeat error")
    assert hosted.plant.plant_time_s <= rig.watchdog_s + 2 * rig.period_s  # plant time, not the wall
    monkeypatch.undo()
    bus.disable(0.5)
    bus.clear_fault(1.0)
    assert not bus.fault_reported and bus.drive_faults() == []
    assert [s.state for s in bus.drive_status()] == ["switch on disabled"] * 2
    bus.enable(1.0)  # and it runs again
    assert all(d.enabled for d in hosted.drives.drives)


def test_a_drive_whose_heartbeat_stops_is_a_fault(running):
    rig, hosted, bus = running
    # lockstep: a host stall stalls both ends, so the wall-clock limit is the rig's lockstep one
    assert rig.timing == "lockstep"
    assert (
        bus.heartbeat_timeout_s
        == max(rig.drive.settings.drive_heartbeat_timeout_s, rig.emulator.lockstep_wall_watchdog_s)
        == 1.0
    )
    hosted.drives.silent[1] = True
    until = time.monotonic() + bus.heartbeat_timeout_s + 0.02
    while time.monotonic() < until:  # the loop runs on (its heartbeat keeps drive 1 content)
        reading = bus.read(time.monotonic() + 0.01)
        bus.write([0.0, 0.0])
        time.sleep(0.005)
    reading = bus.read(time.monotonic() + 0.01)
    assert reading.fresh == [True, False]
    assert bus.fault_reported
    assert bus.drive_faults() == ["drive node 2 (joint2) fault: heartbeat lost (none for 1 s)"]
    assert hosted.drives.lost_frames[1] > 0  # the RPDOs addressed to it meanwhile (a SYNC is addressed to no one)
    bus.zero()
    with pytest.raises(Exception, match=r"drive node 2 \(joint2\): no SDO answer for 0x6040"):
        bus.disable(0.05)
    hosted.turn()
    assert not hosted.drives.drives[0].enabled and hosted.drives.drives[0].torque_nm == 0.0
    assert hosted.drives.lost_frames[1] >= 1


def test_emcy_is_a_named_fault(running):
    _, hosted, bus = running
    hosted.emulator_bus.send(can.Message(arbitration_id=0x81, is_extended_id=False, data=encode_emcy(0x4310, 0x09)))
    bus.read(10.0)
    assert bus.fault_reported
    assert bus.drive_faults() == [
        "drive node 1 (joint1) fault: EMCY 0x4310 excess temperature, drive, error register generic, temperature"
    ]
    assert bus.drive_status()[0].fault_code == 0x4310


def test_trip_internal_sends_emcy_and_faults(running):
    _, hosted, bus = running
    assert hosted.drives.drives[0].trip_internal()
    hosted.drives.announce(0, time.monotonic())
    bus.read(10.0)
    assert "EMCY 0x5000 device hardware" in bus.drive_faults()[0]
    assert bus.drive_status()[0].state == "fault"


def test_tpdo_of_the_wrong_length_is_corruption_and_not_acted_on(running):
    _, hosted, bus = running
    before = list(bus.reading.position_rad)
    slave = hosted.drives.drives[0]
    real_on_sync = slave.on_sync
    slave.on_sync = lambda *a: [(cob, data + b"\x00" if cob == 0x181 else data) for cob, data in real_on_sync(*a)]
    reading = bus.read(time.monotonic() + 0.05)
    assert reading.fresh == [False, True]
    assert reading.position_rad[0] == before[0]
    assert bus.health.corrupted == 1 and bus.health.rejected["dlc"] == 1


ROUTES = [0x81, 0x181, 0x581, 0x701, 0x182]


@pytest.mark.parametrize("cob_id", ROUTES)
def test_arbitrary_bytes_never_raise_nor_move_the_reading(running, cob_id, property_settings):
    _, hosted, bus = running
    before = list(bus.reading.position_rad)

    @property_settings
    @given(data=st.binary(max_size=8))
    def check(data):
        bus._handle(can.Message(arbitration_id=cob_id, is_extended_id=False, data=data))
        assert bus.reading.position_rad == before  # only read() moves it, from this cycle's TPDOs

    check()
    assert bus.health.rejected["unknown-id"] == 0
