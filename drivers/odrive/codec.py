"""Fast, pure codecs of ODrive's CANSimple protocol, firmware 0.6.x.

The frame table is ODrive's own DBC, ``odrive-cansimple-0.6.10.dbc`` (shipped by the
``odrive-can`` package, a test dependency); these ``struct`` codecs are checked against it byte
for byte by cantools in ``tests/drivers/odrive/test_codec_dbc.py``. Differences from the 0.5.6
DBC that matter here are listed there and in ``docs/drives/odrive.md``: 0.5.x has no
Get_Version, its Heartbeat carries error flags where 0.6 has Procedure_Result, its error bits
are other bits (WATCHDOG_TIMER_EXPIRED is 0x800 there, 0x01000000 here), command 0x003 is
Get_Motor_Error and Clear_Errors has no data. This codec speaks 0.6 only.

Identifiers are 11 bits, ``node_id << 5 | cmd_id`` (:func:`arbitration_id`): 6 bits of node
(0..63) and 5 of command. All values are little endian; floats are IEEE 754 float32. A
``Get_*`` message is requested with a remote frame (RTR) of its id and answered under the same
id. There is no CRC and no counter: a decoder checks what it can (the length, enumerated
values, finite floats) and raises a :class:`FrameError` naming the frame and the fault; it
never acts on a bad frame.

Decoders take the payload of a frame whose command is already known (:func:`split_id`).
"""

from __future__ import annotations

import math
import struct
from enum import IntEnum, IntFlag
from typing import NamedTuple

#: Command ids take the low 5 bits of the identifier; node ids the 6 above.
CMD_ID_BITS = 5
CMD_ID_MASK = (1 << CMD_ID_BITS) - 1
#: ODrive node ids: 6 bits.
NODE_ID_MAX = 63
#: The firmware whose DBC this codec implements.
DBC_VERSION = "0.6.10"


class CmdId(IntEnum):
    """CANSimple command ids (firmware 0.6), the low 5 bits of a frame's identifier."""

    GET_VERSION = 0x000
    HEARTBEAT = 0x001
    ESTOP = 0x002
    GET_ERROR = 0x003
    RX_SDO = 0x004
    TX_SDO = 0x005
    ADDRESS = 0x006
    SET_AXIS_STATE = 0x007
    GET_ENCODER_ESTIMATES = 0x009
    SET_CONTROLLER_MODE = 0x00B
    SET_INPUT_POS = 0x00C
    SET_INPUT_VEL = 0x00D
    SET_INPUT_TORQUE = 0x00E
    SET_LIMITS = 0x00F
    SET_TRAJ_VEL_LIMIT = 0x011
    SET_TRAJ_ACCEL_LIMITS = 0x012
    SET_TRAJ_INERTIA = 0x013
    GET_IQ = 0x014
    GET_TEMPERATURE = 0x015
    REBOOT = 0x016
    GET_BUS_VOLTAGE_CURRENT = 0x017
    CLEAR_ERRORS = 0x018
    SET_ABSOLUTE_POSITION = 0x019
    SET_POS_GAIN = 0x01A
    SET_VEL_GAINS = 0x01B
    GET_TORQUES = 0x01C
    GET_POWERS = 0x01D
    ENTER_DFU_MODE = 0x01F

    @property
    def frame_name(self) -> str:
        """The message's name in ODrive's DBC, without the axis prefix (``Get_Encoder_Estimates``)."""
        special = _DBC_NAMES.get(self.name)
        if special is not None:
            return special
        return "_".join(part if part == "DFU" else part.capitalize() for part in self.name.split("_"))


_DBC_NAMES = {"RX_SDO": "RxSdo", "TX_SDO": "TxSdo"}


class AxisState(IntEnum):
    """``axis.current_state`` / ``axis.requested_state`` (ODrive's ``AxisState``)."""

    UNDEFINED = 0
    IDLE = 1
    STARTUP_SEQUENCE = 2
    FULL_CALIBRATION_SEQUENCE = 3
    MOTOR_CALIBRATION = 4
    SENSORLESS_CONTROL = 5
    ENCODER_INDEX_SEARCH = 6
    ENCODER_OFFSET_CALIBRATION = 7
    CLOSED_LOOP_CONTROL = 8
    LOCKIN_SPIN = 9
    ENCODER_DIR_FIND = 10
    HOMING = 11
    ENCODER_HALL_POLARITY_CALIBRATION = 12
    ENCODER_HALL_PHASE_CALIBRATION = 13
    ANTICOGGING_CALIBRATION = 14


