"""hil-drive's frames by role (:mod:`drivers.frame_roles`), for the fault proxy.

Every node id of the protocol (1..127) has its ids, not only the rig's: a fault may name a
foreign node (a spoofed frame as node 3). ENCODER frames carry a 24-bit count and a CRC over
id and payload; a rewritten count is signed again, as a faulty encoder's drive would.
"""

from __future__ import annotations

from typing import Callable

import can

from drivers.frame_roles import FrameRoles, PositionField
from drivers.protocol import ENCODER_MODULUS, NODE_ID_RANGE, FrameError, FunctionCode, NodeCodec
from drivers.rig import Rig

#: Function codes that carry a node id.
NODE_CODES = tuple(code for code in FunctionCode if code != FunctionCode.SYNC)

_CODECS = {node: NodeCodec(node) for node in NODE_ID_RANGE}


class EncoderCount(PositionField):
    """The 24-bit count of an ENCODER frame (bytes 0..2); the CRC recomputed on write."""

    def read(self, node: int, data: bytes | bytearray) -> float:
        try:
            return float(_CODECS[node].decode_encoder(data).count)
        except FrameError as error:
            raise ValueError(str(error)) from None

    def write(self, node: int, data: bytes | bytearray, position: float) -> bytes:
        codec = _CODECS[node]
        frame = codec.decode_encoder(data)
        return codec.encode_encoder(int(position), frame.sync_counter, frame.status)

    def from_counts(self, node: int, counts: float) -> float:
        return counts

    def bits(self, node: int, data: bytes | bytearray) -> range:
        return range(0, 24)

    def template(self, node: int) -> bytes:
        return _CODECS[node].encode_encoder(0, 0, 0)


def _ids(code: FunctionCode) -> Callable[[int], frozenset[int]]:
    def ids(node: int) -> frozenset[int]:
        return frozenset((int(code) + node,))

    return ids


def _is_sync(msg: can.Message) -> bool:
    return (
        msg.arbitration_id == FunctionCode.SYNC
        and not msg.is_extended_id
        and not msg.is_remote_frame
        and not msg.is_error_frame
    )


def _decode_command(msg: can.Message) -> tuple[int, float] | None:
    code_node = msg.arbitration_id - int(FunctionCode.CURRENT_CMD)
    codec = _CODECS.get(code_node)
    if codec is None or msg.is_extended_id or msg.is_remote_frame:
        return None
    try:
        return code_node, codec.decode_current_cmd(msg.data).current_a
    except FrameError:  # a corrupted copy: the drive rejects it too
        return None


def _node_ids(node: int) -> frozenset[int]:
    return frozenset(int(code) + node for code in NODE_CODES)


def frame_roles(rig: Rig | None = None) -> FrameRoles:
    """hil-drive's roles (the same on every rig: ``rig`` is not needed)."""
    per_node = {
        role: _ids(code)
        for role, code in (
            ("sample", FunctionCode.ENCODER),
            ("command", FunctionCode.CURRENT_CMD),
            ("status", FunctionCode.STATUS),
            ("control", FunctionCode.DRIVE_CONTROL),
            ("velocity", FunctionCode.VELOCITY),
            ("watchdog-feed", FunctionCode.CURRENT_CMD),
        )
    }
    return FrameRoles(
        protocol="hil-drive",
        nodes=NODE_ID_RANGE,
        shared={"sample-request": frozenset((int(FunctionCode.SYNC),))},
        per_node=per_node,
        any_of_node=_node_ids,
        cycle_start=_is_sync,
        position=EncoderCount(),
        decode_command=_decode_command,
        position_modulus=ENCODER_MODULUS,
        detects=frozenset(("crc", "counter", "length", "range")),
        fault_report_s=0.0,
        babble_id=0x180,
        notes={"wrap": "24-bit count modulo 2**24"},
    )


#: hil-drive's roles: the fault proxy's default (``hil fault-proxy`` without a rig).
ROLES = frame_roles()
