"""Configuring the rig's drives with the ``canopen`` library: NMT, SDO, the object dictionary
from the EDS, PDO mapping — everything but the cyclic path.

Sharing the one bus
-------------------
canopen's ``Network`` normally owns a bus and runs a ``can.Notifier`` thread on it, and its
SDO client waits on a queue that thread fills. Here the bus is the caller's: a
``canopen.Network`` is made around it **without** ``connect()`` (which would open a bus of its
own), and a ``can.Notifier`` of our own feeds it for the length of :func:`configure_drives`
only, stopped (its thread joined) before the function returns. canopen's blocking SDO calls
then work unchanged. Afterwards nothing of canopen listens on the bus: the cyclic path
(:mod:`drivers.cia402.bus`) takes every frame itself, with its own codec, on the caller's
thread. A co-hosted emulator (``plant_emulator.cohosted``), which runs inside the bus's
``recv``, runs in the Notifier's thread meanwhile, and in the loop's afterwards: never both.

Sequence per drive (each step names the node and the object when it fails)
--------------------------------------------------------------------------
1. NMT reset node, wait for its boot-up (0x700 + node, state 0).
2. Read 0x1000: profile 402; 0x1018 sub 1-4 against the rig's identity; 0x6502 bit 9 (CST);
   0x6076 against the rig's rated torque (a mismatch is :class:`RigMismatchError`).
3. Write 0x1006 (period [µs]), 0x60C2 (period as value · 10^index s), 0x6072 (the rig's
   torque limit in ‰ of rated), 0x1017 (drive heartbeat [ms]), 0x1016 sub 1 (consumer of the
   controller's heartbeat: node << 16 | watchdog [ms]), 0x6007, 0x605A.
4. Remap: RPDO1 and the TPDOs of :func:`drivers.cia402.codec.cyclic_mapping`, synchronous
   (transmission type 1), predefined COB-IDs; the PDOs not used made invalid.
5. 0x6060 = 10 (CST), checked in 0x6061; 0x6071 = 0; a drive in FAULT is refused.
6. NMT start (OPERATIONAL): its TPDOs answer SYNCs from here on; its power stage stays off
   (SWITCH ON DISABLED).
"""

from __future__ import annotations

import math
import threading
import time
from typing import Any

import can

from drivers.cia402.codec import rig_mappings
from drivers.cia402.emcy import error_name
from drivers.cia402.objects import (
    MODE_CST,
    PDO_NOT_VALID,
    PROFILE_402,
    SUPPORTED_MODE_CST_BIT,
    TRANSMISSION_SYNC_EVERY,
    FunctionCode,
    NmtCommand,
    Obj,
    abort_text,
    load_eds,
    object_name,
)
from drivers.cia402.settings import Cia402Settings, JointCia402
from drivers.cia402.states import FAULT_STATES, state_of
from drivers.interface import DriveError, RigMismatchError
from drivers.rig import JointDrive, Rig

#: The Notifier's receive timeout [s]: how long stopping it may take.
NOTIFIER_TIMEOUT_S = 0.01
#: How long stopping the Notifier may wait for its thread [s]; the caller's thread takes the bus
#: over only after it (a slow machine can take far longer than NOTIFIER_TIMEOUT_S).
NOTIFIER_JOIN_S = 30.0
#: While waiting for a boot-up, the receive thread is checked this often [s].
BOOT_CHECK_S = 0.1

_IDENTITY_NAMES = ("vendor id", "product code", "revision", "serial number")


def interpolation_period(period_s: float) -> tuple[int, int]:
    """0x60C2 of ``period_s``: (value 1..255, index −6..0) with value · 10^index = period.

    Raises
    ------
    ValueError
        A period that is not a whole number of microseconds of this form.
    """
    for index in range(0, -7, -1):
        value = period_s / 10.0**index
        if abs(value - round(value)) < 1e-6 and 1 <= round(value) <= 255:
            return round(value), index
    raise ValueError(f"period {period_s} s cannot be written as value (1..255) · 10^index s (0x60C2)")


def max_torque_permille(joint: JointDrive, identity: JointCia402) -> int:
    """0x6072: the joint's current limit as motor torque, in ‰ of rated torque.

    Raises
    ------
    ValueError
        Beyond 32767 ‰ (what an INT16 target torque can ask).
    """
    permille = round(joint.current_limit_a * joint.torque_constant_nm_per_a / identity.rated_torque_nm * 1000)
    if not 1 <= permille <= 32767:
        raise ValueError(
            f"{joint.name}: a torque limit of {permille} ‰ of rated torque "
            f"({identity.rated_torque_mnm} mN·m) does not fit 1..32767 ‰"
        )
    return permille