class ControlMode(IntEnum):
    """``controller.config.control_mode`` (ODrive's ``ControlMode``)."""

    VOLTAGE_CONTROL = 0
    TORQUE_CONTROL = 1
    VELOCITY_CONTROL = 2
    POSITION_CONTROL = 3


class InputMode(IntEnum):
    """``controller.config.input_mode`` (ODrive's ``InputMode``)."""

    INACTIVE = 0
    PASSTHROUGH = 1
    VEL_RAMP = 2
    POS_FILTER = 3
    MIX_CHANNELS = 4
    TRAP_TRAJ = 5
    TORQUE_RAMP = 6
    MIRROR = 7
    TUNING = 8


class ProcedureResult(IntEnum):
    """``axis.procedure_result`` (ODrive's ``ProcedureResult``)."""

    SUCCESS = 0
    BUSY = 1
    CANCELLED = 2
    DISARMED = 3
    NO_RESPONSE = 4
    POLE_PAIR_CPR_MISMATCH = 5
    PHASE_RESISTANCE_OUT_OF_RANGE = 6
    PHASE_INDUCTANCE_OUT_OF_RANGE = 7
    UNBALANCED_PHASES = 8
    INVALID_MOTOR_TYPE = 9
    ILLEGAL_HALL_STATE = 10
    TIMEOUT = 11
    HOMING_WITHOUT_ENDSTOP = 12
    INVALID_STATE = 13
    NOT_CALIBRATED = 14
    NOT_CONVERGING = 15


class AxisError(IntFlag):
    """Error bits of ``axis.active_errors`` and ``axis.disarm_reason`` (ODrive 0.6's ``ODriveError``)."""

    NONE = 0x00000000
    INITIALIZING = 0x00000001
    SYSTEM_LEVEL = 0x00000002
    TIMING_ERROR = 0x00000004
    MISSING_ESTIMATE = 0x00000008
    BAD_CONFIG = 0x00000010
    DRV_FAULT = 0x00000020
    MISSING_INPUT = 0x00000040
    DC_BUS_OVER_VOLTAGE = 0x00000100
    DC_BUS_UNDER_VOLTAGE = 0x00000200
    DC_BUS_OVER_CURRENT = 0x00000400
    DC_BUS_OVER_REGEN_CURRENT = 0x00000800
    CURRENT_LIMIT_VIOLATION = 0x00001000
    MOTOR_OVER_TEMP = 0x00002000
    INVERTER_OVER_TEMP = 0x00004000
    VELOCITY_LIMIT_VIOLATION = 0x00008000
    POSITION_LIMIT_VIOLATION = 0x00010000
    WATCHDOG_TIMER_EXPIRED = 0x01000000
    ESTOP_REQUESTED = 0x02000000
    SPINOUT_DETECTED = 0x04000000
    BRAKE_RESISTOR_DISARMED = 0x08000000
    THERMISTOR_DISCONNECTED = 0x10000000
    CALIBRATION_ERROR = 0x40000000


_ERROR_BITS = tuple(flag for flag in AxisError if flag.value)


def error_names(bits: int) -> str:
    """ODrive's names of the set bits of an error word, ``|``-joined (``none`` for 0); a bit
    the firmware does not define is named in hex."""
    if bits == 0:
        return "none"
    names = [flag.name or "" for flag in _ERROR_BITS if bits & flag.value]
    unknown = bits & ~sum(flag.value for flag in _ERROR_BITS)
    if unknown:
        names.append(f"0x{unknown:08X}")
    return "|".join(names)


class FrameError(ValueError):
    """A frame that must not be acted on.

    Parameters
    ----------
    kind
        ``dlc`` (wrong data length) or ``value`` (a field outside its values: an unknown enum
        value, a float that is NaN or infinite); bad frames are counted per kind.
    message
        One line naming the frame and the fault.
    """

    def __init__(self, kind: str, message: str) -> None:
        self.kind = kind
        super().__init__(message)


