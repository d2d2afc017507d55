"""The struct codecs of ``drivers/protocol.py``: pinned bytes, rounding, range checks, every
frame-error kind, id arithmetic, and the counter rules (24-bit encoder wrap, 4-bit alive).

Agreement with the DBC is proven separately, by cantools, in ``test_protocol_dbc.py``.
"""

from __future__ import annotations

import math

import pytest

from drivers.crc import crc8
from drivers.protocol import (
    ENCODER_MODULUS,
    FRAME_ERROR_KINDS,
    ControlCommand,
    CurrentCommand,
    DriveState,
    EncoderFrame,
    EncoderStatus,
    FaultCode,
    FrameError,
    FunctionCode,
    NodeCodec,
    StatusFrame,
    alive_accepted,
    count_step,
    decode_sync,
    encode_sync,
    frame_id,
    signed_count,
    split_id,
)

NODE1 = NodeCodec(1)


def with_crc(can_id: int, body: bytes) -> bytes:
    """``body`` followed by its CRC-8 over the id (little-endian) and ``body`` (the DBC comment's rule)."""
    return body + bytes((crc8(can_id.to_bytes(2, "little") + body),))


# -- golden bytes ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("node", "current_a", "alive", "expected"),
    [
        (1, 0.5, 3, "f40103b8"),  # 500 mA = 0x01F4 little-endian, alive 3, crc
        (1, -1.234, 15, "2efb0fb3"),  # −1234 mA = 0xFB2E two's complement
        (1, 32.767, 0, "ff7f00db"),  # the largest setpoint
        (1, -32.767, 1, "01800106"),  # the smallest: −32768 is never sent
        (2, 0.5, 3, "f4010306"),  # same payload, node 2: only the crc differs
        (1, 0.5, 19, "f40103b8"),  # the alive counter is taken modulo 16
    ],
)
def test_current_cmd_golden_bytes(node: int, current_a: float, alive: int, expected: str) -> None:
    data = NodeCodec(node).encode_current_cmd(current_a, alive)
    assert data == bytes.fromhex(expected)
    assert data == with_crc(0x200 + node, data[:3])


def test_encoder_golden_bytes() -> None:
    status = EncoderStatus.ENABLED | EncoderStatus.CURRENT_LIMITED
    assert NODE1.encode_encoder(0x123456, 7, status) == bytes.fromhex("56341207050a")
    assert NodeCodec(2).encode_encoder(0x123456, 7, status) == bytes.fromhex("5634120705ed")
    # −1 wraps to 0xFFFFFF, SYNC counter 255.
    assert NODE1.encode_encoder(-1, 255, 0) == bytes.fromhex("ffffffff00b6")
    assert NODE1.encode_encoder(ENCODER_MODULUS + 5, 256 + 1, 0) == NODE1.encode_encoder(5, 1, 0)


def test_status_golden_bytes() -> None:
    enabled = NODE1.encode_status(DriveState.ENABLED, FaultCode.NONE, 1.5, 0xBEEF, 3)
    assert enabled == bytes.fromhex("0100dc05efbe039f")
    # −40 A saturates at −32.767 A (0x8001), 999 rejected frames at 255.
    fault = NODE1.encode_status(DriveState.FAULT, FaultCode.WATCHDOG, -40.0, 0x1234, 999)
    assert fault == bytes.fromhex("020101803412ff32")


@pytest.mark.parametrize(
    ("command", "expected"),
    [
        (ControlCommand.ENABLE, "01b7"),
        (ControlCommand.DISABLE, "0290"),
        (ControlCommand.CLEAR_FAULT, "038d"),
        (ControlCommand.QUICK_STOP, "04de"),
    ],
)
def test_drive_control_golden_bytes(command: ControlCommand, expected: str) -> None:
    assert NODE1.encode_drive_control(command) == bytes.fromhex(expected)


def test_drive_control_of_node_127() -> None:
    assert NodeCodec(127).encode_drive_control(ControlCommand.ENABLE) == bytes.fromhex("01f6")


def test_sync_golden_bytes() -> None:
    assert encode_sync(3) == b"\x03"
    assert encode_sync(256 + 7) == b"\x07"
    assert encode_sync(-1) == b"\xff"
    assert decode_sync(b"\x07") == 7


# -- decoding the golden bytes ----------------------------------------------------------------


def test_decode_golden_bytes() -> None:
    assert NODE1.decode_current_cmd(bytes.fromhex("f40103b8")) == CurrentCommand(0.5, 3)
    assert NODE1.decode_current_cmd(bytes.fromhex("2efb0fb3")) == CurrentCommand(-1.234, 15)
    assert NODE1.decode_encoder(bytes.fromhex("56341207050a")) == EncoderFrame(0x123456, 7, 0x5)
    assert NODE1.decode_encoder(bytearray.fromhex("ffffffff00b6")) == EncoderFrame(0xFFFFFF, 255, 0)
    status = NODE1.decode_status(bytes.fromhex("020101803412ff32"))
    assert status == StatusFrame(DriveState.FAULT, FaultCode.WATCHDOG, -32.767, 0x1234, 255)
    assert type(status.state) is DriveState and type(status.fault) is FaultCode
    assert NODE1.decode_drive_control(bytes.fromhex("04de")) is ControlCommand.QUICK_STOP


