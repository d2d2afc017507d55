"""The ODrive codec on its own: golden bytes, refusals, arbitrary bytes to every decoder, speed.

Golden bytes pin each frame (STYLE.md principle 3); the properties give every decoder any bytes
of any length (0..8, classic CAN) and require a value or a :class:`FrameError` of a known kind,
and a value that re-encodes to the same bytes where the frame has no unused bits. The byte-for-
byte agreement with ODrive's DBC is in ``test_odrive_codec_dbc.py``.
"""

from __future__ import annotations

import math
import struct
from typing import Any, Callable

import pytest
from hypothesis import given
from hypothesis import strategies as st

from drivers.odrive import codec
from drivers.odrive.bench import codec_cases
from drivers.odrive.codec import (
    AxisError,
    AxisState,
    CmdId,
    ControlMode,
    FrameError,
    InputMode,
    ProcedureResult,
    Version,
)
from hil.benchmarks.codec import TARGET_NS, time_ns

PAYLOADS = st.binary(min_size=0, max_size=8)


# -- golden bytes --------------------------------------------------------------------------------


def test_arbitration_ids_are_node_shifted_by_five() -> None:
    assert codec.arbitration_id(1, CmdId.HEARTBEAT) == 0x021
    assert codec.arbitration_id(2, CmdId.GET_ENCODER_ESTIMATES) == 0x049
    assert codec.arbitration_id(63, CmdId.SET_INPUT_TORQUE) == 0x7EE
    assert codec.split_id(0x7EE) == (63, CmdId.SET_INPUT_TORQUE)


def test_golden_bytes() -> None:
    assert codec.encode_set_input_torque(1.5) == bytes.fromhex("0000c03f")
    assert codec.encode_set_input_torque(-0.0) == bytes.fromhex("00000080")
    assert codec.encode_encoder_estimates(1.0, -2.0) == bytes.fromhex("0000803f000000c0")
    assert codec.encode_heartbeat(
        int(AxisError.WATCHDOG_TIMER_EXPIRED), AxisState.IDLE, ProcedureResult.DISARMED, False
    ) == bytes.fromhex("0000000101030000")
    assert codec.encode_heartbeat(0, AxisState.CLOSED_LOOP_CONTROL, ProcedureResult.SUCCESS, True) == bytes.fromhex(
        "0000000008000100"
    )
    assert codec.encode_set_axis_state(AxisState.CLOSED_LOOP_CONTROL) == bytes.fromhex("0800000000000000")
    assert codec.encode_set_axis_state(AxisState.IDLE) == bytes.fromhex("0100000000000000")
    assert codec.encode_set_controller_mode(ControlMode.TORQUE_CONTROL, InputMode.PASSTHROUGH) == bytes.fromhex(
        "0100000001000000"
    )
    assert codec.encode_version(Version(2, 4, 4, 58, 0, 6, 10, 0)) == bytes.fromhex("0204043a00060a00")
    assert codec.encode_error(0x02000000, 0x01000000) == bytes.fromhex("0000000200000001")
    assert codec.encode_clear_errors() == b"\x00"


def test_error_names_are_odrives() -> None:
    assert codec.error_names(0) == "none"
    assert codec.error_names(0x01000000) == "WATCHDOG_TIMER_EXPIRED"
    assert codec.error_names(0x03000000) == "WATCHDOG_TIMER_EXPIRED|ESTOP_REQUESTED"
    assert codec.error_names(0x80 | 0x20) == "DRV_FAULT|0x00000080"


# -- refusals ------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("decode", "data", "kind", "text"),
    [
        (codec.decode_heartbeat, bytes(7), "dlc", "Heartbeat: 7 data bytes, expected 8"),
        (codec.decode_heartbeat, bytes.fromhex("0000000063000000"), "value", "axis state 99"),
        (codec.decode_heartbeat, bytes.fromhex("0000000001630000"), "value", "procedure result 99"),
        (codec.decode_encoder_estimates, bytes(4), "dlc", "Get_Encoder_Estimates: 4 data bytes"),
        (codec.decode_encoder_estimates, struct.pack("<ff", math.nan, 0.0), "value", "position nan"),
        (codec.decode_encoder_estimates, struct.pack("<ff", 0.0, math.inf), "value", "velocity inf"),
        (codec.decode_set_input_torque, bytes(5), "dlc", "Set_Input_Torque: 5 data bytes, expected 4 or 8"),
        (codec.decode_set_input_torque, struct.pack("<f", -math.inf), "value", "torque -inf"),
        (codec.decode_set_axis_state, bytes.fromhex("0f000000"), "value", "requested state 15"),
        (codec.decode_set_axis_state, bytes(2), "dlc", "Set_Axis_State"),
        (codec.decode_set_controller_mode, bytes.fromhex("0400000001000000"), "value", "control mode 4"),
        (codec.decode_version, bytes(6), "dlc", "Get_Version: 6 data bytes"),
        (codec.decode_error, bytes(4), "dlc", "Get_Error: 4 data bytes"),
        (codec.decode_clear_errors, bytes(2), "dlc", "Clear_Errors"),
        (codec.decode_clear_errors, b"\x02", "value", "Identify 2"),
    ],
)
def test_bad_frames_are_refused_naming_the_frame(
    decode: Callable[[bytes], Any], data: bytes, kind: str, text: str
) -> None:
    with pytest.raises(FrameError, match=text.replace("(", r"\(")) as caught:
        decode(data)
    assert caught.value.kind == kind


