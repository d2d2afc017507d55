"""Properties of the drive protocol's codecs (``drivers.protocol``, ``drivers.crc``) over whole
field ranges and over arbitrary bytes.

Every frame round-trips; the encoders round to the field's resolution or refuse with a
ValueError; any bytes at all given to any decoder give a value or a :class:`FrameError` of a
known kind, and a payload that passes its CRC either decodes to fields in their declared
ranges (which re-encode to the same bytes) or is refused as a ``value`` error; every single-bit
error and every payload under another node's id fails the CRC; ids split and join; the alive
and encoder counters keep their arithmetic across wraps.

Each property runs a few hundred examples by default and 10 000 in the long run
(``pytest -m long tests/drivers/test_protocol_properties.py``; see ``property_settings`` in
``tests/conftest.py``). The cross-checks against the DBC file with cantools are in
``test_protocol_dbc.py``.
"""

from __future__ import annotations

import math
from typing import Any, Callable

import pytest
from hypothesis import given
from hypothesis import strategies as st

from drivers.crc import CRC8_XOR_OUT, crc8, crc8_register, id_register
from drivers.protocol import (
    ALIVE_MODULUS,
    ENCODER_MODULUS,
    FRAME_ERROR_KINDS,
    ControlCommand,
    CurrentCommand,
    DriveState,
    EncoderFrame,
    FaultCode,
    FrameError,
    FunctionCode,
    NodeCodec,
    StatusFrame,
    VelocityFrame,
    alive_accepted,
    count_step,
    decode_sync,
    encode_sync,
    frame_id,
    signed_count,
    split_id,
)

NODE_IDS = st.integers(min_value=1, max_value=127)

#: Decoder name → payload length, and the CRC'd id of that frame for a node.
LENGTHS = {"current_cmd": 4, "encoder": 6, "velocity": 6, "status": 8, "drive_control": 2}
CODES = {
    "current_cmd": FunctionCode.CURRENT_CMD,
    "encoder": FunctionCode.ENCODER,
    "velocity": FunctionCode.VELOCITY,
    "status": FunctionCode.STATUS,
    "drive_control": FunctionCode.DRIVE_CONTROL,
}


def decoder(codec: NodeCodec, name: str) -> Callable[[bytes], Any]:
    return getattr(codec, f"decode_{name}")  # type: ignore[no-any-return]


def sign(can_id: int, body: bytes) -> bytes:
    """``body`` followed by its CRC-8 over the id and the body (independent of the codecs)."""
    return body + bytes((crc8(can_id.to_bytes(2, "little") + body),))


# -- round trips --------------------------------------------------------------------------------

#: A valid frame of some kind for some node: (decoder, payload, decoded value expected).
Frame = tuple[Callable[[bytes], Any], bytes, Any]


@st.composite
def valid_frames(draw: st.DrawFn, node: int | None = None) -> Frame:
    """Any frame a node can send, over the whole range of every field."""
    codec = NodeCodec(draw(NODE_IDS) if node is None else node)
    kind = draw(st.sampled_from(sorted(LENGTHS)))
    if kind == "velocity":
        raw, sync = draw(st.integers(-(2**31) + 1, 2**31 - 1)), draw(st.integers(0, 255))
        return codec.decode_velocity, codec.encode_velocity(raw * 1e-6, sync), VelocityFrame(raw * 1e-6, sync)
    if kind == "current_cmd":
        raw, alive = draw(st.integers(-32767, 32767)), draw(st.integers(0, 15))
        return (
            codec.decode_current_cmd,
            codec.encode_current_cmd(raw * 0.001, alive),
            CurrentCommand(raw * 0.001, alive),
        )
    if kind == "encoder":
        count, sync = draw(st.integers(0, ENCODER_MODULUS - 1)), draw(st.integers(0, 255))
        status = draw(st.integers(0, 15))
        return codec.decode_encoder, codec.encode_encoder(count, sync, status), EncoderFrame(count, sync, status)
    if kind == "status":
        fields = (
            draw(st.sampled_from(list(DriveState))),
            draw(st.sampled_from(list(FaultCode))),
            draw(st.integers(-32767, 32767)) * 0.001,
            draw(st.integers(0, 0xFFFF)),
            draw(st.integers(0, 255)),
        )
        return codec.decode_status, codec.encode_status(*fields), StatusFrame(*fields)
    command = draw(st.sampled_from(list(ControlCommand)))
    return codec.decode_drive_control, codec.encode_drive_control(command), command


