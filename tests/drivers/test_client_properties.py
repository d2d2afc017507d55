"""Properties of the controller's receive path (``DriveClient._handle``): whatever arrives on the
bus, any 11- or 29-bit id, error and remote flags, any data, the client never raises; a frame is
either taken (a rig drive's ENCODER, VELOCITY or STATUS, fit for the cycle) or counted once
under one kind of ``FRAME_ERROR_KINDS`` and not acted on.

A few hundred examples by default, 10 000 with ``pytest -m long`` (``property_settings``).
"""

from __future__ import annotations

import itertools
from typing import Any

import can
import pytest
from hypothesis import given
from hypothesis import strategies as st

from drivers.client import DriveClient
from drivers.crc import crc8
from drivers.protocol import FRAME_ERROR_KINDS, DriveState, FaultCode, FunctionCode, NodeCodec, frame_id
from drivers.rig import Rig, load_rig

_channels = itertools.count()


@pytest.fixture(scope="module")
def bus() -> Any:
    """A virtual bus for the clients to hold; ``_handle`` never touches it."""
    bus = can.Bus(interface="virtual", channel=f"test-client-properties-{next(_channels)}")
    yield bus
    bus.shutdown()


@pytest.fixture(scope="module")
def rigs() -> list[Rig]:
    """The SCARA rig, differentiating encoder counts, and taking the drives' VELOCITY frames."""
    rig = load_rig("scara")
    return [rig, rig.with_ideal_sensors((0.5, -1.0))]


def _sign(can_id: int, body: bytes) -> bytes:
    return body + bytes((crc8(can_id.to_bytes(2, "little") + body),))


#: Nodes of the rig (1, 2), a node it does not have (3) and the last node id.
_NODES = (1, 2, 3, 127)
_CODES = (
    FunctionCode.ENCODER,
    FunctionCode.VELOCITY,
    FunctionCode.STATUS,
    FunctionCode.CURRENT_CMD,
    FunctionCode.DRIVE_CONTROL,
)
_LENGTHS = {
    FunctionCode.ENCODER: 6,
    FunctionCode.VELOCITY: 6,
    FunctionCode.STATUS: 8,
    FunctionCode.CURRENT_CMD: 4,
    FunctionCode.DRIVE_CONTROL: 2,
}
_CODE_OF = {int(code): code for code in _CODES}


@st.composite
def messages(draw: st.DrawFn) -> can.Message:
    """Anything a bus can deliver, weighted towards frames that get past the first checks:
    the protocol's ids, payloads with a good CRC, and whole valid frames for a recent SYNC."""
    protocol_id = st.builds(frame_id, st.sampled_from(_CODES), st.sampled_from(_NODES))
    can_id = draw(
        st.one_of(protocol_id, st.just(int(FunctionCode.SYNC)), st.integers(0, 0x7FF), st.integers(0, 2**29 - 1))
    )
    code, node = _CODE_OF.get(can_id & ~0x7F), can_id & 0x7F
    data = draw(st.binary(max_size=16))
    if code is not None and draw(st.booleans()):
        codec = NodeCodec(node) if node else None
        choice = draw(st.integers(0, 3))
        if choice == 3:  # the right length, most likely a bad CRC
            data = draw(st.binary(min_size=_LENGTHS[code], max_size=_LENGTHS[code]))
        elif choice == 0 or codec is None:  # any body, good CRC
            data = _sign(can_id, draw(st.binary(min_size=_LENGTHS[code] - 1, max_size=_LENGTHS[code] - 1)))
        elif code == FunctionCode.ENCODER:
            data = codec.encode_encoder(
                draw(st.integers(0, 2**24 - 1)), draw(st.integers(0, 3)), draw(st.integers(0, 15))
            )
        elif code == FunctionCode.VELOCITY:
            data = codec.encode_velocity(draw(st.integers(-(2**31) + 1, 2**31 - 1)) * 1e-6, draw(st.integers(0, 3)))
        elif code == FunctionCode.STATUS:
            data = _sign(
                can_id,
                bytes((draw(st.integers(0, 4)), draw(st.integers(0, 5)))) + draw(st.binary(min_size=5, max_size=5)),
            )
        else:
            data = _sign(can_id, draw(st.binary(min_size=_LENGTHS[code] - 1, max_size=_LENGTHS[code] - 1)))
    flags = draw(st.sampled_from(["plain"] * 6 + ["extended", "error", "remote", "all"]))
    return can.Message(
        arbitration_id=can_id,
        is_extended_id=flags in ("extended", "all") or can_id > 0x7FF,
        is_error_frame=flags in ("error", "all"),
        is_remote_frame=flags in ("remote", "all"),
        data=data,
    )


