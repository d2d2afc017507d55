"""DriveClient, the controller's end of the drive protocol, against frames sent by hand from a
second node on python-can's virtual bus: what it accepts, what it counts and never acts on,
what it puts on the wire, and how it words a drive that is silent, mismatched or in fault."""

from __future__ import annotations

import itertools
import math
import struct
import time

import can
import pytest

from drivers.client import MAX_READS_PER_CYCLE, DriveClient, DriveError, RigMismatchError
from drivers.crc import crc8
from drivers.protocol import (
    FRAME_ERROR_KINDS,
    ControlCommand,
    DriveState,
    EncoderStatus,
    FaultCode,
    FunctionCode,
    NodeCodec,
)
from drivers.rig import load_rig

_channels = itertools.count()

#: Counts of the cycle accepted before each malformed frame: a frame acted on would change them.
GOOD_COUNTS = (1234, 0xABCDEF)


def signed(can_id: int, body: bytes) -> bytes:
    """``body`` followed by its CRC-8 over the 11-bit id (little-endian) and the body, as the
    DBC file declares it (independent of the codecs under test)."""
    return body + bytes((crc8(bytes((can_id & 0xFF, can_id >> 8)) + body),))


def frame(can_id: int, data: bytes, **flags) -> can.Message:
    return can.Message(arbitration_id=can_id, is_extended_id=flags.pop("is_extended_id", False), data=data, **flags)


@pytest.fixture(scope="module")
def rig():
    return load_rig("scara")


@pytest.fixture
def bus_pair():
    """(controller bus, drive-side bus) on a fresh virtual channel, no receive filters."""
    channel = f"test-client-{next(_channels)}"
    controller = can.Bus(interface="virtual", channel=channel)
    drives = can.Bus(interface="virtual", channel=channel)
    yield controller, drives
    controller.shutdown()
    drives.shutdown()


@pytest.fixture
def client(rig, bus_pair):
    return DriveClient(bus_pair[0], rig)


@pytest.fixture
def drives(bus_pair):
    return bus_pair[1]


@pytest.fixture(scope="module")
def codecs(rig):
    return [NodeCodec(joint.node_id) for joint in rig.joints]


def drain(bus: can.BusABC) -> list[can.Message]:
    frames = []
    while (msg := bus.recv(0.0)) is not None:
        frames.append(msg)
    return frames


def answer(drives, codecs, counter, counts=GOOD_COUNTS, status=0):
    for codec, count in zip(codecs, counts):
        drives.send(frame(codec.encoder_id, codec.encode_encoder(count, counter, status)))


def status_frame(codec, state=DriveState.DISABLED, fault=FaultCode.NONE, config_crc=0):
    return frame(codec.status_id, codec.encode_status(state, fault, 0.0, config_crc, 0))


# -- the good cycle ---------------------------------------------------------------------------


def test_sync_counter_increments_and_wraps_at_256(client, drives):
    counters = [client.send_sync() for _ in range(258)]
    assert counters[:3] == [0, 1, 2] and counters[-3:] == [255, 0, 1]
    sent = drain(drives)
    assert len(sent) == 258
    assert all(m.arbitration_id == 0x080 and not m.is_extended_id for m in sent)
    assert [bytes(m.data) for m in sent[254:258]] == [b"\xfe", b"\xff", b"\x00", b"\x01"]


def test_a_valid_encoder_pair_is_accepted_well_before_the_deadline(client, drives, codecs):
    counter = client.send_sync()
    answer(drives, codecs, counter, counts=(1234, 0xABCDEF), status=EncoderStatus.ENABLED)
    deadline_s = 2.0
    begun = time.monotonic()
    assert client.collect_encoders(begun + deadline_s) == 2
    assert time.monotonic() - begun < 0.5 * deadline_s
    assert client.counts == [1234, 0xABCDEF]
    assert client.encoder_status == [EncoderStatus.ENABLED, EncoderStatus.ENABLED]
    assert list(client.received) == [True, True]
    assert sum(client.rejected.values()) == 0


def test_a_silent_joint_keeps_its_last_count_and_is_marked_missing(client, drives, codecs):
    answer(drives, codecs, client.send_sync())
    assert client.collect_encoders(time.monotonic() + 1.0) == 2
    counter = client.send_sync()
    drives.send(frame(codecs[0].encoder_id, codecs[0].encode_encoder(99, counter, 0)))
    begun = time.monotonic()
    assert client.collect_encoders(begun + 0.05) == 1
    assert time.monotonic() - begun >= 0.04  # waited out the deadline for joint 2
    assert client.counts == [99, GOOD_COUNTS[1]]
    assert list(client.received) == [True, False]


