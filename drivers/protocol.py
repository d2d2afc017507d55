"""Fast, pure codecs of the drive protocol declared in ``drivers/hil_drive.dbc``.

The DBC file is the one source of truth for ids, layouts and scaling; these ``struct`` codecs
are verified against it byte for byte by cantools in ``tests/drivers/test_protocol_dbc.py``.
Identifiers are CANopen style, ``function code + node id``. Every frame but SYNC ends in a
CRC-8 that also covers the frame id (:mod:`drivers.crc`), so a good payload under a wrong id is
rejected as a bad CRC.

Decoders take the payload of a frame whose id is already known (:func:`split_id`) and raise a
:class:`FrameError` whose ``kind`` names what was wrong; they never act on a bad frame.
"""

from __future__ import annotations

import math
import struct
from enum import IntEnum, IntFlag
from pathlib import Path
from typing import NamedTuple

from drivers.crc import CRC8_TABLE, CRC8_XOR_OUT, id_register

#: The DBC file these codecs implement.
DBC_PATH = Path(__file__).with_name("hil_drive.dbc")

#: Node ids are 7 bits (CANopen); 0 is the broadcast address and not a drive.
NODE_ID_RANGE = range(1, 128)

#: Encoder counts wrap modulo this (a 24-bit field).
ENCODER_MODULUS = 1 << 24

#: Current fields are signed 16-bit in 1 mA per bit.
CURRENT_A_PER_BIT = 0.001
CURRENT_RAW_MAX = 32767

#: Alive counters wrap modulo this (4 bits); SYNC counters modulo :data:`SYNC_MODULUS`.
ALIVE_MODULUS = 16
SYNC_MODULUS = 256


class FunctionCode(IntEnum):
    """Base identifiers; a node's frame id is ``code + node``."""

    SYNC = 0x080
    ENCODER = 0x180
    CURRENT_CMD = 0x200
    STATUS = 0x280
    DRIVE_CONTROL = 0x300
    VELOCITY = 0x380


class DriveState(IntEnum):
    """The drive state machine: disabled → enabled → fault."""

    DISABLED = 0
    ENABLED = 1
    FAULT = 2


class FaultCode(IntEnum):
    """Why a drive is in fault."""

    NONE = 0
    WATCHDOG = 1  # no valid CURRENT_CMD for watchdog_s
    QUICK_STOP = 2  # a DRIVE_CONTROL quick-stop
    BAD_COMMAND = 3  # a command the state machine refuses (e.g. enable while in fault)
    INTERNAL = 4  # the drive's own protection tripped: over-current, over-temperature, power stage


class ControlCommand(IntEnum):
    """Commands of DRIVE_CONTROL."""

    ENABLE = 1
    DISABLE = 2
    CLEAR_FAULT = 3
    QUICK_STOP = 4


class EncoderStatus(IntFlag):
    """Status bits of an ENCODER frame (byte 4)."""

    ENABLED = 0x1
    FAULT = 0x2
    CURRENT_LIMITED = 0x4
    COMMAND_STALE = 0x8


class FrameError(ValueError):
    """A frame that must not be acted on.

    Parameters
    ----------
    kind
        What was wrong, one of :data:`FRAME_ERROR_KINDS`; bad frames are counted per kind.
    message
        One line naming the frame and the fault.
    """

    def __init__(self, kind: str, message: str) -> None:
        self.kind = kind
        super().__init__(message)


#: Every kind of bad frame, counted separately by both ends.
FRAME_ERROR_KINDS = (
    "dlc",  # wrong data length
    "crc",  # CRC-8 mismatch (corrupted, or sent under another node's id)
    "value",  # a field outside its declared values
    "stale",  # an ENCODER answering an older SYNC, or an older alive counter
    "repeated",  # a repeated alive counter, or a second ENCODER for the same SYNC
    "unknown-id",  # an id this node does not expect
    "error-frame",  # a CAN error frame
    "remote",  # a remote-transmission request
)


class EncoderFrame(NamedTuple):
    """A decoded ENCODER payload."""

    count: int  # type: ignore[assignment]  # raw count modulo 2**24; shadows tuple.count on purpose
    sync_counter: int  # the SYNC it answers, modulo 256
    status: int  # EncoderStatus bits