def test_every_codec_round_trips(property_settings):
    @property_settings
    @given(frame=valid_frames())
    def check(frame: Frame) -> None:
        decode, data, expected = frame
        assert decode(data) == expected

    check()


def test_sync_round_trips_modulo_256(property_settings):
    @property_settings
    @given(counter=st.integers(-(2**70), 2**70))
    def check(counter: int) -> None:
        assert decode_sync(encode_sync(counter)) == counter % 256

    check()


def test_current_rounds_to_the_nearest_milliampere(property_settings):
    @property_settings
    @given(node=NODE_IDS, current_a=st.floats(-32.767, 32.767), alive=st.integers(0, 2**40))
    def check(node: int, current_a: float, alive: int) -> None:
        codec = NodeCodec(node)
        decoded = codec.decode_current_cmd(codec.encode_current_cmd(current_a, alive))
        assert abs(decoded.current_a - current_a) <= 0.0005 + 1e-12
        assert decoded.alive == alive % 16

    check()


def test_velocity_rounds_to_the_nearest_microradian_per_second(property_settings):
    @property_settings
    @given(node=NODE_IDS, velocity=st.floats(-2147.483647, 2147.483647), sync=st.integers(-(2**40), 2**40))
    def check(node: int, velocity: float, sync: int) -> None:
        codec = NodeCodec(node)
        decoded = codec.decode_velocity(codec.encode_velocity(velocity, sync))
        assert abs(decoded.velocity_rad_s - velocity) <= 0.5e-6 + 1e-12
        assert decoded.sync_counter == sync % 256

    check()


def test_encoder_count_and_sync_counter_wrap(property_settings):
    @property_settings
    @given(
        node=NODE_IDS, count=st.integers(-(2**60), 2**60), sync=st.integers(-(2**40), 2**40), status=st.integers(0, 15)
    )
    def check(node: int, count: int, sync: int, status: int) -> None:
        codec = NodeCodec(node)
        assert codec.decode_encoder(codec.encode_encoder(count, sync, status)) == (
            count % ENCODER_MODULUS,
            sync % 256,
            status,
        )

    check()


# -- encoders: a frame, or a ValueError ---------------------------------------------------------

#: Any float, but not beyond 1e305 A, where ``current_a * 1000`` overflows (see the xfail below).
_CURRENTS = st.floats(allow_nan=True, allow_infinity=True).filter(lambda a: not math.isfinite(a) or abs(a) < 1e305)


def test_encoders_give_a_frame_or_a_value_error(property_settings):
    @property_settings
    @given(
        node=NODE_IDS,
        current_a=_CURRENTS,
        number=st.integers(-(2**70), 2**70) | st.integers(-300, 300),
        velocity=st.floats(allow_nan=True, allow_infinity=True),
    )
    def check(node: int, current_a: float, number: int, velocity: float) -> None:
        codec = NodeCodec(node)
        encodable = math.isfinite(current_a) and abs(current_a * 1000.0) < 32767.5
        try:
            frame = codec.encode_current_cmd(current_a, number)
        except ValueError:
            assert not encodable
        else:
            assert encodable and codec.decode_current_cmd(frame).alive == number % 16

        encodable = math.isfinite(velocity) and abs(velocity * 1e6) < 2**31 - 0.5
        try:
            frame = codec.encode_velocity(velocity, number)
        except ValueError:
            assert not encodable
        else:
            assert encodable and codec.decode_velocity(frame).sync_counter == number % 256

        try:
            frame = codec.encode_encoder(number, number, number)
        except ValueError:
            assert number & ~0x0F
        else:
            assert codec.decode_encoder(frame).status == number

        try:
            command = codec.decode_drive_control(codec.encode_drive_control(number))  # type: ignore[arg-type]
        except ValueError:
            assert number not in {int(c) for c in ControlCommand}
        else:
            assert command == number

        for state, fault in ((number, 0), (0, number)):
            try:
                frame = codec.encode_status(state, fault, current_a, number, number)  # type: ignore[arg-type]
            except ValueError:
                assert (
                    not math.isfinite(current_a)
                    or not 0 <= number <= 0xFFFF
                    or state not in {int(s) for s in DriveState}
                    or fault not in {int(f) for f in FaultCode}
                )
            else:
                status = codec.decode_status(frame)  # saturated at ±32.767 A and 255 frames
                assert abs(status.current_a) <= 32.767 + 1e-12 and status.rejected_frames == min(number, 255)

    check()