#: Every kind of bad frame both ends count (``dlc``/``value`` from the decoders; the others
#: from the frame routing: ids no axis of the rig has, CAN error frames, remote frames where
#: none is expected).
FRAME_ERROR_KINDS = ("dlc", "value", "unknown-id", "error-frame", "remote")


def arbitration_id(node_id: int, cmd: int) -> int:
    """The 11-bit identifier of command ``cmd`` of node ``node_id``: ``node_id << 5 | cmd``.

    Raises
    ------
    ValueError
        Unless 0 ≤ ``node_id`` ≤ 63 and 0 ≤ ``cmd`` ≤ 31.
    """
    if not 0 <= node_id <= NODE_ID_MAX:
        raise ValueError(f"ODrive node id {node_id} outside 0..{NODE_ID_MAX} (6 bits)")
    if not 0 <= cmd <= CMD_ID_MASK:
        raise ValueError(f"CANSimple command id {cmd} outside 0..{CMD_ID_MASK} (5 bits)")
    return node_id << CMD_ID_BITS | cmd


def split_id(can_id: int) -> tuple[int, int]:
    """(node id, command id) of an 11-bit identifier."""
    return can_id >> CMD_ID_BITS, can_id & CMD_ID_MASK


# -- frames ------------------------------------------------------------------------------------


class Heartbeat(NamedTuple):
    """Heartbeat (0x001, axis → host, cyclic at ``heartbeat_msg_rate_ms``).

    Attributes
    ----------
    axis_error
        ``active_errors | disarm_reason`` (:class:`AxisError` bits).
    axis_state
        ``current_state``.
    procedure_result
        The result of the last procedure (``DISARMED`` after an error took the axis out of
        closed loop).
    trajectory_done
        Position control's trajectory done flag (unused in torque control).
    """

    axis_error: int
    axis_state: AxisState
    procedure_result: ProcedureResult
    trajectory_done: bool


class Version(NamedTuple):
    """Get_Version (0x000, axis → host): the protocol, hardware and firmware versions."""

    protocol_version: int
    hw_version_major: int
    hw_version_minor: int
    hw_version_variant: int
    fw_version_major: int
    fw_version_minor: int
    fw_version_revision: int
    fw_version_unreleased: int

    @property
    def hw_version(self) -> tuple[int, int, int]:
        """(major, minor, variant)."""
        return (self.hw_version_major, self.hw_version_minor, self.hw_version_variant)

    @property
    def fw_version(self) -> tuple[int, int, int]:
        """(major, minor, revision)."""
        return (self.fw_version_major, self.fw_version_minor, self.fw_version_revision)


class ErrorReport(NamedTuple):
    """Get_Error (0x003, axis → host).

    Attributes
    ----------
    active_errors
        Errors present now (:class:`AxisError` bits).
    disarm_reason
        The errors that took the axis out of closed loop (kept until Clear_Errors).
    """

    active_errors: int
    disarm_reason: int


_U8X8 = struct.Struct("<8B")
_HEARTBEAT = struct.Struct("<IBBBx")
_TWO_FLOATS = struct.Struct("<ff")
_TWO_U32 = struct.Struct("<II")
_FLOAT = struct.Struct("<f")
_U32 = struct.Struct("<I")
_U32_PAD = struct.Struct("<I4x")
_U8 = struct.Struct("<B")

_STATES = {int(state): state for state in AxisState}
_RESULTS = {int(result): result for result in ProcedureResult}
_CONTROL_MODES = {int(mode): mode for mode in ControlMode}
_INPUT_MODES = {int(mode): mode for mode in InputMode}
_isfinite = math.isfinite

#: Set_Input_Torque is sent as its 4-byte signal alone (the DBC declares 8 bytes, the upper
#: four unused): 40 bits less per frame on the busiest frame of the bus. Decoders accept both.
SET_INPUT_TORQUE_DLC = 4


def _length(data: bytes | bytearray, expected: int, name: str) -> None:
    if len(data) != expected:
        raise FrameError("dlc", f"{name}: {len(data)} data bytes, expected {expected}")


def _finite(value: float, field: str, name: str) -> float:
    if not _isfinite(value):
        raise FrameError("value", f"{name}: {field} is {value}")
    return value