# -- malformed frames: counted per kind, never acted on ----------------------------------------


def _reserved_status_bits(codecs, counter):
    c = codecs[0]
    body = struct.pack("<HBBB", 7, 0, counter, 0x10)
    return frame(c.encoder_id, signed(c.encoder_id, body))


def _bad_crc(codecs, counter):
    data = bytearray(codecs[0].encode_encoder(7, counter, 0))
    data[-1] ^= 0x01
    return frame(codecs[0].encoder_id, bytes(data))


MALFORMED = {
    # name: (frame builder (codecs, awaited SYNC counter) -> message, kind counted)
    "dlc-short": (lambda c, n: frame(c[0].encoder_id, c[0].encode_encoder(7, n, 0)[:5]), "dlc"),
    "dlc-long": (lambda c, n: frame(c[0].encoder_id, c[0].encode_encoder(7, n, 0) + b"\x00"), "dlc"),
    "dlc-status": (lambda c, n: frame(c[0].status_id, bytes(7)), "dlc"),
    "bad-crc": (_bad_crc, "crc"),
    "other-node-payload": (lambda c, n: frame(c[0].encoder_id, c[1].encode_encoder(7, n, 0)), "crc"),
    "stale-sync": (lambda c, n: frame(c[0].encoder_id, c[0].encode_encoder(7, (n - 1) % 256, 0)), "stale"),
    "future-sync": (lambda c, n: frame(c[0].encoder_id, c[0].encode_encoder(7, (n + 1) % 256, 0)), "stale"),
    "unknown-id-7ff": (lambda c, n: frame(0x7FF, bytes(6)), "unknown-id"),
    "unknown-id-current-cmd": (lambda c, n: frame(c[0].current_cmd_id, c[0].encode_current_cmd(1.0, 1)), "unknown-id"),
    "extended-id-of-encoder": (
        lambda c, n: frame(c[0].encoder_id, c[0].encode_encoder(7, n, 0), is_extended_id=True),
        "unknown-id",
    ),
    "extended-id-of-status": (
        lambda c, n: frame(
            c[0].status_id, c[0].encode_status(DriveState.FAULT, FaultCode.WATCHDOG, 0.0, 0, 0), is_extended_id=True
        ),
        "unknown-id",
    ),
    "extended-id-other": (lambda c, n: frame(0x1ABCDEF, bytes(6), is_extended_id=True), "unknown-id"),
    "remote": (
        lambda c, n: can.Message(arbitration_id=c[0].encoder_id, is_extended_id=False, is_remote_frame=True, dlc=6),
        "remote",
    ),
    "error-frame": (lambda c, n: can.Message(is_error_frame=True, dlc=0), "error-frame"),
    "reserved-status-bits": (_reserved_status_bits, "value"),
    "status-unknown-state": (
        lambda c, n: frame(c[0].status_id, signed(c[0].status_id, struct.pack("<BBhHB", 3, 0, 0, 0, 0))),
        "value",
    ),
    "status-unknown-fault": (
        lambda c, n: frame(c[0].status_id, signed(c[0].status_id, struct.pack("<BBhHB", 2, 5, 0, 0, 0))),
        "value",
    ),
}


@pytest.mark.parametrize("name", list(MALFORMED))
def test_a_malformed_frame_is_counted_by_kind_and_not_acted_on(client, drives, codecs, name):
    build, kind = MALFORMED[name]
    answer(drives, codecs, client.send_sync())
    assert client.collect_encoders(time.monotonic() + 1.0) == 2
    statuses_before = list(client.statuses)
    counter = client.send_sync()
    drives.send(build(codecs, counter))
    assert client.collect_encoders(time.monotonic() + 0.05) == 0
    assert client.counts == list(GOOD_COUNTS)
    assert list(client.received) == [False, False]
    assert client.statuses == statuses_before == [None, None]
    assert client.drive_faults() == []
    assert client.rejected == {k: int(k == kind) for k in FRAME_ERROR_KINDS}
    assert client.foreign_nodes == set()


