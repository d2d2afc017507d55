"""The struct codecs agree with the DBC file, checked by cantools, byte for byte both ways.

``drivers/hil_drive.dbc`` is the one source of truth of the wire (STYLE.md principle 2). Here
cantools reads it and every message is encoded by one side and decoded by the other, for several
nodes (the DBC declares node 1; another node's frame differs only in its id, which the CRC
covers, so cantools encodes and decodes the data and the CRC is computed with ``drivers.crc``
over that node's id). The properties of the codecs on their own (round trips, arbitrary bytes,
bit errors, ids, counters) are in ``test_protocol_properties.py``.
"""

from __future__ import annotations

from typing import Any

import cantools
import pytest
from cantools.database.can import Database, Message
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.crc import crc8
from drivers.protocol import (
    DBC_PATH,
    ENCODER_MODULUS,
    ControlCommand,
    CurrentCommand,
    DriveState,
    EncoderFrame,
    EncoderStatus,
    FaultCode,
    FunctionCode,
    NodeCodec,
    StatusFrame,
    decode_sync,
    encode_sync,
    frame_id,
)

settings.register_profile("protocol", max_examples=300, deadline=None)

#: Nodes the cross-checks run for: the DBC's own node 1, its neighbour, the middle and the last.
NODES = (1, 2, 64, 127)

#: Our codec's frame lengths, from encoding one frame each (not from a constant).
CODEC_LENGTHS = {
    "SYNC": len(encode_sync(0)),
    "ENCODER": len(NodeCodec(1).encode_encoder(0, 0, 0)),
    "CURRENT_CMD": len(NodeCodec(1).encode_current_cmd(0.0, 0)),
    "STATUS": len(NodeCodec(1).encode_status(DriveState.DISABLED, FaultCode.NONE, 0.0, 0, 0)),
    "DRIVE_CONTROL": len(NodeCodec(1).encode_drive_control(ControlCommand.ENABLE)),
    "VELOCITY": len(NodeCodec(1).encode_velocity(0.0, 0)),
}


@pytest.fixture(scope="module")
def db() -> Database:
    database = cantools.database.load_file(str(DBC_PATH), strict=True)
    assert isinstance(database, Database)
    return database


def cantools_encode(message: Message, can_id: int, signals: dict[str, Any]) -> bytes:
    """Encode with cantools; the ``crc`` signal is CRC-8 over ``can_id`` (2 bytes LE) and the payload before it."""
    if "crc" not in message.signal_tree:
        return bytes(message.encode(signals, strict=True))
    data = bytes(message.encode({**signals, "crc": 0}, strict=True))
    crc = crc8(can_id.to_bytes(2, "little") + data[:-1])
    return bytes(message.encode({**signals, "crc": crc}, strict=True))


def cantools_decode(message: Message, data: bytes) -> dict[str, Any]:
    """Decode with cantools into raw-choice, scaled signal values."""
    decoded = message.decode(data, decode_choices=False, scaling=True)
    assert isinstance(decoded, dict)
    return decoded


def crc_of(can_id: int, data: bytes) -> int:
    return crc8(can_id.to_bytes(2, "little") + data[:-1])


# -- the frame table itself -------------------------------------------------------------------


def test_dbc_declares_exactly_the_function_codes_for_node_1(db: Database) -> None:
    declared = {m.name: m.frame_id for m in db.messages}
    expected = {c.name: frame_id(c, 0 if c == FunctionCode.SYNC else 1) for c in FunctionCode}
    assert declared == expected
    assert all(not m.is_extended_frame for m in db.messages)


def test_dbc_lengths_equal_the_codec_lengths(db: Database) -> None:
    assert {m.name: m.length for m in db.messages} == CODEC_LENGTHS
    assert CODEC_LENGTHS == {"SYNC": 1, "ENCODER": 6, "CURRENT_CMD": 4, "STATUS": 8, "DRIVE_CONTROL": 2, "VELOCITY": 6}


