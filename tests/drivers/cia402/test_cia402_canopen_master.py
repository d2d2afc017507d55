"""Independent check: canopen's own master (``canopen.Network``, ``BaseNode402`` with the shipped
EDS) configures our emulated drive over SDO, remaps its PDOs, brings it to OPERATION ENABLED
and reads its TPDOs after SYNCs — a third-party master accepts our slave."""

from __future__ import annotations

import time

import canopen
import pytest
from canopen.profiles.p402 import BaseNode402
from cia402_helpers import ServedDrives, cia402_rig, new_channel

from drivers.cia402.objects import GENERIC_SERVO_EDS


@pytest.fixture
def master_and_drives():
    channel = new_channel()
    rig = cia402_rig()
    with ServedDrives(rig, channel) as served:
        network = canopen.Network()
        network.connect(interface="virtual", channel=channel)
        try:
            yield rig, network, served
        finally:
            network.disconnect()


def _boot_and_read_identity(node: BaseNode402) -> None:
    """Reset the node, then read its identity over SDO (expedited and segmented) and write a
    segmented download."""
    node.nmt.send_command(0x81)
    node.nmt.wait_for_bootup(2.0)
    assert node.sdo[0x1000].raw == 0x00020192
    assert node.sdo[0x1018][4].raw == 1001
    assert node.sdo[0x1008].raw == "hil generic CiA 402 servo"  # a segmented upload
    node.sdo.download(0x1006, 0, (1000).to_bytes(4, "little"), force_segment=True)  # segmented download
    assert node.sdo[0x1006].raw == 1000


def _remap_for_torque(node: BaseNode402):
    """TPDO1 = statusword + position actual + torque actual, RPDO1 = controlword + target torque,
    both synchronous; TPDO2 off. Returns (TPDO1, RPDO1)."""
    node.tpdo.read()
    node.rpdo.read()
    tpdo = node.tpdo[1]
    tpdo.clear()
    tpdo.add_variable(0x6041)
    tpdo.add_variable(0x6064)
    tpdo.add_variable(0x6077)
    tpdo.trans_type = 1
    tpdo.enabled = True
    tpdo.save()
    node.tpdo[2].enabled = False
    node.tpdo[2].save()
    rpdo = node.rpdo[1]
    rpdo.clear()
    rpdo.add_variable(0x6040)
    rpdo.add_variable(0x6071)
    rpdo.trans_type = 1
    rpdo.enabled = True
    rpdo.save()
    assert node.sdo[0x1A00][0].raw == 3 and node.sdo[0x1A00][3].raw == 0x60770010
    return tpdo, rpdo


def _start_in_torque_mode(node: BaseNode402, network: canopen.Network) -> None:
    """Cyclic synchronous torque (mode 10), zero target, a max torque; OPERATIONAL, and the
    first SYNC's TPDO1 shows SWITCH ON DISABLED."""
    node.sdo[0x6060].raw = 10
    assert node.sdo[0x6061].raw == 10
    node.sdo[0x6071].raw = 0
    node.sdo[0x6072].raw = 6660  # max torque: 3.33 N·m motor
    node.setup_402_state_machine(read_pdos=False)
    node.nmt.state = "OPERATIONAL"
    network.sync.transmit()
    time.sleep(0.05)
    assert node.state == "SWITCH ON DISABLED"


def test_canopen_master_configures_remaps_enables_and_reads_tpdos(master_and_drives):
    rig, network, served = master_and_drives
    node = BaseNode402(1, str(GENERIC_SERVO_EDS))
    network.add_node(node)
    time.sleep(0.05)  # the boot-up of the emulator's first housekeeping
    _boot_and_read_identity(node)
    tpdo, rpdo = _remap_for_torque(node)
    _start_in_torque_mode(node, network)
    network.sync.start(0.01)
    rpdo.start(0.01)  # a synchronous RPDO goes every cycle; it takes effect at the next SYNC
    try:
        node.state = "OPERATION ENABLED"  # canopen walks the table itself, watching TPDO1's statusword
        assert served.drives.drives[0].enabled
        rpdo[0x6071].raw = 2000  # 2 × rated: 1 N·m motor, 100 N·m at joint 1
        rpdo.update()
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline and served.drives.drives[0].torque_nm == 0.0:
            time.sleep(0.01)
        assert served.drives.drives[0].torque_nm == pytest.approx(100.0)
        tpdo.wait_for_reception(1.0)
        tpdo.wait_for_reception(1.0)
        counts = rig.joints[0].counts_from_home(0.3)
        assert tpdo[0x6064].raw == int(counts // 1) + rig.joints[0].home_count
        assert tpdo[0x6077].raw == 2000
        assert node.state == "OPERATION ENABLED"
    finally:
        rpdo.stop()
        network.sync.stop()


@pytest.mark.parametrize(
    "index, sub, value, code",
    [
        (0x6041, 0, 1, 0x06010002),  # read-only
        (0x2345, 0, 1, 0x06020000),  # no such object
        (0x1018, 7, 1, 0x06090011),  # no such sub-index
        (0x6007, 0, 9, 0x06090031),  # above the EDS's HighLimit
        (0x1A00, 1, 0x60640020, 0x08000022),  # a valid PDO's mapping
    ],
)
def test_refused_writes_abort_with_the_right_code(master_and_drives, index, sub, value, code):
    _, network, _ = master_and_drives
    node = network.add_node(1, str(GENERIC_SERVO_EDS))
    node.nmt.send_command(0x81)
    node.nmt.wait_for_bootup(2.0)
    with pytest.raises(canopen.SdoAbortedError) as error:
        node.sdo.download(index, sub, value.to_bytes(4 if index in (0x1A00,) else 2, "little"))
    assert error.value.code == code


def test_wrong_length_and_unmappable_are_refused(master_and_drives):
    _, network, served = master_and_drives
    node = network.add_node(1, str(GENERIC_SERVO_EDS))
    node.nmt.send_command(0x81)
    node.nmt.wait_for_bootup(2.0)
    with pytest.raises(canopen.SdoAbortedError) as error:
        node.sdo.download(0x6071, 0, b"\x01\x02\x03\x04")  # INT16 written with 4 bytes
    assert error.value.code == 0x06070012
    node.sdo[0x1A00][0].raw  # noqa: B018 readable
    node.sdo[0x1800][1].raw = 0x80000181  # invalidate, as a master must before remapping
    node.sdo[0x1A00][0].raw = 0
    node.sdo[0x1A00][1].raw = 0x10060020  # 0x1006 is not mappable
    with pytest.raises(canopen.SdoAbortedError) as error:
        node.sdo[0x1A00][0].raw = 1
    assert error.value.code == 0x06040041
    assert served.drives.drives[0].sdo.aborts[0x06040041] == 1