def test_a_second_encoder_for_the_same_sync_is_repeated_and_not_taken(client, drives, codecs):
    counter = client.send_sync()
    drives.send(frame(codecs[0].encoder_id, codecs[0].encode_encoder(10, counter, 0)))
    drives.send(frame(codecs[0].encoder_id, codecs[0].encode_encoder(555, counter, EncoderStatus.FAULT)))
    drives.send(frame(codecs[1].encoder_id, codecs[1].encode_encoder(20, counter, 0)))
    assert client.collect_encoders(time.monotonic() + 1.0) == 2
    assert client.counts == [10, 20]
    assert client.encoder_status == [0, 0]
    assert client.rejected == {k: int(k == "repeated") for k in FRAME_ERROR_KINDS}


def test_a_malformed_frame_does_not_stop_the_wait_for_the_good_ones(client, drives, codecs):
    counter = client.send_sync()
    drives.send(frame(codecs[1].encoder_id, codecs[0].encode_encoder(5, counter, 0)))  # node 1's bytes, node 2's id
    answer(drives, codecs, counter, counts=(11, 22))
    assert client.collect_encoders(time.monotonic() + 1.0) == 2
    assert client.counts == [11, 22]
    assert client.rejected["crc"] == 1


@pytest.mark.parametrize("code", [FunctionCode.ENCODER, FunctionCode.STATUS])
def test_frames_of_a_node_the_rig_does_not_have_are_unknown_and_named(client, drives, code):
    node3 = NodeCodec(3)
    counter = client.send_sync()
    if code == FunctionCode.ENCODER:
        msg = frame(node3.encoder_id, node3.encode_encoder(7, counter, 0))
    else:
        msg = frame(node3.status_id, node3.encode_status(DriveState.ENABLED, FaultCode.NONE, 0.0, 0, 0))
    drives.send(msg)
    assert client.collect_encoders(time.monotonic() + 0.05) == 0
    assert client.rejected == {k: int(k == "unknown-id") for k in FRAME_ERROR_KINDS}
    assert client.foreign_nodes == {3}
    assert client.counts == [0, 0] and client.statuses == [None, None]


def test_an_unknown_id_outside_the_drive_range_names_no_foreign_node(client, drives):
    drives.send(frame(0x7FF, bytes(6)))
    drives.send(frame(0x203, bytes(4)))  # a CURRENT_CMD of node 3 is not an answer from node 3
    client.send_sync()
    assert client.collect_encoders(time.monotonic() + 0.05) == 0
    assert client.rejected["unknown-id"] == 2
    assert client.foreign_nodes == set()


# -- bounded reads ---------------------------------------------------------------------------


def test_a_babbling_node_cannot_hold_the_cycle_past_max_reads(client, drives, codecs):
    assert MAX_READS_PER_CYCLE == 64
    counter = client.send_sync()
    for _ in range(500):
        drives.send(frame(0x7FF, bytes(8)))
    answer(drives, codecs, counter)  # behind the babble
    deadline_s = 5.0
    begun = time.monotonic()
    assert client.collect_encoders(begun + deadline_s) == 0
    assert time.monotonic() - begun < 0.5 * deadline_s
    assert client.rejected["unknown-id"] == 64
    # each further cycle reads at most 64 more: the other 436 take six full cycles and 52 reads
    answered = [client.collect_encoders(time.monotonic() + deadline_s) for _ in range(6)]
    assert answered == [0] * 6
    assert client.rejected["unknown-id"] == 7 * 64
    assert client.collect_encoders(time.monotonic() + deadline_s) == 2  # 52 babbles, then the pair
    assert client.rejected["unknown-id"] == 500
    assert client.counts == list(GOOD_COUNTS)


# -- commands out ------------------------------------------------------------------------------


def current_cmd_bytes(node: int, raw_ma: int, alive: int) -> bytes:
    """CURRENT_CMD as the DBC declares it: int16 mA, alive in the low nibble, CRC-8."""
    can_id = 0x200 + node
    return signed(can_id, struct.pack("<hB", raw_ma, alive))


def commands_by_node(frames):
    out = {1: [], 2: []}
    for msg in frames:
        assert not msg.is_extended_id
        out[msg.arbitration_id - 0x200].append(bytes(msg.data))
    return out