def test_encoders_refuse_what_cannot_be_sent() -> None:
    with pytest.raises(ValueError, match="finite"):
        codec.encode_set_input_torque(math.nan)
    with pytest.raises(ValueError, match="finite"):
        codec.encode_encoder_estimates(math.inf, 0.0)
    with pytest.raises(OverflowError):
        codec.encode_set_input_torque(1e39)


def test_the_short_and_the_dbc_forms_of_the_four_byte_commands_decode_alike() -> None:
    assert codec.decode_set_input_torque(codec.encode_set_input_torque(2.0) + b"\xff" * 4) == 2.0
    assert codec.decode_set_axis_state(bytes.fromhex("08000000")) is AxisState.CLOSED_LOOP_CONTROL
    assert codec.decode_clear_errors(b"") is False


# -- arbitrary bytes -----------------------------------------------------------------------------

DECODERS: dict[str, Callable[[bytes], Any]] = {
    "Heartbeat": codec.decode_heartbeat,
    "Get_Encoder_Estimates": codec.decode_encoder_estimates,
    "Set_Input_Torque": codec.decode_set_input_torque,
    "Set_Axis_State": codec.decode_set_axis_state,
    "Set_Controller_Mode": codec.decode_set_controller_mode,
    "Get_Version": codec.decode_version,
    "Get_Error": codec.decode_error,
    "Clear_Errors": codec.decode_clear_errors,
    "Get_Iq": lambda data: codec.decode_two_floats(data, "Get_Iq"),
}

#: Re-encoding what a decoder accepted, for frames whose every bit is a field.
REENCODERS: dict[str, Callable[[Any], bytes]] = {
    "Get_Encoder_Estimates": lambda value: codec.encode_encoder_estimates(*value),
    "Set_Controller_Mode": lambda value: codec.encode_set_controller_mode(*value),
    "Get_Version": codec.encode_version,
    "Get_Error": lambda value: codec.encode_error(*value),
    "Get_Iq": lambda value: codec.encode_two_floats(*value),
}


@pytest.mark.parametrize("name", sorted(DECODERS))
def test_any_bytes_give_a_value_or_a_known_refusal(name: str, property_settings: Any) -> None:
    decode = DECODERS[name]

    @property_settings
    @given(data=PAYLOADS)
    def check(data: bytes) -> None:
        try:
            value = decode(data)
        except FrameError as error:
            assert error.kind in codec.FRAME_ERROR_KINDS
            assert name in str(error)
            return
        if name in REENCODERS:
            assert REENCODERS[name](value) == data
        if name == "Heartbeat":
            assert isinstance(value.axis_state, AxisState) and isinstance(value.procedure_result, ProcedureResult)
            again = codec.encode_heartbeat(*value)
            assert again[:6] == data[:6] and again[6] == data[6] & 1
        if name == "Set_Input_Torque":
            assert math.isfinite(value)

    check()


@pytest.mark.parametrize("name", ["Set_Input_Torque", "Get_Encoder_Estimates"])
def test_floats_round_trip_at_float32(name: str, property_settings: Any) -> None:
    @property_settings
    @given(value=st.floats(-3e38, 3e38))
    def check(value: float) -> None:
        as_float32 = struct.unpack("<f", struct.pack("<f", value))[0]
        if name == "Set_Input_Torque":
            assert codec.decode_set_input_torque(codec.encode_set_input_torque(value)) == as_float32
        else:
            assert codec.decode_encoder_estimates(codec.encode_encoder_estimates(value, -value)) == (
                as_float32,
                -as_float32,
            )

    check()


# -- speed ---------------------------------------------------------------------------------------


def test_every_case_meets_the_2_us_median() -> None:
    """hil bench codec's target, measured as it measures (batches of calls, loop included)."""
    slow = {}
    for (frame, operation), (fn, args) in codec_cases().items():
        fn(*args)  # valid
        timing = time_ns(fn, args, batches=30, calls=300)
        if timing["median_ns"] > TARGET_NS:
            slow[(frame, operation)] = timing["median_ns"]
    assert not slow, slow
