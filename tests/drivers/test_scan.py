"""Each protocol's ``scan`` against its emulated drives on python-can's virtual bus, in one
process: the emulator co-hosted on the scan's bus (:class:`plant_emulator.cohosted.CoHostedBus`),
so it answers while the scan listens. The emulator is given a rig that differs from the one the
scan compares with: a drive missing, a wrong identity, a foreign node."""

from __future__ import annotations

import itertools
from dataclasses import replace
from typing import Any, Callable, Iterator

import can
import pytest

from drivers.registry import protocol
from drivers.rig import Rig, load_rig
from drivers.scan import FoundDrive
from hil_common.robots import load_robot
from plant_emulator.cohosted import CoHostedBus, LeanVirtualBus, emulator_turn
from plant_emulator.emulator import Emulator

RIGS = {"hil-drive": "scara", "cia402": "scara-cia402", "odrive": "scara-odrive"}
LISTEN_S = 0.25
_channels = itertools.count()


class ScannedEmulator:
    """The emulator of ``emulated`` and a scan bus on one virtual channel."""

    def __init__(self, emulated: Rig, boot_first: bool = False) -> None:
        channel = f"scan-test-{next(_channels)}"
        self.emulator_bus = LeanVirtualBus(channel=channel)
        self.emulator = Emulator(emulated, load_robot(emulated.robot), self.emulator_bus, (1.0, -1.0), (0.0, 0.0))
        if boot_first:  # the drives' boot-ups went out before the scan's bus existed
            self.emulator.poll(0.0)
        self.bus = CoHostedBus(
            LeanVirtualBus(channel=channel), emulator_turn(self.emulator, self.emulator_bus, emulated.period_s)
        )

    def scan(self, rig: Rig | None, name: str, probe: bool = False) -> dict[int, FoundDrive]:
        scanner = protocol(name).scanner()
        assert scanner is not None
        return {f.node: f for f in scanner(self.bus, rig, LISTEN_S, probe=probe)}

    def close(self) -> None:
        self.bus.shutdown()
        self.emulator_bus.shutdown()


@pytest.fixture
def scanned() -> Iterator[Callable[..., ScannedEmulator]]:
    made: list[ScannedEmulator] = []

    def make(emulated: Rig, boot_first: bool = False) -> ScannedEmulator:
        made.append(ScannedEmulator(emulated, boot_first))
        return made[-1]

    yield make
    for b in made:
        b.close()


def _move_node(rig: Rig, index: int, node: int) -> Rig:
    joints = list(rig.joints)
    joints[index] = replace(joints[index], node_id=node)
    return replace(rig, joints=tuple(joints))


def _wrong_identity(rig: Rig) -> Rig:
    """joint1's drive another one than the rig's: serial (cia402), board (odrive), gear (hil-drive: its CRC)."""
    settings: Any = rig.drive.settings
    if rig.drive.protocol == "cia402":
        first = replace(settings.joints[0], serial=9999)
        return replace(rig, drive=replace(rig.drive, settings=replace(settings, joints=(first, *settings.joints[1:]))))
    if rig.drive.protocol == "odrive":
        first = replace(settings.joints[0], hw_version=(3, 6, 56))
        return replace(rig, drive=replace(rig.drive, settings=replace(settings, joints=(first, *settings.joints[1:]))))
    joints = list(rig.joints)
    joints[0] = replace(joints[0], gear_ratio=50.0)
    return replace(rig, joints=tuple(joints))


@pytest.mark.parametrize("name", RIGS)
def test_every_drive_of_the_rig_found_and_matching(scanned: Callable[..., ScannedEmulator], name: str) -> None:
    rig = load_rig(RIGS[name])
    found = scanned(rig).scan(rig, name)
    assert sorted(found) == [1, 2]
    for node, joint in zip((1, 2), ("joint1", "joint2")):
        assert found[node].expected == "yes" and found[node].joint == joint and found[node].seen
        assert found[node].differences == ()
        assert found[node].fault == "none"