# -- rounding and range -----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("current_a", "raw"),
    [(0.0004, 0), (0.0006, 1), (-0.0006, -1), (1.2344, 1234), (1.2346, 1235), (-1.2346, -1235), (32.7674, 32767)],
)
def test_current_is_rounded_to_one_milliampere(current_a: float, raw: int) -> None:
    data = NODE1.encode_current_cmd(current_a, 0)
    assert int.from_bytes(data[:2], "little", signed=True) == raw
    assert NODE1.decode_current_cmd(data).current_a == raw * 0.001


@pytest.mark.parametrize("current_a", [32.768, -32.768, 32.7676, 100.0, -1e9, math.nan, math.inf, -math.inf], ids=str)
def test_current_that_does_not_fit_raises_value_error(current_a: float) -> None:
    with pytest.raises(ValueError, match="outside ±32.767 A"):
        NODE1.encode_current_cmd(current_a, 0)


@pytest.mark.parametrize("node", [0, 128, -1])
def test_node_outside_1_to_127_is_refused(node: int) -> None:
    with pytest.raises(ValueError, match="outside 1..127"):
        NodeCodec(node)


def test_codec_ids() -> None:
    codec = NodeCodec(5)
    assert (codec.encoder_id, codec.current_cmd_id, codec.status_id, codec.drive_control_id) == (
        0x185,
        0x205,
        0x285,
        0x305,
    )


# -- frame errors, kind by kind ---------------------------------------------------------------


def test_frame_error_kinds_are_pinned() -> None:
    assert FRAME_ERROR_KINDS == ("dlc", "crc", "value", "stale", "repeated", "unknown-id", "error-frame", "remote")
    error = FrameError("crc", "a message")
    assert isinstance(error, ValueError) and error.kind == "crc" and str(error) == "a message"


GOOD = {
    "current_cmd": bytes.fromhex("f40103b8"),
    "encoder": bytes.fromhex("56341207050a"),
    "status": bytes.fromhex("0100dc05efbe039f"),
    "drive_control": bytes.fromhex("01b7"),
}


@pytest.mark.parametrize("frame", sorted(GOOD))
@pytest.mark.parametrize("change", [-1, +1], ids=["short", "long"])
def test_wrong_length_is_kind_dlc(frame: str, change: int) -> None:
    good = GOOD[frame]
    data = good[:-1] if change < 0 else good + b"\x00"
    with pytest.raises(FrameError) as raised:
        getattr(NODE1, f"decode_{frame}")(data)
    assert raised.value.kind == "dlc"
    assert f"{len(data)} data bytes, expected {len(good)}" in str(raised.value)


@pytest.mark.parametrize("data", [b"", b"\x01\x02"], ids=["empty", "two"])
def test_sync_of_wrong_length_is_kind_dlc(data: bytes) -> None:
    with pytest.raises(FrameError) as raised:
        decode_sync(data)
    assert raised.value.kind == "dlc"


@pytest.mark.parametrize("frame", sorted(GOOD))
def test_corrupted_byte_is_kind_crc(frame: str) -> None:
    good = bytearray(GOOD[frame])
    good[0] ^= 0x40
    with pytest.raises(FrameError) as raised:
        getattr(NODE1, f"decode_{frame}")(good)
    assert raised.value.kind == "crc"


@pytest.mark.parametrize("frame", sorted(GOOD))
def test_frame_of_node_1_read_as_node_2_is_kind_crc(frame: str) -> None:
    with pytest.raises(FrameError) as raised:
        getattr(NodeCodec(2), f"decode_{frame}")(GOOD[frame])
    assert raised.value.kind == "crc"


@pytest.mark.parametrize(
    ("frame", "can_id", "body"),
    [
        ("current_cmd", 0x201, bytes.fromhex("f40113")),  # reserved nibble of byte 2 set
        ("encoder", 0x181, bytes.fromhex("5634120715")),  # reserved status bit 4 set
        ("encoder", 0x181, bytes.fromhex("56341207f0")),
        ("status", 0x281, bytes.fromhex("0300dc05efbe03")),  # state 3 is no DriveState
        ("status", 0x281, bytes.fromhex("0205dc05efbe03")),  # fault code 5 is no FaultCode
        ("drive_control", 0x301, bytes.fromhex("00")),  # command 0 is no ControlCommand
        ("drive_control", 0x301, bytes.fromhex("05")),
    ],
)
def test_field_outside_its_values_is_kind_value(frame: str, can_id: int, body: bytes) -> None:
    data = with_crc(can_id, body)  # a good CRC: only the value is wrong
    with pytest.raises(FrameError) as raised:
        getattr(NODE1, f"decode_{frame}")(data)
    assert raised.value.kind == "value"