@st.composite
def answers(draw: st.DrawFn, counter: int) -> can.Message:
    """A valid ENCODER, VELOCITY or STATUS frame of a rig drive, mostly for the SYNC ``counter``."""
    codec = NodeCodec(draw(st.sampled_from((1, 2))))
    sync = draw(st.sampled_from([counter % 256] * 3 + [(counter - 1) % 256]))
    kind = draw(st.sampled_from(["encoder", "velocity", "status"]))
    if kind == "encoder":
        return can.Message(
            arbitration_id=codec.encoder_id,
            is_extended_id=False,
            data=codec.encode_encoder(draw(st.integers(0, 2**24 - 1)), sync, draw(st.integers(0, 15))),
        )
    if kind == "velocity":
        return can.Message(
            arbitration_id=codec.velocity_id,
            is_extended_id=False,
            data=codec.encode_velocity(draw(st.integers(-(2**31) + 1, 2**31 - 1)) * 1e-6, sync),
        )
    state, fault = draw(st.sampled_from(list(DriveState))), draw(st.sampled_from(list(FaultCode)))
    data = codec.encode_status(
        state, fault, draw(st.integers(-32767, 32767)) * 1e-3, draw(st.integers(0, 0xFFFF)), draw(st.integers(0, 300))
    )
    return can.Message(arbitration_id=codec.status_id, is_extended_id=False, data=data)


@st.composite
def traffic(draw: st.DrawFn) -> list[tuple[can.Message, int]]:
    """A burst of frames, each with the SYNC counter the client waits on then (−1: none yet):
    anything at all, valid answers of the rig's drives (some for the SYNC before), repeats,
    and now and then the next SYNC."""
    counter = draw(st.integers(-1, 255))
    frames: list[tuple[can.Message, int]] = []
    for _ in range(draw(st.integers(1, 24))):
        op = draw(st.integers(0, 9))
        if op == 0:
            counter = (counter + 1) % 256
        if op == 1 and frames:
            frames.append((draw(st.sampled_from(frames))[0], counter))
        elif op in (2, 3, 4):
            frames.append((draw(answers(counter)), counter))
        else:
            frames.append((draw(messages()), counter))
    return frames


def _snapshot(client: DriveClient) -> tuple[Any, ...]:
    return (
        list(client.counts),
        list(client.encoder_status),
        list(client.velocities),
        list(client.statuses),
        client.fault_reported,
    )


def test_any_frame_is_taken_or_counted_once_and_never_raises(property_settings, bus, rigs):
    seen: set[str] = set()  # outcomes reached: the property is only as good as its frames

    @property_settings
    @given(rig=st.sampled_from(rigs), frames=traffic())
    def check(rig: Rig, frames: list[tuple[can.Message, int]]) -> None:
        client = DriveClient(bus, rig)
        encoder_index = {c.encoder_id: i for i, c in enumerate(client.codecs)}
        velocity_index = {c.velocity_id: i for i, c in enumerate(client.codecs)}
        status_index = {c.status_id: i for i, c in enumerate(client.codecs)}
        for msg, counter in frames:
            rejected, before = dict(client.rejected), _snapshot(client)
            frames_in, bytes_in = client.frames_in, client.data_bytes_in
            completed = client._handle(msg, counter)
            assert isinstance(completed, bool)
            assert set(client.rejected) == set(FRAME_ERROR_KINDS)
            counted = {kind: client.rejected[kind] - rejected[kind] for kind in FRAME_ERROR_KINDS}
            assert all(n >= 0 for n in counted.values()) and sum(counted.values()) <= 1
            assert (client.frames_in, client.data_bytes_in) == (frames_in + 1, bytes_in + msg.dlc)
            if msg.is_error_frame:
                assert counted["error-frame"] == 1
            elif msg.is_remote_frame:
                assert counted["remote"] == 1
            elif msg.is_extended_id:
                assert counted["unknown-id"] == 1
            seen.update(kind for kind, n in counted.items() if n)
            if sum(counted.values()):
                assert not completed and _snapshot(client) == before  # never acted on
                continue
            # Taken: a frame of a rig drive, passing every check, and stored as decoded.
            can_id = msg.arbitration_id
            assert not (msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id)
            if can_id in encoder_index:
                index = encoder_index[can_id]
                frame = client.codecs[index].decode_encoder(msg.data)
                assert frame.sync_counter == counter
                assert (client.counts[index], client.encoder_status[index]) == (frame.count, frame.status)
            elif can_id in velocity_index and client.velocity_from_drive:
                index = velocity_index[can_id]
                velocity = client.codecs[index].decode_velocity(msg.data)
                assert velocity.sync_counter == counter and client.velocities[index] == velocity.velocity_rad_s
            else:
                assert can_id in status_index and not completed
                assert client.statuses[status_index[can_id]] == client.codecs[status_index[can_id]].decode_status(
                    msg.data
                )
            seen.add("taken")
            if completed:
                assert client.received[index]

    check()
    # 10 000 random examples reach every kind; which ones the few hundred of the default run reach
    # depends on the order pytest runs the tests in (Hypothesis derives them from its state)
    if property_settings.max_examples >= 10_000:
        assert seen == {*FRAME_ERROR_KINDS, "taken"}, seen
    else:
        assert "taken" in seen and len(seen) >= 3, seen