def test_every_signal_is_little_endian_and_every_crc_is_the_last_byte(db: Database) -> None:
    for message in db.messages:
        assert all(s.byte_order == "little_endian" for s in message.signals), message.name
        if message.name == "SYNC":
            assert [s.name for s in message.signals] == ["counter"]
            continue
        crc = message.get_signal_by_name("crc")
        assert (crc.start, crc.length, crc.is_signed) == (8 * (message.length - 1), 8, False), message.name
        # The signals tile the payload: no gaps, no overlaps.
        assert sum(s.length for s in message.signals) == 8 * message.length, message.name


@pytest.mark.parametrize("name", ["CURRENT_CMD", "STATUS"])
def test_current_is_signed_16_bit_at_one_milliampere(db: Database, name: str) -> None:
    current = db.get_message_by_name(name).get_signal_by_name("current")
    assert (current.start, current.length, current.is_signed) == (16 if name == "STATUS" else 0, 16, True)
    assert (current.scale, current.offset, current.unit) == (0.001, 0, "A")


@pytest.mark.parametrize(
    ("message", "signal", "enum"),
    [
        ("STATUS", "state", DriveState),
        ("STATUS", "fault_code", FaultCode),
        ("DRIVE_CONTROL", "command", ControlCommand),
    ],
)
def test_value_tables_equal_the_enums(db: Database, message: str, signal: str, enum: type[Any]) -> None:
    choices = db.get_message_by_name(message).get_signal_by_name(signal).choices
    assert choices is not None
    assert {value: str(name) for value, name in choices.items()} == {m.value: str(m.name).lower() for m in enum}


def test_encoder_status_bits_equal_the_flags(db: Database) -> None:
    message = db.get_message_by_name("ENCODER")
    bits = {s.name: s.start - 32 for s in message.signals if s.length == 1}
    assert bits == {str(flag.name).lower(): flag.value.bit_length() - 1 for flag in EncoderStatus}


# -- ours → cantools, cantools → ours, for several nodes --------------------------------------


@pytest.mark.parametrize("node", NODES)
def test_sync_both_ways(db: Database, node: int) -> None:
    message = db.get_message_by_name("SYNC")
    for counter in (0, 1, 127, 128, 255):
        assert cantools_decode(message, encode_sync(counter)) == {"counter": counter}
        assert decode_sync(cantools_encode(message, 0x080, {"counter": counter})) == counter
        assert cantools_encode(message, 0x080, {"counter": counter}) == encode_sync(counter)


@pytest.mark.parametrize("node", NODES)
def test_current_cmd_both_ways(db: Database, node: int) -> None:
    message = db.get_message_by_name("CURRENT_CMD")
    codec = NodeCodec(node)

    @settings(settings.get_profile("protocol"))
    @given(raw=st.integers(-32767, 32767), alive=st.integers(0, 15))
    def check(raw: int, alive: int) -> None:
        ours = codec.encode_current_cmd(raw * 0.001, alive)
        signals = cantools_decode(message, ours)
        assert signals == {
            "current": raw * 0.001,
            "alive": alive,
            "reserved": 0,
            "crc": crc_of(codec.current_cmd_id, ours),
        }
        theirs = cantools_encode(message, codec.current_cmd_id, {"current": raw * 0.001, "alive": alive, "reserved": 0})
        assert theirs == ours
        assert codec.decode_current_cmd(theirs) == CurrentCommand(raw * 0.001, alive)

    check()


def _encoder_signals(count: int, sync: int, status: int) -> dict[str, int]:
    return {
        "count": count,
        "sync_counter": sync,
        "enabled": status & 1,
        "fault": status >> 1 & 1,
        "current_limited": status >> 2 & 1,
        "command_stale": status >> 3 & 1,
        "reserved": 0,
    }