def _encodable(value: float, field: str) -> float:
    if not _isfinite(value):
        raise ValueError(f"{field} must be finite, got {value}")
    return value


# Heartbeat


def encode_heartbeat(
    axis_error: int, axis_state: int, procedure_result: int = 0, trajectory_done: bool = False
) -> bytes:
    """Heartbeat payload (8 bytes): error u32, state u8, procedure result u8, done flag (bit 48)."""
    return _HEARTBEAT.pack(axis_error, axis_state, procedure_result, 1 if trajectory_done else 0)


def decode_heartbeat(data: bytes | bytearray) -> Heartbeat:
    """Decode a Heartbeat payload; bits 49..63 (undefined in 0.6.10) are ignored.

    Raises
    ------
    FrameError
        ``dlc`` unless 8 bytes; ``value`` for an axis state or procedure result ODrive does not define.
    """
    if len(data) != 8:
        raise FrameError("dlc", f"Heartbeat: {len(data)} data bytes, expected 8")
    error, state, result, flags = _HEARTBEAT.unpack(data)
    axis_state = _STATES.get(state)
    if axis_state is None:
        raise FrameError("value", f"Heartbeat: axis state {state} is none of ODrive's")
    procedure = _RESULTS.get(result)
    if procedure is None:
        raise FrameError("value", f"Heartbeat: procedure result {result} is none of ODrive's")
    return Heartbeat(error, axis_state, procedure, bool(flags & 1))


# Get_Encoder_Estimates


def encode_encoder_estimates(pos_turns: float, vel_turns_s: float) -> bytes:
    """Get_Encoder_Estimates payload (8 bytes): position [turns] and velocity [turns/s], float32.

    Raises
    ------
    ValueError
        For a value that is not finite.
    OverflowError
        For a value beyond float32's range.
    """
    return _TWO_FLOATS.pack(_encodable(pos_turns, "pos_turns"), _encodable(vel_turns_s, "vel_turns_s"))


def decode_encoder_estimates(data: bytes | bytearray) -> tuple[float, float]:
    """(position [turns], velocity [turns/s]) of a Get_Encoder_Estimates payload.

    Raises
    ------
    FrameError
        ``dlc`` unless 8 bytes; ``value`` for a NaN or infinite estimate.
    """
    if len(data) != 8:
        raise FrameError("dlc", f"Get_Encoder_Estimates: {len(data)} data bytes, expected 8")
    pos, vel = _TWO_FLOATS.unpack(data)
    if not (_isfinite(pos) and _isfinite(vel)):
        raise FrameError("value", f"Get_Encoder_Estimates: position {pos} turns, velocity {vel} turns/s")
    return pos, vel


# Set_Input_Torque


def encode_set_input_torque(torque_nm: float) -> bytes:
    """Set_Input_Torque payload: the motor-side torque [N·m] as float32, 4 bytes
    (:data:`SET_INPUT_TORQUE_DLC`).

    Raises
    ------
    ValueError
        For a torque that is not finite.
    OverflowError
        For a torque beyond float32's range.
    """
    if not _isfinite(torque_nm):
        raise ValueError(f"torque must be finite, got {torque_nm}")
    return _FLOAT.pack(torque_nm)


def decode_set_input_torque(data: bytes | bytearray) -> float:
    """The motor-side torque [N·m] of a Set_Input_Torque payload of 4 bytes or the DBC's 8
    (the upper four are unused and ignored, as ODrive does).

    Raises
    ------
    FrameError
        ``dlc`` for any other length; ``value`` for a NaN or infinite torque.
    """
    size = len(data)
    if size != 4 and size != 8:
        raise FrameError("dlc", f"Set_Input_Torque: {size} data bytes, expected 4 or 8")
    torque: float = _FLOAT.unpack_from(data)[0]
    if not _isfinite(torque):
        raise FrameError("value", f"Set_Input_Torque: torque {torque} N·m")
    return torque


# Set_Axis_State


def encode_set_axis_state(state: AxisState) -> bytes:
    """Set_Axis_State payload (8 bytes, as the DBC): the requested state, u32."""
    return _U32_PAD.pack(int(state))