@pytest.mark.parametrize(
    "name, state, identity",
    [
        ("hil-drive", "disabled", "config CRC 0x"),
        (
            "cia402",
            "pre-operational, switch on disabled",
            "type 0x00020192, vendor 0x000004A1, product 0x00402001, revision 0x00010000, serial 1001",
        ),
        ("odrive", "idle", "hw 4.4.58, fw 0.6.10, protocol 2"),
    ],
)
def test_what_each_protocol_reports(
    scanned: Callable[..., ScannedEmulator], name: str, state: str, identity: str
) -> None:
    rig = load_rig(RIGS[name])
    node1 = scanned(rig).scan(rig, name)[1]
    assert node1.state == state
    assert node1.identity.startswith(identity)
    if name == "hil-drive":
        assert node1.details["config_crc"] == rig.config_crc(rig.joints[0])


@pytest.mark.parametrize("name", RIGS)
def test_a_silent_drive_is_missing(scanned: Callable[..., ScannedEmulator], name: str) -> None:
    rig = load_rig(RIGS[name])
    b = scanned(rig)
    b.emulator.drive_set.silent[1] = True  # joint2's transceiver is dead
    found = b.scan(rig, name)
    assert found[1].expected == "yes"
    assert found[2].expected == "missing" and not found[2].seen
    assert found[2].differences == ("no answer from node 2 (joint2)",)


@pytest.mark.parametrize(
    "name, difference",
    [
        ("hil-drive", "configuration CRC 0x"),
        ("cia402", "serial number 0x1018:04 (identity) is 0x0000270F, the rig gives 0x000003E9"),
        ("odrive", "hardware 3.6.56 (rig: 4.4.58)"),
    ],
)
def test_a_wrong_identity_is_a_mismatch(scanned: Callable[..., ScannedEmulator], name: str, difference: str) -> None:
    rig = load_rig(RIGS[name])
    found = scanned(_wrong_identity(rig)).scan(rig, name)
    assert found[1].expected == "mismatch"
    assert len(found[1].differences) == 1 and found[1].differences[0].startswith(difference)
    assert found[2].expected == "yes"


@pytest.mark.parametrize("name", RIGS)
def test_a_foreign_node_is_listed_and_the_rigs_missing(scanned: Callable[..., ScannedEmulator], name: str) -> None:
    rig = load_rig(RIGS[name])
    found = scanned(_move_node(rig, 1, 5)).scan(rig, name)
    assert [(n, f.expected, f.joint) for n, f in found.items()] == [
        (1, "yes", "joint1"),
        (2, "missing", "joint2"),
        (5, "no", None),
    ]


@pytest.mark.parametrize("name", RIGS)
def test_without_a_rig_every_node_is_foreign(scanned: Callable[..., ScannedEmulator], name: str) -> None:
    found = scanned(load_rig(RIGS[name])).scan(None, name)
    assert sorted(found) == [1, 2] and {f.expected for f in found.values()} == {"no"}


def test_cia402_probe_finds_a_node_whose_boot_up_was_missed(scanned: Callable[..., ScannedEmulator]) -> None:
    rig = load_rig("scara-cia402")
    b = scanned(_move_node(rig, 1, 42), boot_first=True)  # 0x1017 = 0: no heartbeats, boot-ups long gone
    plain = b.scan(rig, "cia402")
    assert sorted(plain) == [1, 2] and plain[1].expected == "yes" and plain[2].expected == "missing"
    assert plain[1].state == "no heartbeat, switch on disabled"  # the rig's node, read by SDO all the same
    probed = b.scan(rig, "cia402", probe=True)
    assert sorted(probed) == [1, 2, 42] and probed[42].expected == "no"
    assert probed[42].identity.endswith("serial 1002")


def test_scanning_commands_nothing(scanned: Callable[..., ScannedEmulator]) -> None:
    """After a scan the drives are where they were: hil-drive's emulator saw no frame at all."""
    rig = load_rig("scara")
    b = scanned(rig)
    b.scan(rig, "hil-drive")
    assert b.emulator.syncs == 0
    assert all(not d.enabled for d in b.emulator.drives)
    assert sum(b.emulator.drive_set.bus_rejected.values()) == 0


def test_bad_frames_under_a_status_id_are_not_believed(scanned: Callable[..., ScannedEmulator]) -> None:
    rig = load_rig("scara")
    b = scanned(rig)
    b.emulator_bus.send(can.Message(arbitration_id=0x280 + 9, is_extended_id=False, data=bytes(8)))  # CRC wrong
    found = b.scan(rig, "hil-drive")
    assert 9 not in found