def test_kinds_raised_by_the_codecs_are_declared() -> None:
    # stale and repeated come from alive_accepted (below); error-frame and remote are judged by
    # the receiver from the CAN frame's flags, not by a payload codec.
    assert {"dlc", "crc", "value", "unknown-id"} <= set(FRAME_ERROR_KINDS)
    assert {alive_accepted(3, 3), alive_accepted(3, 2)} == {"repeated", "stale"}
    assert {"repeated", "stale"} <= set(FRAME_ERROR_KINDS)


# -- ids --------------------------------------------------------------------------------------


def test_frame_id_is_code_plus_node() -> None:
    assert frame_id(FunctionCode.SYNC, 0) == 0x080
    assert frame_id(FunctionCode.ENCODER, 1) == 0x181
    assert frame_id(FunctionCode.CURRENT_CMD, 127) == 0x27F
    assert frame_id(FunctionCode.STATUS, 2) == 0x282
    assert frame_id(FunctionCode.DRIVE_CONTROL, 64) == 0x340


def test_function_codes_are_pinned() -> None:
    assert {code.name: int(code) for code in FunctionCode} == {
        "SYNC": 0x080,
        "ENCODER": 0x180,
        "CURRENT_CMD": 0x200,
        "STATUS": 0x280,
        "DRIVE_CONTROL": 0x300,
        "VELOCITY": 0x380,
    }


@pytest.mark.parametrize("code", [c for c in FunctionCode if c != FunctionCode.SYNC])
@pytest.mark.parametrize("node", [1, 2, 64, 127])
def test_split_id_inverts_frame_id(code: FunctionCode, node: int) -> None:
    assert split_id(frame_id(code, node)) == (code, node)


def test_split_id_of_sync() -> None:
    assert split_id(0x080) == (FunctionCode.SYNC, 0)


@pytest.mark.parametrize(
    "can_id",
    [0x000, 0x001, 0x07F, 0x081, 0x0FF, 0x100, 0x17F, 0x180, 0x200, 0x280, 0x300, 0x380, 0x400, 0x7FF, 0x800, 0x1181],
    ids=hex,
)
def test_split_id_of_an_unknown_id_is_kind_unknown_id(can_id: int) -> None:
    with pytest.raises(FrameError) as raised:
        split_id(can_id)
    assert raised.value.kind == "unknown-id"
    assert f"0x{can_id:03X}" in str(raised.value)


# -- counters ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("count", "signed"),
    [(0, 0), (1, 1), (2**23 - 1, 2**23 - 1), (2**23, -(2**23)), (2**24 - 1, -1), (2**24 - 1000, -1000)],
)
def test_signed_count_reads_twos_complement(count: int, signed: int) -> None:
    assert signed_count(count) == signed


@pytest.mark.parametrize(
    ("previous", "count", "step"),
    [
        (5, 3, -2),
        (3, 5, 2),
        (2**24 - 1, 0, 1),  # forward across the wrap
        (0, 2**24 - 1, -1),  # backward across the wrap
        (2**24 - 10, 10, 20),
        (10, 2**24 - 10, -20),
        (0, 2**23 - 1, 2**23 - 1),  # the largest step forward
        (0, 2**23, -(2**23)),  # half a revolution of the counter reads as backward
        (123, 123, 0),
    ],
)
def test_count_step_across_the_24_bit_wrap(previous: int, count: int, step: int) -> None:
    assert count_step(previous, count) == step


@pytest.mark.parametrize(
    ("last", "alive", "verdict"),
    [
        (None, 0, None),  # the first frame is accepted whatever its counter
        (None, 9, None),
        (3, 3, "repeated"),
        (3, 4, None),
        (3, 10, None),  # 7 ahead: six frames lost, still accepted
        (3, 11, "stale"),  # 8 ahead reads as 8 behind
        (3, 2, "stale"),
        (15, 0, None),  # across the wrap
        (15, 6, None),
        (15, 7, "stale"),
        (0, 15, "stale"),
        (0, 0, "repeated"),
    ],
)
def test_alive_accepted_table(last: int | None, alive: int, verdict: str | None) -> None:
    assert alive_accepted(last, alive) == verdict


def test_velocity_golden_bytes_and_range() -> None:
    assert NODE1.encode_velocity(1.5, 3) == bytes.fromhex("60e316000309")
    assert NODE1.decode_velocity(bytes.fromhex("60e316000309")) == (1.5, 3)
    assert NODE1.encode_velocity(-1e-6, 0)[:4] == bytes.fromhex("ffffffff")
    for bad in (float("nan"), float("inf"), 2147.4837, -2147.4837):
        with pytest.raises(ValueError, match="outside ±2147 rad/s"):
            NODE1.encode_velocity(bad, 0)