def test_status_saturates_even_an_absurd_current():
    frame = NodeCodec(1).encode_status(DriveState.ENABLED, FaultCode.NONE, 1e306, 0, 0)
    assert NodeCodec(1).decode_status(frame).current_a == 32.767


# -- decoders: a value, or a FrameError of a known kind -----------------------------------------


def test_arbitrary_bytes_give_a_value_or_a_typed_frame_error(property_settings):
    @property_settings
    @given(node=NODE_IDS, name=st.sampled_from(sorted(LENGTHS) + ["sync"]), data=st.binary(max_size=16))
    def check(node: int, name: str, data: bytes) -> None:
        decode = decode_sync if name == "sync" else decoder(NodeCodec(node), name)
        length = 1 if name == "sync" else LENGTHS[name]
        for payload in (data, bytearray(data)):
            try:
                decode(payload)
            except FrameError as error:
                assert error.kind in FRAME_ERROR_KINDS
                assert (error.kind == "dlc") == (len(data) != length)
                assert error.kind in ("dlc", "crc", "value")
                assert "\n" not in str(error)
            else:
                assert len(data) == length

    check()


def test_a_payload_with_a_good_crc_decodes_in_range_or_is_a_value_error(property_settings):
    # Random bytes almost never pass the CRC: sign arbitrary bodies so that every field check
    # behind it is reached. What is accepted must re-encode to the very same bytes.
    @property_settings
    @given(node=NODE_IDS, name=st.sampled_from(sorted(LENGTHS)), data=st.data())
    def check(node: int, name: str, data: st.DataObject) -> None:
        codec = NodeCodec(node)
        body = data.draw(st.binary(min_size=LENGTHS[name] - 1, max_size=LENGTHS[name] - 1))
        payload = sign(frame_id(CODES[name], node), body)
        try:
            value = decoder(codec, name)(payload)
        except FrameError as error:
            assert error.kind == "value"
            return
        if name == "current_cmd":
            assert 0 <= value.alive <= 15 and -32.768 - 1e-12 <= value.current_a <= 32.767 + 1e-12
            if round(value.current_a * 1000) == -32768:
                return  # the field holds −32.768 A, which the encoder refuses (beyond ±32.767 A)
            again = codec.encode_current_cmd(*value)
        elif name == "encoder":
            assert 0 <= value.count < ENCODER_MODULUS and 0 <= value.sync_counter <= 255 and 0 <= value.status <= 15
            again = codec.encode_encoder(*value)
        elif name == "velocity":
            assert abs(value.velocity_rad_s) <= 2147.483648 + 1e-9 and 0 <= value.sync_counter <= 255
            if value.velocity_rad_s < -2147.4836475:
                return  # −2**31 µrad/s: in the field, refused by the encoder, as for the current
            again = codec.encode_velocity(*value)
        elif name == "status":
            assert isinstance(value.state, DriveState) and isinstance(value.fault, FaultCode)
            assert 0 <= value.config_crc <= 0xFFFF and 0 <= value.rejected_frames <= 255
            if round(value.current_a * 1000) == -32768:
                return  # saturated to −32.767 A on encoding
            again = codec.encode_status(*value)
        else:
            assert isinstance(value, ControlCommand)
            again = codec.encode_drive_control(value)
        assert again == payload

    check()