def decode_set_axis_state(data: bytes | bytearray) -> AxisState:
    """The requested state of a Set_Axis_State payload (4 or 8 bytes; the upper four ignored).

    Raises
    ------
    FrameError
        ``dlc`` for any other length; ``value`` for a state ODrive does not define.
    """
    size = len(data)
    if size != 4 and size != 8:
        raise FrameError("dlc", f"Set_Axis_State: {size} data bytes, expected 4 or 8")
    raw: int = _U32.unpack_from(data)[0]
    state = _STATES.get(raw)
    if state is None:
        raise FrameError("value", f"Set_Axis_State: requested state {raw} is none of ODrive's")
    return state


# Set_Controller_Mode


def encode_set_controller_mode(control_mode: ControlMode, input_mode: InputMode) -> bytes:
    """Set_Controller_Mode payload (8 bytes): control mode u32, input mode u32."""
    return _TWO_U32.pack(int(control_mode), int(input_mode))


def decode_set_controller_mode(data: bytes | bytearray) -> tuple[ControlMode, InputMode]:
    """(control mode, input mode) of a Set_Controller_Mode payload.

    Raises
    ------
    FrameError
        ``dlc`` unless 8 bytes; ``value`` for a mode ODrive does not define.
    """
    _length(data, 8, "Set_Controller_Mode")
    control, inputs = _TWO_U32.unpack(data)
    control_mode, input_mode = _CONTROL_MODES.get(control), _INPUT_MODES.get(inputs)
    if control_mode is None or input_mode is None:
        raise FrameError("value", f"Set_Controller_Mode: control mode {control}, input mode {inputs}")
    return control_mode, input_mode


# Get_Version


def encode_version(version: Version) -> bytes:
    """Get_Version payload (8 bytes, one u8 per field in :class:`Version` order).

    Raises
    ------
    struct.error
        For a field outside 0..255.
    """
    return _U8X8.pack(*version)


def decode_version(data: bytes | bytearray) -> Version:
    """Decode a Get_Version payload.

    Raises
    ------
    FrameError
        ``dlc`` unless 8 bytes.
    """
    _length(data, 8, "Get_Version")
    return Version(*_U8X8.unpack(data))


# Get_Error


def encode_error(active_errors: int, disarm_reason: int) -> bytes:
    """Get_Error payload (8 bytes): active errors u32, disarm reason u32."""
    return _TWO_U32.pack(active_errors, disarm_reason)


def decode_error(data: bytes | bytearray) -> ErrorReport:
    """Decode a Get_Error payload (undefined bits are kept; :func:`error_names` names them in hex).

    Raises
    ------
    FrameError
        ``dlc`` unless 8 bytes.
    """
    _length(data, 8, "Get_Error")
    return ErrorReport(*_TWO_U32.unpack(data))


# Clear_Errors


def encode_clear_errors(identify: bool = False) -> bytes:
    """Clear_Errors payload (1 byte): whether to also blink the LED (Identify)."""
    return _U8.pack(1 if identify else 0)


def decode_clear_errors(data: bytes | bytearray) -> bool:
    """Identify of a Clear_Errors payload: 1 byte (0.6) or none (0.5's form, taken as 0).

    Raises
    ------
    FrameError
        ``dlc`` for another length; ``value`` for Identify other than 0 or 1.
    """
    size = len(data)
    if size == 0:
        return False
    if size != 1:
        raise FrameError("dlc", f"Clear_Errors: {size} data bytes, expected 1 (or 0)")
    if data[0] > 1:
        raise FrameError("value", f"Clear_Errors: Identify {data[0]}, expected 0 or 1")
    return data[0] == 1


# Get_Iq and Get_Torques (measurements for telemetry)


def encode_two_floats(first: float, second: float) -> bytes:
    """Get_Iq (setpoint, measured [A]) or Get_Torques (target, estimate [N·m]) payload, 8 bytes."""
    return _TWO_FLOATS.pack(_encodable(first, "first value"), _encodable(second, "second value"))


def decode_two_floats(data: bytes | bytearray, name: str) -> tuple[float, float]:
    """The two float32 of a Get_Iq or Get_Torques payload (``name`` for messages).

    Raises
    ------
    FrameError
        ``dlc`` unless 8 bytes; ``value`` for a NaN or infinite value.
    """
    _length(data, 8, name)
    first, second = _TWO_FLOATS.unpack(data)
    return _finite(first, "first value", name), _finite(second, "second value", name)