@pytest.mark.parametrize("node", NODES)
def test_encoder_both_ways(db: Database, node: int) -> None:
    message = db.get_message_by_name("ENCODER")
    codec = NodeCodec(node)

    @settings(settings.get_profile("protocol"))
    @given(count=st.integers(0, ENCODER_MODULUS - 1), sync=st.integers(0, 255), status=st.integers(0, 15))
    def check(count: int, sync: int, status: int) -> None:
        ours = codec.encode_encoder(count, sync, status)
        signals = _encoder_signals(count, sync, status)
        assert cantools_decode(message, ours) == {**signals, "crc": crc_of(codec.encoder_id, ours)}
        theirs = cantools_encode(message, codec.encoder_id, signals)
        assert theirs == ours
        assert codec.decode_encoder(theirs) == EncoderFrame(count, sync, status)

    check()


@pytest.mark.parametrize("node", NODES)
def test_status_both_ways(db: Database, node: int) -> None:
    message = db.get_message_by_name("STATUS")
    codec = NodeCodec(node)

    @settings(settings.get_profile("protocol"))
    @given(
        state=st.sampled_from(DriveState),
        fault=st.sampled_from(FaultCode),
        raw=st.integers(-32767, 32767),
        config_crc=st.integers(0, 0xFFFF),
        rejected=st.integers(0, 255),
    )
    def check(state: DriveState, fault: FaultCode, raw: int, config_crc: int, rejected: int) -> None:
        ours = codec.encode_status(state, fault, raw * 0.001, config_crc, rejected)
        signals = {
            "state": int(state),
            "fault_code": int(fault),
            "current": raw * 0.001,
            "config_crc": config_crc,
            "rejected_frames": rejected,
        }
        assert cantools_decode(message, ours) == {**signals, "crc": crc_of(codec.status_id, ours)}
        theirs = cantools_encode(message, codec.status_id, signals)
        assert theirs == ours
        assert codec.decode_status(theirs) == StatusFrame(state, fault, raw * 0.001, config_crc, rejected)

    check()


@pytest.mark.parametrize("node", NODES)
@pytest.mark.parametrize("command", list(ControlCommand))
def test_drive_control_both_ways(db: Database, node: int, command: ControlCommand) -> None:
    message = db.get_message_by_name("DRIVE_CONTROL")
    codec = NodeCodec(node)
    ours = codec.encode_drive_control(command)
    assert cantools_decode(message, ours) == {"command": int(command), "crc": crc_of(codec.drive_control_id, ours)}
    theirs = cantools_encode(message, codec.drive_control_id, {"command": int(command)})
    assert theirs == ours
    assert codec.decode_drive_control(theirs) is command


@pytest.mark.parametrize("node", NODES)
@pytest.mark.parametrize("velocity", [0.0, 1.5, -314.159265, 2147.483647, -2147.483647, 1e-6])
def test_velocity_both_ways(db: Database, node: int, velocity: float) -> None:
    message = db.get_message_by_name("VELOCITY")
    codec = NodeCodec(node)
    ours = codec.encode_velocity(velocity, 201)
    decoded = cantools_decode(message, ours)
    assert decoded["velocity"] == pytest.approx(velocity, abs=1e-9) and decoded["sync_counter"] == 201
    assert decoded["crc"] == crc_of(codec.velocity_id, ours)
    theirs = cantools_encode(message, codec.velocity_id, {"velocity": velocity, "sync_counter": 201})
    assert theirs == ours
    frame = codec.decode_velocity(theirs)
    assert frame.velocity_rad_s == pytest.approx(velocity, abs=5e-7) and frame.sync_counter == 201


def test_named_choices_decode_to_the_enum_names(db: Database) -> None:
    frame = NodeCodec(1).encode_status(DriveState.FAULT, FaultCode.QUICK_STOP, -0.25, 7, 0)
    decoded = db.decode_message(0x281, frame)
    assert isinstance(decoded, dict)
    assert (str(decoded["state"]), str(decoded["fault_code"]), decoded["current"]) == ("fault", "quick_stop", -0.25)
