"""Cia402Bus against the emulated drives (co-hosted on python-can's virtual bus, a stand-in
plant): configuration with canopen, enable, cycles, stops, and the refusals of bad input."""

from __future__ import annotations

import math
import time
from dataclasses import replace

import pytest
from cia402_helpers import CoHosted, cia402_rig

from drivers.cia402.bus import Cia402Bus
from drivers.cia402.settings import Cia402Settings
from drivers.interface import DriveError, RigMismatchError


@pytest.fixture
def rig():
    return cia402_rig()


@pytest.fixture
def hosted(rig):
    hosted = CoHosted(rig)
    yield hosted
    hosted.close()


def test_configure_enable_cycle_disable(rig, hosted):
    bus = Cia402Bus(hosted.bus, rig)
    bus.configure(2.0)
    assert [s.state for s in bus.drive_status()] == ["switch on disabled"] * 2
    slave = hosted.drives.drives[0]
    assert slave.store[0x1006, 0] == 1000 and slave.store[0x60C2, 1] == 1 and slave.store[0x60C2, 2] == -3
    assert slave.store[0x6072, 0] == 6660 and hosted.drives.drives[1].store[0x6072, 0] == 3140
    assert slave.store[0x1016, 1] == (100 << 16 | 20) and slave.store[0x1017, 0] == 50
    assert slave.store[0x6061, 0] == 10
    bus.enable(2.0)
    assert all(d.enabled for d in hosted.drives.drives)
    reading = bus.read(10.0)
    assert reading.fresh == [True, True]
    assert reading.position_rad == pytest.approx([0.3, -1.2], abs=2 / rig.joints[0].counts_per_rad)
    currents = bus.write([10.0, -5.0])
    assert currents == pytest.approx([0.5, 0.25])  # 10 N·m / (0.2 · 100); joint 2 mounted the other way
    assert hosted.drives.drives[0].torque_nm == 0.0  # CiA 301: not before the next SYNC
    bus.read(10.0)
    assert hosted.drives.drives[0].torque_nm == pytest.approx(10.0)
    assert hosted.drives.drives[1].torque_nm == pytest.approx(-5.0)
    assert hosted.plant.torques[-1] == (0.0, 0.0)  # the period before: zero torque in force
    bus.read(10.0)
    assert hosted.plant.torques[-1] == pytest.approx((10.0, -5.0))  # one period of transport delay
    bus.write([1000.0, -1000.0])  # saturated at 0x6072
    bus.read(10.0)
    assert hosted.drives.drives[0].torque_nm == pytest.approx(333.0)
    assert hosted.drives.drives[1].torque_nm == pytest.approx(-157.0)
    bus.zero()
    hosted.turn()  # co-hosted: the drives handle frames at the controller's next receive
    assert hosted.drives.drives[0].torque_nm == 0.0  # the zero() SYNC applied it at once
    bus.disable(1.0)
    assert not any(d.enabled for d in hosted.drives.drives)
    assert not bus.fault_reported, bus.drive_faults()
    assert bus.health.corrupted == 0


def test_torque_resolution_and_nan(rig, hosted):
    bus = Cia402Bus(hosted.bus, rig)
    bus.configure(2.0)
    bus.enable(2.0)
    bus.read(10.0)
    bus.write([0.024, 0.026])  # 0.05 N·m per ‰ at the joint: rounds to 0 and 1 ‰
    bus.read(10.0)
    assert hosted.drives.drives[0].torque_nm == 0.0
    assert hosted.drives.drives[1].torque_nm == pytest.approx(0.05)
    with pytest.raises(ValueError):
        bus.write([math.nan, 0.0])


@pytest.mark.parametrize(
    "change, message",
    [
        (
            lambda s: s.store.__setitem__((0x1000, 0), 0x00020191),
            r"device type 0x1000 \(device type\) is 0x00020191 \(profile 401\), not a CiA 402 drive",
        ),
        (lambda s: s.store.__setitem__((0x1018, 4), 999), r"serial number 0x1018:04 .* 0x000003E7"),
        (
            lambda s: s.store.__setitem__((0x6502, 0), 0x1AD & ~0x200),
            r"supported drive modes 0x6502 .* 0x000001AD lack cyclic synchronous torque",
        ),
        (lambda s: s.store.__setitem__((0x6076, 0), 400), r"rated torque .* 400 mN·m, the rig gives 500"),
    ],
)
def test_a_drive_that_is_not_the_rigs_is_refused(rig, hosted, change, message):
    slave = hosted.drives.drives[1]
    original = slave.store.reset

    def reset_and_change(low, high):
        original(low, high)
        change(slave)

    slave.store.reset = reset_and_change  # survives the NMT reset node of configure
    with pytest.raises(RigMismatchError, match=r"drive node 2 \(joint2\): " + message):
        Cia402Bus(hosted.bus, rig).configure(2.0)


def test_an_sdo_refused_names_node_object_and_abort_text(rig, hosted):
    slave = hosted.drives.drives[0]
    slave.store.od[0x6007].max = 0  # this drive takes no abort connection option 1
    try:
        with pytest.raises(
            DriveError,
            match=r"drive node 1 \(joint1\): SDO download of 1 to 0x6007 \(abort connection\) "
            r"refused, abort 0x06090031 \(value of parameter written too high",
        ):
            Cia402Bus(hosted.bus, rig).configure(2.0)
    finally:
        slave.store.od[0x6007].max = 3


def test_no_drive_no_bootup(rig):
    hosted = CoHosted(rig)
    hosted.drives.silent[0] = True
    try:
        with pytest.raises(DriveError, match=r"drive node 1 \(joint1\): no boot-up within 0.3 s"):
            Cia402Bus(hosted.bus, rig).configure(0.3)
    finally:
        hosted.close()


@pytest.mark.filterwarnings("ignore::pytest.PytestUnhandledThreadExceptionWarning")  # the Notifier's, on purpose
def test_a_receive_that_fails_during_the_reset_is_reported_as_itself(rig, hosted):
    # The co-hosted drives' turn runs inside the Notifier thread's receive: if it raises, that
    # thread stops and no boot-up can be read. The error says so at once, not after the timeout.
    slave = hosted.drives.drives[0]

    def broken(command, now_s):
        raise RuntimeError("emulated drive broke")

    slave.on_nmt = broken
    started = time.monotonic()
    with pytest.raises(
        DriveError,
        match=r"drive node 1 \(joint1\): receiving stopped while waiting for its boot-up: RuntimeError: emulated drive broke",
    ):
        Cia402Bus(hosted.bus, rig).configure(30.0)
    assert time.monotonic() - started < 5.0


def test_bad_rig_settings_refused(rig, hosted):
    settings = rig.drive.settings
    assert isinstance(settings, Cia402Settings)
    slow = replace(rig, drive=replace(rig.drive, settings=replace(settings, controller_heartbeat_s=0.02)))
    with pytest.raises(DriveError, match="controller_heartbeat_s"):
        Cia402Bus(hosted.bus, slow)
    clash = replace(rig, drive=replace(rig.drive, settings=replace(settings, controller_node_id=2)))
    with pytest.raises(DriveError, match="controller_node_id 2"):
        Cia402Bus(hosted.bus, clash)