class VelocityFrame(NamedTuple):
    """A decoded VELOCITY payload."""

    velocity_rad_s: float  # motor shaft velocity, a multiple of 1 µrad/s
    sync_counter: int  # the SYNC it answers, modulo 256


class CurrentCommand(NamedTuple):
    """A decoded CURRENT_CMD payload."""

    current_a: float  # setpoint, a multiple of 1 mA
    alive: int  # alive counter, modulo 16


class StatusFrame(NamedTuple):
    """A decoded STATUS payload."""

    state: DriveState
    fault: FaultCode
    current_a: float  # measured motor current
    config_crc: int  # CRC-16 of the drive's configuration
    rejected_frames: int  # frames the drive rejected, saturating at 255


def frame_id(code: FunctionCode, node: int) -> int:
    """The 11-bit id of ``code`` for ``node`` (SYNC has no node: pass 0)."""
    return int(code) + node


def split_id(can_id: int) -> tuple[FunctionCode, int]:
    """(function code, node) of an 11-bit id.

    Raises
    ------
    FrameError
        ``unknown-id`` when the id is no frame of this protocol.
    """
    if can_id == FunctionCode.SYNC:
        return FunctionCode.SYNC, 0
    node = can_id & 0x7F
    try:
        code = FunctionCode(can_id - node)
    except ValueError:
        raise FrameError("unknown-id", f"id 0x{can_id:03X} is not a frame of the drive protocol") from None
    if code == FunctionCode.SYNC or node == 0:
        raise FrameError("unknown-id", f"id 0x{can_id:03X} names no drive node")
    return code, node


def encode_sync(counter: int) -> bytes:
    """SYNC payload: the cycle counter modulo 256."""
    return bytes((counter % SYNC_MODULUS,))


def decode_sync(data: bytes | bytearray) -> int:
    """The counter of a SYNC payload.

    Raises
    ------
    FrameError
        ``dlc`` unless exactly one byte.
    """
    if len(data) != 1:
        raise FrameError("dlc", f"SYNC with {len(data)} data bytes, expected 1")
    return data[0]


_CMD = struct.Struct("<hB")
_ENCODER = struct.Struct("<HBBB")  # count low 16 bits, count high 8 bits, sync, status
_STATUS = struct.Struct("<BBhHB")
_VELOCITY = struct.Struct("<iB")
#: VELOCITY fields are signed 32-bit in 1 µrad/s per bit.
VELOCITY_RAD_S_PER_BIT = 1e-6
VELOCITY_RAW_MAX = 2**31 - 1
_FROM_MA = CURRENT_A_PER_BIT
_STATES = tuple(DriveState)  # values 0.. in order: a tuple index is cheaper than DriveState(x)
_FAULTS = tuple(FaultCode)
assert all(member.value == i for members in (_STATES, _FAULTS) for i, member in enumerate(members))