def test_every_single_bit_flip_is_caught_by_the_crc(property_settings):
    @property_settings
    @given(frame=valid_frames(), bit=st.integers(0, 63))
    def check(frame: Frame, bit: int) -> None:
        decode, data, _ = frame
        bit %= 8 * len(data)
        corrupted = bytearray(data)
        corrupted[bit // 8] ^= 1 << (bit % 8)
        with pytest.raises(FrameError) as raised:
            decode(bytes(corrupted))
        assert raised.value.kind == "crc"

    check()


def test_a_payload_under_another_nodes_id_fails_its_crc(property_settings):
    @property_settings
    @given(data=st.data(), sender=NODE_IDS, receiver=NODE_IDS)
    def check(data: st.DataObject, sender: int, receiver: int) -> None:
        if sender == receiver:
            receiver = receiver % 127 + 1
        decode, payload, _ = data.draw(valid_frames(sender))
        wrong = getattr(NodeCodec(receiver), decode.__name__)
        with pytest.raises(FrameError) as raised:
            wrong(payload)
        assert raised.value.kind == "crc"

    check()


# -- the checksum ---------------------------------------------------------------------------------


def test_crc8_detects_every_single_bit_error_in_id_and_payload(property_settings):
    # The protocol's claim for the checksum itself: any message of id bytes and payload
    # (2..9 bytes), any one bit flipped, the CRC differs.
    @property_settings
    @given(message=st.binary(min_size=2, max_size=9), bit=st.integers(0, 71))
    def check(message: bytes, bit: int) -> None:
        bit %= 8 * len(message)
        flipped = bytearray(message)
        flipped[bit // 8] ^= 1 << (bit % 8)
        assert crc8(bytes(flipped)) != crc8(message)

    check()


def test_crc8_register_continues_over_a_split_message(property_settings):
    # What NodeCodec relies on: the register after the id bytes, continued over the payload,
    # is the CRC of the whole message.
    @property_settings
    @given(can_id=st.integers(0, 0x7FF), head=st.binary(max_size=8), tail=st.binary(max_size=8))
    def check(can_id: int, head: bytes, tail: bytes) -> None:
        whole = can_id.to_bytes(2, "little") + head + tail
        assert crc8_register(tail, crc8_register(head, id_register(can_id))) ^ CRC8_XOR_OUT == crc8(whole)

    check()


# -- ids --------------------------------------------------------------------------------------------


def test_every_11_bit_id_splits_into_a_frame_of_a_drive_or_is_unknown():
    # All 2048 ids: exhaustive beats sampled.
    drive_ids = {frame_id(c, n) for c in FunctionCode if c != FunctionCode.SYNC for n in range(1, 128)}
    for can_id in range(0x800):
        try:
            code, node = split_id(can_id)
        except FrameError as error:
            assert error.kind == "unknown-id"
            assert can_id not in drive_ids and can_id != FunctionCode.SYNC
        else:
            assert frame_id(code, node) == can_id
            assert (code, node) == (FunctionCode.SYNC, 0) or (code != FunctionCode.SYNC and 1 <= node <= 127)


def test_any_id_splits_or_is_unknown(property_settings):
    @property_settings
    @given(can_id=st.integers(0, 2**29 - 1) | st.integers(-(2**40), 2**40))
    def check(can_id: int) -> None:
        try:
            code, node = split_id(can_id)
        except FrameError as error:
            assert error.kind == "unknown-id"
        else:
            assert frame_id(code, node) == can_id and 0 <= can_id < 0x800

    check()


# -- counters ---------------------------------------------------------------------------------------


def test_alive_judgement_over_every_pair():
    # 17 × 16 cases, all of them: accepted 1..7 ahead (up to six frames lost), repeated at 0,
    # stale 8..15 ahead (older than the last); the first frame is always accepted.
    for alive in range(ALIVE_MODULUS):
        assert alive_accepted(None, alive) is None
        for last in range(ALIVE_MODULUS):
            step = (alive - last) % ALIVE_MODULUS
            expected = "repeated" if step == 0 else None if step < 8 else "stale"
            assert alive_accepted(last, alive) == expected, (last, alive)


def test_a_stream_losing_up_to_six_frames_is_always_accepted(property_settings):
    @property_settings
    @given(start=st.integers(0, 15), steps=st.lists(st.integers(1, 7), max_size=100))
    def check(start: int, steps: list[int]) -> None:
        last, alive = None, start
        for step in [0, *steps]:
            alive = (alive + step) % ALIVE_MODULUS
            assert alive_accepted(last, alive) is None
            assert alive_accepted(alive, alive) == "repeated"
            assert alive_accepted(alive, (alive - step) % ALIVE_MODULUS) == ("repeated" if step == 0 else "stale")
            last = alive

    check()


def test_count_step_recovers_any_step_across_the_wrap(property_settings):
    half = ENCODER_MODULUS // 2

    @property_settings
    @given(
        previous=st.integers(0, ENCODER_MODULUS - 1),
        step=st.integers(-half, half - 1),
        count=st.integers(0, ENCODER_MODULUS - 1),
    )
    def check(previous: int, step: int, count: int) -> None:
        assert count_step(previous, (previous + step) % ENCODER_MODULUS) == step
        measured = count_step(previous, count)
        assert -half <= measured < half and (previous + measured) % ENCODER_MODULUS == count
        signed = signed_count(count)
        assert -half <= signed < half and signed % ENCODER_MODULUS == count

    check()
