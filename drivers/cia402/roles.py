"""cia402's frames by role (:mod:`drivers.frame_roles`), for the fault proxy.

CiA 301's predefined connection set on the rig's SYNC COB-ID: the sample request is the SYNC,
a joint's sample TPDO1 (statusword, position actual INT32), its velocity TPDO2, its command
RPDO1 (controlword, target torque ‰), its status the heartbeat and EMCY, its control NMT and
SDO; the drives' watchdog is fed by the controller's heartbeat (their consumer, 0x1016).

What a CANopen bus without CRC or counter detects: a PDO of the wrong length (``dlc``), a
statusword that is no CiA 402 state (``value``), and the CAN controller's own CRC (a frame
damaged *on the wire* never arrives). A payload changed before the wire (a gateway, a faulty
transceiver's buffer, this proxy) of the right length is a reading.
"""

from __future__ import annotations

import struct
from typing import Callable

import can

from drivers.cia402.objects import FunctionCode
from drivers.cia402.settings import Cia402Settings
from drivers.cia402.states import STATE_BITS, SW_FOLLOWS_COMMAND, SW_REMOTE, State, state_of
from drivers.frame_roles import FrameRoles, PositionField
from drivers.rig import Rig

#: TPDO1: statusword (UINT16) then position actual (INT32), little-endian.
_TPDO1_HEAD = struct.Struct("<Hi")
#: RPDO1: controlword (UINT16), target torque (INT16, ‰ of rated torque).
_RPDO1 = struct.Struct("<Hh")
#: Function codes that carry a node id.
_NODE_CODES = (
    FunctionCode.EMCY,
    FunctionCode.TPDO1,
    FunctionCode.RPDO1,
    FunctionCode.TPDO2,
    FunctionCode.RPDO2,
    FunctionCode.SDO_TX,
    FunctionCode.SDO_RX,
    FunctionCode.HEARTBEAT,
)
NODES = range(1, 128)


class PositionActual(PositionField):
    """0x6064 in TPDO1 (bytes 2..5, INT32 increments = motor encoder counts), wrapping at 2**32."""

    def __init__(self, length: int) -> None:
        self.length = length  # TPDO1's length [bytes]: 6, or 8 with torque actual

    def read(self, node: int, data: bytes | bytearray) -> float:
        if len(data) != self.length:
            raise ValueError(f"TPDO1 of node {node}: {len(data)} data bytes, expected {self.length}")
        statusword, position = _TPDO1_HEAD.unpack_from(data)
        if state_of(statusword) is None:
            raise ValueError(f"TPDO1 of node {node}: statusword 0x{statusword:04X} is no CiA 402 state")
        return float(position)

    def write(self, node: int, data: bytes | bytearray, position: float) -> bytes:
        out = bytearray(data)
        wrapped = (int(position) + 0x8000_0000) % 0x1_0000_0000 - 0x8000_0000
        struct.pack_into("<i", out, 2, wrapped)
        return bytes(out)

    def from_counts(self, node: int, counts: float) -> float:
        return counts

    def bits(self, node: int, data: bytes | bytearray) -> range:
        return range(16, 48)

    def template(self, node: int) -> bytes:
        return _TPDO1_HEAD.pack(STATE_BITS[State.OPERATION_ENABLED] | SW_REMOTE | SW_FOLLOWS_COMMAND, 0) + bytes(
            self.length - _TPDO1_HEAD.size
        )


def frame_roles(rig: Rig) -> FrameRoles:
    """cia402's roles on ``rig`` (its SYNC COB-ID, controller node, rated torques)."""
    settings = rig.drive.settings
    if not isinstance(settings, Cia402Settings):
        raise ValueError(f"rig {rig.name} has no cia402 settings (protocol {rig.drive.protocol!r})")
    sync_cob_id = settings.sync_cob_id
    # motor current [A] per ‰ of target torque, per node: rated torque / 1000 / kt
    amps_per_permille = {
        j.node_id: s.rated_torque_nm / 1000.0 / j.torque_constant_nm_per_a for j, s in zip(rig.joints, settings.joints)
    }

    def one(code: FunctionCode) -> Callable[[int], frozenset[int]]:
        return lambda node: frozenset((int(code) + node,))

    def cycle_start(msg: can.Message) -> bool:
        return (
            msg.arbitration_id == sync_cob_id
            and not msg.is_extended_id
            and not msg.is_remote_frame
            and not msg.is_error_frame
        )

    def decode_command(msg: can.Message) -> tuple[int, float] | None:
        node = msg.arbitration_id - int(FunctionCode.RPDO1)
        scale = amps_per_permille.get(node)
        if scale is None or msg.is_extended_id or msg.is_remote_frame or len(msg.data) != _RPDO1.size:
            return None
        return node, _RPDO1.unpack(msg.data)[1] * scale

    torque_actual = bool(getattr(settings, "torque_actual", False))
    return FrameRoles(
        protocol="cia402",
        nodes=NODES,
        shared={
            "sample-request": frozenset((sync_cob_id,)),
            "watchdog-feed": frozenset((int(FunctionCode.HEARTBEAT) + settings.controller_node_id,)),
            "control": frozenset((int(FunctionCode.NMT),)),
        },
        per_node={
            "sample": one(FunctionCode.TPDO1),
            "velocity": one(FunctionCode.TPDO2),
            "command": one(FunctionCode.RPDO1),
            "status": lambda node: frozenset((int(FunctionCode.HEARTBEAT) + node, int(FunctionCode.EMCY) + node)),
            "control": one(FunctionCode.SDO_RX),
        },
        any_of_node=lambda node: frozenset(int(code) + node for code in _NODE_CODES),
        cycle_start=cycle_start,
        position=PositionActual(8 if torque_actual else 6),
        decode_command=decode_command,
        position_modulus=1 << 32,
        position_signed=True,
        detects=frozenset(("length", "state")),
        fault_report_s=0.0,
        babble_id=0x180,
        notes={
            "wrap": "INT32 position actual modulo 2**32",
            "watchdog": "the drives' consumer heartbeat of the controller (0x1016); an RPDO stream that stops "
            "under live heartbeats is not a drive fault in CiA 301/402",
        },
    )