class NodeCodec:
    """Encoders and decoders of one node's frames, with its ids and CRC prefix precomputed.

    Parameters
    ----------
    node
        The drive's node id, 1..127.
    """

    def __init__(self, node: int) -> None:
        if node not in NODE_ID_RANGE:
            raise ValueError(f"node id {node} outside 1..127")
        self.node = node
        self.encoder_id = frame_id(FunctionCode.ENCODER, node)
        self.current_cmd_id = frame_id(FunctionCode.CURRENT_CMD, node)
        self.status_id = frame_id(FunctionCode.STATUS, node)
        self.drive_control_id = frame_id(FunctionCode.DRIVE_CONTROL, node)
        self.velocity_id = frame_id(FunctionCode.VELOCITY, node)
        self._encoder_crc = id_register(self.encoder_id)
        self._current_cmd_crc = id_register(self.current_cmd_id)
        self._status_crc = id_register(self.status_id)
        self._drive_control_crc = id_register(self.drive_control_id)
        self._velocity_crc = id_register(self.velocity_id)

    @staticmethod
    def _crc(register: int, data: bytes | bytearray, length: int) -> int:
        table = CRC8_TABLE
        for byte in data[:length]:  # a slice's iterator beats indexing by a range's
            register = table[register ^ byte]
        return register ^ CRC8_XOR_OUT

    def _check(self, name: str, data: bytes | bytearray, length: int, register: int) -> None:
        if len(data) != length:
            raise FrameError("dlc", f"{name} of node {self.node} with {len(data)} data bytes, expected {length}")
        if self._crc(register, data, length - 1) != data[length - 1]:
            raise FrameError("crc", f"{name} of node {self.node} fails its CRC-8: {bytes(data).hex()}")

    # CURRENT_CMD ---------------------------------------------------------------------------

    def encode_current_cmd(self, current_a: float, alive: int) -> bytes:
        """CURRENT_CMD payload: ``current_a`` rounded to 1 mA, alive counter modulo 16.

        Raises
        ------
        ValueError
            When the current does not fit the field (±32.767 A) or is not finite: a command
            that cannot be encoded is never sent.
        """
        scaled = current_a * 1000.0
        # Open bounds: ±32767.5 would round to ±32768; false for NaN, so NaN and ±inf raise here.
        if not -CURRENT_RAW_MAX - 0.5 < scaled < CURRENT_RAW_MAX + 0.5:
            raise ValueError(f"current {current_a} A of node {self.node} outside ±32.767 A")
        raw = round(scaled)
        body = _CMD.pack(raw, alive & 0x0F)
        table = CRC8_TABLE
        register = table[table[table[self._current_cmd_crc ^ body[0]] ^ body[1]] ^ body[2]]
        return body + bytes((register ^ CRC8_XOR_OUT,))

    def decode_current_cmd(self, data: bytes | bytearray) -> CurrentCommand:
        """Setpoint and alive counter of a CURRENT_CMD payload.

        Raises
        ------
        FrameError
            ``dlc``, ``crc``, or ``value`` when the reserved bits are set.
        """
        self._check("CURRENT_CMD", data, 4, self._current_cmd_crc)
        raw, alive = _CMD.unpack_from(data)
        if alive & 0xF0:
            raise FrameError("value", f"CURRENT_CMD of node {self.node} has reserved bits set: {bytes(data).hex()}")
        return CurrentCommand(raw * _FROM_MA, alive)

    # ENCODER -------------------------------------------------------------------------------

    def encode_encoder(self, count: int, sync_counter: int, status: int) -> bytes:
        """ENCODER payload: ``count`` modulo 2**24, the SYNC counter answered, status bits.

        Raises
        ------
        ValueError
            For status bits outside :class:`EncoderStatus` (bits 4..7 are reserved).
        """
        if status & ~0x0F:
            raise ValueError(f"ENCODER of node {self.node}: status bits 0x{status:X} outside 0x0F")
        count %= ENCODER_MODULUS
        body = _ENCODER.pack(count & 0xFFFF, count >> 16, sync_counter % SYNC_MODULUS, status)
        table = CRC8_TABLE  # _crc over the 5 bytes, unrolled: one ENCODER per drive and SYNC
        register = table[
            table[table[table[table[self._encoder_crc ^ body[0]] ^ body[1]] ^ body[2]] ^ body[3]] ^ body[4]
        ]
        return body + bytes((register ^ CRC8_XOR_OUT,))

    def decode_encoder(self, data: bytes | bytearray) -> EncoderFrame:
        """Count, SYNC counter and status bits of an ENCODER payload.

        Raises
        ------
        FrameError
            ``dlc``, ``crc``, or ``value`` when reserved status bits are set.
        """
        self._check("ENCODER", data, 6, self._encoder_crc)
        low, high, sync, status = _ENCODER.unpack_from(data)
        if status & 0xF0:
            raise FrameError("value", f"ENCODER of node {self.node} has reserved status bits set: {bytes(data).hex()}")
        return EncoderFrame(low | high << 16, sync, status)

    # VELOCITY ------------------------------------------------------------------------------

    def encode_velocity(self, velocity_rad_s: float, sync_counter: int) -> bytes:
        """VELOCITY payload: motor velocity rounded to 1 µrad/s, the SYNC counter answered.

        Raises
        ------
        ValueError
            When the velocity is not finite or beyond ±2147 rad/s.
        """
        scaled = velocity_rad_s * 1e6
        if not -VELOCITY_RAW_MAX - 0.5 < scaled < VELOCITY_RAW_MAX + 0.5:  # false for NaN too
            raise ValueError(f"velocity {velocity_rad_s} rad/s of node {self.node} outside ±2147 rad/s")
        body = _VELOCITY.pack(round(scaled), sync_counter % SYNC_MODULUS)
        return body + bytes((self._crc(self._velocity_crc, body, 5),))

    def decode_velocity(self, data: bytes | bytearray) -> VelocityFrame:
        """Velocity and SYNC counter of a VELOCITY payload.

        Raises
        ------
        FrameError
            ``dlc`` or ``crc``.
        """
        self._check("VELOCITY", data, 6, self._velocity_crc)
        raw, sync = _VELOCITY.unpack_from(data)
        return VelocityFrame(raw * VELOCITY_RAD_S_PER_BIT, sync)

    # STATUS --------------------------------------------------------------------------------

    def encode_status(
        self, state: DriveState, fault: FaultCode, current_a: float, config_crc: int, rejected_frames: int
    ) -> bytes:
        """STATUS payload; ``rejected_frames`` saturates at 255, the current at ±32.767 A.

        Raises
        ------
        ValueError
            For a non-finite current, a CRC outside 16 bits or a negative frame count.
        """
        if not math.isfinite(current_a) or not 0 <= config_crc <= 0xFFFF or rejected_frames < 0:
            raise ValueError(
                f"STATUS of node {self.node}: current {current_a} A, config CRC {config_crc}, "
                f"rejected frames {rejected_frames} cannot be encoded"
            )
        # saturate before rounding: a finite current beyond 1.8e305 A overflows round()
        raw = round(max(-CURRENT_RAW_MAX, min(CURRENT_RAW_MAX, current_a * 1000.0)))
        body = _STATUS.pack(DriveState(state), FaultCode(fault), raw, config_crc, min(rejected_frames, 255))
        return body + bytes((self._crc(self._status_crc, body, 7),))

    def decode_status(self, data: bytes | bytearray) -> StatusFrame:
        """The fields of a STATUS payload.

        Raises
        ------
        FrameError
            ``dlc``, ``crc``, or ``value`` for an unknown state or fault code.
        """
        self._check("STATUS", data, 8, self._status_crc)
        state, fault, raw, config_crc, rejected = _STATUS.unpack_from(data)
        if state >= len(_STATES) or fault >= len(_FAULTS):
            raise FrameError("value", f"STATUS of node {self.node} has unknown state {state} or fault code {fault}")
        return StatusFrame(_STATES[state], _FAULTS[fault], raw * _FROM_MA, config_crc, rejected)

    # DRIVE_CONTROL -------------------------------------------------------------------------

    def encode_drive_control(self, command: ControlCommand) -> bytes:
        """DRIVE_CONTROL payload (``command`` is checked to be a :class:`ControlCommand`)."""
        body = bytes((ControlCommand(command),))
        return body + bytes((self._crc(self._drive_control_crc, body, 1),))

    def decode_drive_control(self, data: bytes | bytearray) -> ControlCommand:
        """The command of a DRIVE_CONTROL payload.

        Raises
        ------
        FrameError
            ``dlc``, ``crc``, or ``value`` for an unknown command.
        """
        self._check("DRIVE_CONTROL", data, 2, self._drive_control_crc)
        try:
            return ControlCommand(data[0])
        except ValueError:
            raise FrameError("value", f"DRIVE_CONTROL of node {self.node} has unknown command {data[0]}") from None


def signed_count(count: int) -> int:
    """A raw 24-bit count read as two's complement (the position since homing at start)."""
    return count - ENCODER_MODULUS if count >= ENCODER_MODULUS // 2 else count


def count_step(previous: int, count: int) -> int:
    """The signed change from ``previous`` to ``count`` across a wrap, in −2**23..2**23−1."""
    return (count - previous + ENCODER_MODULUS // 2) % ENCODER_MODULUS - ENCODER_MODULUS // 2


def alive_accepted(last: int | None, alive: int) -> str | None:
    """Judge an alive counter against the last accepted one.

    Returns
    -------
    None when accepted (the first frame, or 1..7 ahead: up to six frames lost); ``"repeated"``
    for the same counter; ``"stale"`` for one 8..15 ahead, i.e. older than the last.
    """
    if last is None:
        return None
    step = (alive - last) % ALIVE_MODULUS
    if step == 0:
        return "repeated"
    return None if step < ALIVE_MODULUS // 2 else "stale"
