"""ODrive CANSimple's frames by role (:mod:`drivers.frame_roles`), for the fault proxy.

An id is ``node << 5 | cmd``. The sample request is the RTR of Get_Encoder_Estimates and the
sample its data frame under the same id (told apart by the remote flag); the command is
Set_Input_Torque, which also feeds the axis watchdog; the status the Heartbeat; control
Set_Axis_State, Set_Controller_Mode, Clear_Errors, Estop. A cycle starts at the RTR of the
rig's first axis (where the emulator samples the plant).

What CANSimple detects without CRC or counter: a frame of the wrong length (``dlc``) and a
NaN or infinite float (``value``). Position is float32 motor turns: no wrap, and a flipped bit
of its exponent or high mantissa makes a jump, of the low mantissa a small error.
"""

from __future__ import annotations

import struct
from typing import Callable

import can

from drivers.frame_roles import FrameRoles, PositionField
from drivers.odrive import codec
from drivers.odrive.codec import CmdId
from drivers.odrive.settings import OdriveSettings
from drivers.rig import Rig

_FLOAT = struct.Struct("<f")
NODES = range(0, codec.NODE_ID_MAX + 1)


class PosEstimate(PositionField):
    """pos_estimate of Get_Encoder_Estimates (bytes 0..3, float32 motor turns)."""

    def __init__(self, counts_per_rev: dict[int, float]) -> None:
        self.counts_per_rev = counts_per_rev

    def read(self, node: int, data: bytes | bytearray) -> float:
        try:
            return codec.decode_encoder_estimates(data)[0]
        except codec.FrameError as error:
            raise ValueError(str(error)) from None

    def write(self, node: int, data: bytes | bytearray, position: float) -> bytes:
        out = bytearray(data)
        _FLOAT.pack_into(out, 0, position)
        return bytes(out)

    def from_counts(self, node: int, counts: float) -> float:
        return counts / self.counts_per_rev.get(node, 1.0)

    def bits(self, node: int, data: bytes | bytearray) -> range:
        return range(0, 32)

    def template(self, node: int) -> bytes:
        return codec.encode_encoder_estimates(0.0, 0.0)


def frame_roles(rig: Rig) -> FrameRoles:
    """ODrive's roles on ``rig`` (its first axis starts a cycle; the heartbeat period bounds how
    late an axis's error reaches the controller)."""
    settings = rig.drive.settings
    heartbeat_s = settings.heartbeat_period_s if isinstance(settings, OdriveSettings) else 0.1
    amps_per_nm = {j.node_id: 1.0 / j.torque_constant_nm_per_a for j in rig.joints}
    first = codec.arbitration_id(rig.joints[0].node_id, CmdId.GET_ENCODER_ESTIMATES)

    def of(*cmds: CmdId) -> Callable[[int], frozenset[int]]:
        return lambda node: frozenset(codec.arbitration_id(node, cmd) for cmd in cmds)

    def cycle_start(msg: can.Message) -> bool:
        return msg.arbitration_id == first and msg.is_remote_frame and not msg.is_extended_id

    def decode_command(msg: can.Message) -> tuple[int, float] | None:
        node, cmd = codec.split_id(msg.arbitration_id)
        scale = amps_per_nm.get(node)
        if scale is None or cmd != CmdId.SET_INPUT_TORQUE or msg.is_remote_frame or msg.is_extended_id:
            return None
        try:
            return node, codec.decode_set_input_torque(msg.data) * scale
        except codec.FrameError:
            return None

    estimates = of(CmdId.GET_ENCODER_ESTIMATES)
    return FrameRoles(
        protocol="odrive",
        nodes=NODES,
        shared={},
        per_node={
            "sample-request": estimates,
            "sample": estimates,
            "command": of(CmdId.SET_INPUT_TORQUE),
            "watchdog-feed": of(CmdId.SET_INPUT_TORQUE),
            "status": of(CmdId.HEARTBEAT),
            "control": of(CmdId.SET_AXIS_STATE, CmdId.SET_CONTROLLER_MODE, CmdId.CLEAR_ERRORS, CmdId.ESTOP),
        },
        any_of_node=lambda node: frozenset(node << codec.CMD_ID_BITS | cmd for cmd in range(1 << codec.CMD_ID_BITS)),
        cycle_start=cycle_start,
        position=PosEstimate({j.node_id: j.counts_per_motor_rev for j in rig.joints}),
        decode_command=decode_command,
        position_modulus=None,
        detects=frozenset(("length", "range")),
        fault_report_s=heartbeat_s,
        babble_id=0x180,
        remote={"sample-request": True, "sample": False},
        notes={
            "wrap": "float32 turns do not wrap",
            "drive-fault": f"an axis's error reaches the controller in its next Heartbeat (≤ {heartbeat_s * 1e3:g} ms)",
        },
    )