def test_send_currents_puts_exact_bytes_with_alive_counters_wrapping_at_16(client, drives):
    rounds = [(0.5 + k * 0.001, -1.25 - k * 0.001) for k in range(18)]
    for currents in rounds:
        client.send_currents(currents)
    frames = drain(drives)
    assert len(frames) == 36 and {m.arbitration_id for m in frames} == {0x201, 0x202}
    assert all(m.dlc == 4 for m in frames)
    alive = [(k + 1) % 16 for k in range(18)]
    assert alive[:3] == [1, 2, 3] and alive[14:18] == [15, 0, 1, 2]
    by_node = commands_by_node(frames)
    assert by_node[1] == [current_cmd_bytes(1, 500 + k, alive[k]) for k in range(18)]
    assert by_node[2] == [current_cmd_bytes(2, -1250 - k, alive[k]) for k in range(18)]


def test_send_currents_golden_bytes(client, drives):
    client.send_currents((1.0, -0.5))
    # 1000 mA = 0x03E8, −500 mA = 0xFE0C (little-endian), alive 1, CRC-8 over id and body
    assert [bytes(m.data) for m in drain(drives)] == [
        bytes((0xE8, 0x03, 0x01)) + bytes((crc8(b"\x01\x02\xe8\x03\x01"),)),
        bytes((0x0C, 0xFE, 0x01)) + bytes((crc8(b"\x02\x02\x0c\xfe\x01"),)),
    ]


@pytest.mark.parametrize(
    ("current_a", "raw_ma"),
    [
        (1.2344, 1234),
        (1.2346, 1235),
        (-1.2346, -1235),
        (0.0004, 0),
        (-0.0004, 0),
        (32.767, 32767),
        (32.7674, 32767),
        (-32.7674, -32767),
    ],
)
def test_send_currents_rounds_to_one_milliamp(client, drives, current_a, raw_ma):
    client.send_currents((current_a, 0.0))
    first = drain(drives)[0]
    assert first.arbitration_id == 0x201
    assert bytes(first.data) == current_cmd_bytes(1, raw_ma, 1)


@pytest.mark.parametrize("bad_a", [math.nan, math.inf, -math.inf, 32.7676, -32.7676, 40.0])
def test_an_unencodable_current_raises_and_sends_nothing_for_that_joint(client, drives, bad_a):
    with pytest.raises(ValueError, match="node 1"):
        client.send_currents((bad_a, 1.0))
    assert drain(drives) == []  # neither joint 1 nor the one after it
    with pytest.raises(ValueError, match="node 2"):
        client.send_currents((1.0, bad_a))
    frames = drain(drives)
    assert [(m.arbitration_id, bytes(m.data)) for m in frames] == [(0x201, current_cmd_bytes(1, 1000, 1))]
    # the failed joints' alive counters did not advance
    client.send_currents((0.25, 0.25))
    assert commands_by_node(drain(drives)) == {
        1: [current_cmd_bytes(1, 250, 2)],
        2: [current_cmd_bytes(2, 250, 1)],
    }


@pytest.mark.parametrize(
    ("command", "value"),
    [
        (ControlCommand.ENABLE, 1),
        (ControlCommand.DISABLE, 2),
        (ControlCommand.CLEAR_FAULT, 3),
        (ControlCommand.QUICK_STOP, 4),
    ],
)
def test_command_all_sends_drive_control_to_both_nodes(client, drives, command, value):
    client.command_all(command)
    frames = drain(drives)
    assert [(m.arbitration_id, m.is_extended_id, bytes(m.data)) for m in frames] == [
        (0x301, False, signed(0x301, bytes((value,)))),
        (0x302, False, signed(0x302, bytes((value,)))),
    ]


# -- start-up: silence, mismatch, fault --------------------------------------------------------


def test_wait_for_status_returns_once_every_drive_answered(client, drives, codecs, rig):
    for codec, joint in zip(codecs, rig.joints):
        drives.send(status_frame(codec, config_crc=rig.config_crc(joint)))
    begun = time.monotonic()
    client.wait_for_status(2.0)
    assert time.monotonic() - begun < 1.0
    assert [s.state for s in client.statuses] == [DriveState.DISABLED, DriveState.DISABLED]
    client.check_configuration()  # the rig's own CRCs: no error


@pytest.mark.parametrize(
    ("answering", "silent"),
    [((), ("node 1 (joint1)", "node 2 (joint2)")), ((0,), ("node 2 (joint2)",)), ((1,), ("node 1 (joint1)",))],
)
def test_wait_for_status_timeout_names_the_silent_nodes(client, drives, codecs, answering, silent):
    for i in answering:
        drives.send(status_frame(codecs[i]))
    begun = time.monotonic()
    with pytest.raises(DriveError) as caught:
        client.wait_for_status(0.2)
    assert 0.2 <= time.monotonic() - begun < 1.0
    text = str(caught.value)
    assert f"no STATUS from drive {', '.join(silent)} within 0.2 s on socketcan:vcan0" in text
    for i in answering:
        assert f"node {codecs[i].node} (" not in text
    assert "frames seen from nodes" not in text