class _Node:
    """One remote drive during configuration: canopen's node, and messages naming it."""

    def __init__(self, network: Any, joint: JointDrive, settings: Cia402Settings) -> None:
        import canopen

        self.joint = joint
        self.name = f"drive node {joint.node_id} ({joint.name})"
        self.node: Any = canopen.RemoteNode(joint.node_id, load_eds(settings.eds_path, joint.node_id))
        self.node.sdo.RESPONSE_TIMEOUT = settings.sdo_timeout_s
        network.add_node(self.node)
        self.booted = threading.Event()
        network.subscribe(FunctionCode.HEARTBEAT + joint.node_id, self._heartbeat)

    def _heartbeat(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if len(data) == 1 and data[0] == 0:
            self.booted.set()

    def _variable(self, index: int, subindex: int | None) -> Any:
        try:
            entry = self.node.sdo[index]
            return entry if subindex is None else entry[subindex]
        except KeyError:
            raise DriveError(f"{self.name}: the EDS has no object {object_name(index, subindex)}") from None

    def read(self, index: int, subindex: int | None = None) -> Any:
        """An object's value over SDO (upload)."""
        import canopen

        try:
            return self._variable(index, subindex).raw
        except canopen.SdoAbortedError as error:
            raise DriveError(
                f"{self.name}: SDO upload of {object_name(index, subindex)} refused, abort {abort_text(error.code)}"
            ) from None
        except canopen.SdoCommunicationError as error:
            raise DriveError(f"{self.name}: no SDO answer reading {object_name(index, subindex)} ({error})") from None

    def write(self, index: int, value: int, subindex: int | None = None) -> None:
        """Write an object over SDO (download)."""
        import canopen

        try:
            self._variable(index, subindex).raw = value
        except canopen.SdoAbortedError as error:
            raise DriveError(
                f"{self.name}: SDO download of {value} to {object_name(index, subindex)} refused, "
                f"abort {abort_text(error.code)}"
            ) from None
        except canopen.SdoCommunicationError as error:
            raise DriveError(f"{self.name}: no SDO answer writing {object_name(index, subindex)} ({error})") from None


def configure_drives(bus: can.BusABC, rig: Rig, timeout_s: float) -> None:
    """Configure every drive of ``rig`` on ``bus`` (the module docstring's sequence); they are
    OPERATIONAL and SWITCH ON DISABLED afterwards.

    Raises
    ------
    RigMismatchError
        Device type, identity, supported modes or rated torque are not the rig's.
    DriveError
        No boot-up, an SDO refused (its abort code as text) or unanswered, a drive in fault.
    """
    import canopen

    settings = rig.drive.settings
    assert isinstance(settings, Cia402Settings)
    network: Any = canopen.Network(bus)
    notifier = can.Notifier(bus, network.listeners, timeout=NOTIFIER_TIMEOUT_S)
    network.notifier = notifier
    try:
        nodes = [_Node(network, joint, settings) for joint in rig.joints]
        for node, identity, mapping in zip(nodes, settings.joints, rig_mappings(rig)):
            _reset(network, node, timeout_s)
            _check(node, identity)
            _write_parameters(node, identity, rig, settings)
            _map_pdos(node, mapping)
            _select_cst(node)
        for node in nodes:
            node.node.nmt.send_command(NmtCommand.START)
    finally:
        notifier.stop(NOTIFIER_JOIN_S)
        network.notifier = None


def _reset(network: Any, node: _Node, timeout_s: float) -> None:
    """NMT reset node, then wait for its boot-up; the Notifier's thread is watched meanwhile, so
    that a receive that failed (the frame that would have answered was never read) is reported
    as itself, not as a missing drive."""
    node.booted.clear()
    node.node.nmt.send_command(NmtCommand.RESET_NODE)
    deadline = time.monotonic() + timeout_s
    while not node.booted.wait(min(BOOT_CHECK_S, max(0.0, deadline - time.monotonic()))):
        failed = network.notifier.exception
        if failed is not None:
            raise DriveError(
                f"{node.name}: receiving stopped while waiting for its boot-up: {type(failed).__name__}: {failed}"
            ) from failed
        if time.monotonic() >= deadline:
            raise DriveError(
                f"{node.name}: no boot-up within {timeout_s:g} s of NMT reset node: "
                "is the drive (or the emulator) on the bus?"
            )


def _check(node: _Node, identity: JointCia402) -> None:
    device_type = node.read(Obj.DEVICE_TYPE)
    if device_type & 0xFFFF != PROFILE_402:
        raise RigMismatchError(
            f"{node.name}: device type {object_name(Obj.DEVICE_TYPE)} is 0x{device_type:08X} "
            f"(profile {device_type & 0xFFFF}), not a CiA 402 drive"
        )
    for sub, (name, expected) in enumerate(zip(_IDENTITY_NAMES, identity.identity), 1):
        got = node.read(Obj.IDENTITY, sub)
        if got != expected:
            raise RigMismatchError(
                f"{node.name}: {name} {object_name(Obj.IDENTITY, sub)} is 0x{got:08X}, "
                f"the rig gives 0x{expected:08X}: not the drive the rig describes"
            )
    modes = node.read(Obj.SUPPORTED_MODES)
    if not modes & SUPPORTED_MODE_CST_BIT:
        raise RigMismatchError(
            f"{node.name}: supported drive modes {object_name(Obj.SUPPORTED_MODES)} "
            f"0x{modes:08X} lack cyclic synchronous torque (bit 9)"
        )
    rated = node.read(Obj.RATED_TORQUE)
    if rated != identity.rated_torque_mnm:
        raise RigMismatchError(
            f"{node.name}: rated torque {object_name(Obj.RATED_TORQUE)} is {rated} mN·m, "
            f"the rig gives {identity.rated_torque_mnm} mN·m"
        )


def _write_parameters(node: _Node, identity: JointCia402, rig: Rig, settings: Cia402Settings) -> None:
    value, index = interpolation_period(rig.period_s)
    node.write(Obj.COMM_CYCLE_PERIOD, round(rig.period_s * 1e6))
    node.write(Obj.INTERPOLATION_PERIOD, value, 1)
    node.write(Obj.INTERPOLATION_PERIOD, index, 2)
    try:
        node.write(Obj.MAX_TORQUE, max_torque_permille(node.joint, identity))
    except ValueError as error:
        raise DriveError(f"{node.name}: {error}") from None
    node.write(Obj.PRODUCER_HEARTBEAT, settings.drive_heartbeat_ms)
    watchdog_ms = max(1, math.ceil(rig.watchdog_s * 1000 - 1e-6))
    node.write(Obj.CONSUMER_HEARTBEAT, settings.controller_node_id << 16 | watchdog_ms, 1)
    node.write(Obj.ABORT_CONNECTION, settings.abort_connection_option)
    node.write(Obj.QUICK_STOP_OPTION, settings.quick_stop_option)


def _map_pdos(node: _Node, mapping: Any) -> None:
    import canopen

    for maps, layouts, base in (
        (node.node.rpdo, mapping.rpdos, (FunctionCode.RPDO1, FunctionCode.RPDO2)),
        (node.node.tpdo, mapping.tpdos, (FunctionCode.TPDO1, FunctionCode.TPDO2)),
    ):
        for number in (1, 2):
            pdo = maps[number]
            pdo.clear()
            layout = layouts[number - 1] if number <= len(layouts) else None
            pdo.cob_id = layout.cob_id if layout is not None else base[number - 1] + node.joint.node_id
            pdo.trans_type = TRANSMISSION_SYNC_EVERY
            pdo.enabled = layout is not None
            for mapped in layout.objects if layout is not None else ():
                pdo.add_variable(mapped.index, mapped.subindex, mapped.bits)
            try:
                pdo.save()
            except canopen.SdoAbortedError as error:
                raise DriveError(f"{node.name}: mapping {pdo.name} refused, abort {abort_text(error.code)}") from None
            except canopen.SdoCommunicationError as error:
                raise DriveError(f"{node.name}: no SDO answer mapping {pdo.name} ({error})") from None
            if layout is None and not node.read(pdo.com_record.od.index, 1) & PDO_NOT_VALID:
                raise DriveError(f"{node.name}: {pdo.name} still valid after it was switched off")


def _select_cst(node: _Node) -> None:
    node.write(Obj.MODES_OF_OPERATION, MODE_CST)
    shown = node.read(Obj.MODES_DISPLAY)
    if shown != MODE_CST:
        raise DriveError(
            f"{node.name}: modes of operation display {object_name(Obj.MODES_DISPLAY)} shows "
            f"{shown} after 0x6060 = {MODE_CST} (cyclic synchronous torque)"
        )
    node.write(Obj.TARGET_TORQUE, 0)
    state = state_of(node.read(Obj.STATUSWORD))
    if state in FAULT_STATES:
        code = node.read(Obj.ERROR_CODE)
        raise DriveError(
            f"{node.name} is in fault ({error_name(code)}, 0x603F = 0x{code:04X}); clear the fault before starting"
        )