def test_wait_for_status_timeout_names_foreign_nodes(client, drives):
    node5 = NodeCodec(5)
    drives.send(status_frame(node5))
    with pytest.raises(
        DriveError,
        match=r"node 1 \(joint1\), node 2 \(joint2\) within 0\.1 s.*"
        r"frames seen from nodes \[5\], which the rig does not have",
    ):
        client.wait_for_status(0.1)


def test_wait_for_status_timeout_names_the_states_when_not_ready(client, drives, codecs):
    drives.send(status_frame(codecs[0], DriveState.ENABLED))
    drives.send(status_frame(codecs[1], DriveState.DISABLED))
    with pytest.raises(
        DriveError,
        match=r"did not reach the requested state within 0\.1 s "
        r"\(node 1 enabled, node 2 disabled\)",
    ):
        client.wait_for_status(0.1, lambda status: status.state == DriveState.ENABLED)


@pytest.mark.parametrize("node_index", [0, 1])
def test_a_wrong_config_crc_is_a_rig_mismatch_naming_node_and_both_crcs(client, drives, codecs, rig, node_index):
    expected = [rig.config_crc(joint) for joint in rig.joints]
    wrong = expected[node_index] ^ 0x5A5A
    for i, codec in enumerate(codecs):
        drives.send(status_frame(codec, config_crc=wrong if i == node_index else expected[i]))
    client.wait_for_status(1.0)
    with pytest.raises(RigMismatchError) as caught:
        client.check_configuration()
    text = str(caught.value)
    joint = rig.joints[node_index]
    assert f"drive node {joint.node_id} ({joint.name}) reports configuration CRC 0x{wrong:04X}" in text
    assert f"rig {rig.path} gives 0x{expected[node_index]:04X}" in text


def test_a_drive_in_fault_is_a_drive_error_not_a_mismatch(client, drives, codecs, rig):
    expected = [rig.config_crc(joint) for joint in rig.joints]
    drives.send(status_frame(codecs[0], config_crc=expected[0]))
    drives.send(status_frame(codecs[1], DriveState.FAULT, FaultCode.WATCHDOG, config_crc=expected[1]))
    client.wait_for_status(1.0)
    with pytest.raises(DriveError) as caught:
        client.check_configuration()
    assert not isinstance(caught.value, RigMismatchError)
    assert "drive node 2 (joint2) is in fault (watchdog)" in str(caught.value)


# -- faults ------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("status_faults", "encoder_bits", "lines"),
    [
        ({}, (0, 0), []),
        ({0: FaultCode.QUICK_STOP}, (0, 0), ["drive node 1 (joint1) fault: quick_stop"]),
        ({1: FaultCode.WATCHDOG}, (0, 0), ["drive node 2 (joint2) fault: watchdog"]),
        ({}, (0, EncoderStatus.FAULT), ["drive node 2 (joint2) reports a fault in its ENCODER status"]),
        ({}, (EncoderStatus.CURRENT_LIMITED | EncoderStatus.COMMAND_STALE | EncoderStatus.ENABLED, 0), []),
        (
            {0: FaultCode.BAD_COMMAND},
            (0, EncoderStatus.FAULT | EncoderStatus.ENABLED),
            ["drive node 1 (joint1) fault: bad_command", "drive node 2 (joint2) reports a fault in its ENCODER status"],
        ),
        # STATUS and ENCODER both say fault: one line, the one with the fault code
        ({0: FaultCode.WATCHDOG}, (EncoderStatus.FAULT, 0), ["drive node 1 (joint1) fault: watchdog"]),
    ],
)
def test_drive_faults_from_status_and_encoder_bits(client, drives, codecs, status_faults, encoder_bits, lines):
    for i, codec in enumerate(codecs):
        fault = status_faults.get(i)
        drives.send(status_frame(codec, DriveState.FAULT if fault else DriveState.ENABLED, fault or FaultCode.NONE))
    counter = client.send_sync()
    for codec, bits in zip(codecs, encoder_bits):
        drives.send(frame(codec.encoder_id, codec.encode_encoder(1, counter, bits)))
    assert client.collect_encoders(time.monotonic() + 1.0) == 2
    assert client.drive_faults() == lines
