"""The bus fault proxy: the pure core frame by frame (exact frames out, exact times, seeded
choices), every kind and trigger, the spec errors, and the pump between two python-can
``virtual`` buses end to end."""

from __future__ import annotations

import itertools
import json
import statistics
import threading
import time
from collections.abc import Callable, Iterator

import can
import pytest

from drivers.protocol import ENCODER_MODULUS, FrameError, FunctionCode, NodeCodec, encode_sync
from hil.faults.bus_faults import CAN_ERR_BUSOFF, CAN_ERR_RESTARTED, ERROR_CLASSES, KINDS
from hil.faults.proxy import TO_CONTROLLER, TO_DRIVES, Emission, FaultProxy, ProxyPump
from hil_common import CONFIG_DIR
from hil_common.fault_spec import FaultSpecError, load_fault_file, parse_fault

N1, N2 = NodeCodec(1), NodeCodec(2)


def frame(can_id: int, data: bytes = b"", **flags: bool) -> can.Message:
    return can.Message(arbitration_id=can_id, is_extended_id=flags.pop("is_extended_id", False), data=data, **flags)


def sync(counter: int) -> can.Message:
    return frame(FunctionCode.SYNC, encode_sync(counter))


def encoder(codec: NodeCodec, count: int, sync_counter: int = 0, status: int = 1) -> can.Message:
    return frame(codec.encoder_id, codec.encode_encoder(count, sync_counter, status))


def command(codec: NodeCodec, current_a: float = 0.5, alive: int = 0) -> can.Message:
    return frame(codec.current_cmd_id, codec.encode_current_cmd(current_a, alive))


def proxy(*faults: str, seed: int = 0) -> FaultProxy:
    return FaultProxy([parse_fault(text) for text in faults], seed=seed)


def wire(emissions: list[Emission]) -> list[tuple[float, str, int, bytes]]:
    """(time [s], direction, id, payload) of each emission."""
    return [(e.at_s, e.direction, e.msg.arbitration_id, bytes(e.msg.data)) for e in emissions]


def ids(emissions: list[Emission]) -> list[int]:
    return [e.msg.arbitration_id for e in emissions]


def cycle(p: FaultProxy, k: int, now_s: float) -> list[Emission]:
    """One lockstep cycle k: SYNC k out, node 1's and node 2's ENCODER (count 1000+k) back,
    node 1's command out; everything the proxy sends, with :meth:`FaultProxy.due` after each."""
    out = []
    for msg, direction in (
        (sync(k), TO_DRIVES),
        (encoder(N1, 1000 + k, k), TO_CONTROLLER),
        (encoder(N2, 2000 + k, k), TO_CONTROLLER),
        (command(N1, alive=k % 16), TO_DRIVES),
    ):
        out += p.on_frame(msg, direction, now_s)
        out += p.due(now_s)
    return out


# -- no fault ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "msg",
    [
        sync(7),
        encoder(N1, 123456, 7),
        frame(0x7FF, bytes(8)),
        frame(0x1ABCDEF0, b"\x01\x02", is_extended_id=True),
        can.Message(arbitration_id=0x181, is_extended_id=False, is_remote_frame=True, dlc=6),
        can.Message(arbitration_id=0x123, is_extended_id=False, is_fd=True, bitrate_switch=True, data=bytes(range(12))),
    ],
)
@pytest.mark.parametrize("direction", [TO_DRIVES, TO_CONTROLLER])
def test_without_faults_every_frame_is_forwarded_unchanged_as_a_new_object(msg, direction):
    p = proxy()
    out = p.on_frame(msg, direction, 1.5)
    assert len(out) == 1 and out[0].at_s == 1.5 and out[0].direction == direction
    sent = out[0].msg
    assert sent is not msg and sent.equals(msg, timestamp_delta=None, check_channel=False)
    assert p.due(10.0) == [] and p.next_due_s() is None
    assert p.summary()["directions"][direction] == {
        "received": 1,
        "forwarded": 1,
        "injected": 0,
        "blocked": 0,
        "error_frames_received": 0,
    }


def test_received_error_frames_are_counted_not_forwarded():
    p = proxy()
    assert p.on_frame(can.Message(arbitration_id=0x88, is_error_frame=True, dlc=8), TO_CONTROLLER, 0.0) == []
    assert p.summary()["directions"][TO_CONTROLLER]["error_frames_received"] == 1


def test_a_direction_that_is_not_one_is_refused():
    with pytest.raises(ValueError, match="'sideways'"):
        proxy().on_frame(sync(0), "sideways", 0.0)


# -- filters and selection ---------------------------------------------------------------------

TRAFFIC = [  # (frame, direction) of one cycle with two drives
    (sync(1), TO_DRIVES),
    (encoder(N1, 10, 1), TO_CONTROLLER),
    (encoder(N2, 20, 1), TO_CONTROLLER),
    (frame(N1.velocity_id, N1.encode_velocity(0.5, 1)), TO_CONTROLLER),
    (command(N1), TO_DRIVES),
    (command(N2), TO_DRIVES),
    (frame(N2.status_id, bytes(8)), TO_CONTROLLER),
    (frame(N1.drive_control_id, bytes(2)), TO_DRIVES),
]
ALL_IDS = [msg.arbitration_id for msg, _ in TRAFFIC]


@pytest.mark.parametrize(
    "spec, dropped",
    [
        ("drop", ALL_IDS),
        ("drop:frame=any", ALL_IDS),
        ("drop:frame=sync", [0x080]),
        ("drop:frame=encoder", [0x181, 0x182]),
        ("drop:frame=encoder,node=2", [0x182]),
        ("drop:node=1", [0x181, 0x381, 0x201, 0x301]),
        ("drop:frame=current-cmd", [0x201, 0x202]),
        ("drop:frame=status", [0x282]),
        ("drop:frame=drive-control", [0x301]),
        ("drop:frame=velocity", [0x381]),
        ("drop:id=0x202", [0x202]),
        ("drop:id=0x182,frame=encoder,node=2", [0x182]),
        ("drop:direction=to-drives", [0x080, 0x201, 0x202, 0x301]),
        ("drop:direction=to-controller,node=2", [0x182, 0x282]),
        ("drop:direction=to-controller,frame=sync", []),
        ("silence:node=2", [0x182, 0x282]),
        ("silence:node=1", [0x181, 0x381]),
    ],
)
def test_drop_removes_exactly_the_frames_its_filter_matches(spec, dropped):
    p = proxy(spec)
    out = [e for msg, direction in TRAFFIC for e in p.on_frame(msg, direction, 0.0)]
    assert ids(out) == [i for i in ALL_IDS if i not in dropped]
    assert p.summary()["faults"][0]["dropped"] == len(dropped)


def test_extended_ids_match_only_frame_any():
    assert ids(proxy("drop:id=0x181").on_frame(frame(0x181, bytes(6), is_extended_id=True), TO_CONTROLLER, 0)) == [
        0x181
    ]
    assert proxy("drop").on_frame(frame(0x181, bytes(6), is_extended_id=True), TO_CONTROLLER, 0) == []


def _selected(p: FaultProxy, frames: int) -> list[int]:
    """Which of ``frames`` numbered frames a drop removed."""
    kept = {
        int.from_bytes(e.msg.data, "little")
        for k in range(frames)
        for e in p.on_frame(frame(0x123, k.to_bytes(4, "little")), TO_DRIVES, 0.0)
    }
    return [k for k in range(frames) if k not in kept]


@pytest.mark.parametrize(
    "spec, dropped",
    [
        ("drop:burst=3", [0, 1, 2]),
        ("drop:every=4", [0, 4, 8, 12]),
        ("drop:burst=2,every=5", [0, 1, 5, 6, 10, 11, 15]),
        ("drop:burst=1,every=1", list(range(16))),
        ("drop:p=0", []),
    ],
)
def test_burst_and_every_count_matching_frames(spec, dropped):
    assert _selected(proxy(spec), 16) == dropped


def test_burst_counts_only_matching_frames_while_active():
    p = proxy("drop:frame=encoder,node=1,at_s=1.0,burst=2")
    seen = []
    for k, now_s in enumerate([0.0, 0.5, 1.0, 1.1, 1.2, 1.3]):
        p.on_frame(command(N1), TO_DRIVES, now_s)  # another id: not counted
        seen += [N1.decode_encoder(e.msg.data).count for e in p.on_frame(encoder(N1, k), TO_CONTROLLER, now_s)]
    assert seen == [0, 1, 4, 5]
    assert p.summary()["faults"][0] == {
        "kind": "drop",
        "source": "--fault 'drop:frame=encoder,node=1,at_s=1.0,burst=2'",
        "matched": 4,
        "dropped": 2,
    }


def test_p_is_seeded_per_fault_and_about_right():
    first = _selected(proxy("drop:p=0.3", seed=7), 2000)
    assert first == _selected(proxy("drop:p=0.3", seed=7), 2000)
    assert first != _selected(proxy("drop:p=0.3", seed=8), 2000)
    assert 0.25 < len(first) / 2000 < 0.35
    # fault i draws from its own generator: one added after it does not change its draws
    assert first == _selected(proxy("drop:p=0.3", "duplicate:p=0.5", seed=7), 2000)


# -- triggers ----------------------------------------------------------------------------------


def test_at_s_and_duration_s_bound_a_half_open_window():
    p = proxy("drop:at_s=1.0,duration_s=0.5")
    kept = [t for t in (0.0, 0.999, 1.0, 1.2, 1.4999, 1.5, 3.0) if p.on_frame(sync(0), TO_DRIVES, t)]
    assert kept == [0.0, 0.999, 1.5, 3.0]


def test_at_sync_counts_the_controllers_syncs_that_sync_included():
    p = proxy("drop:frame=encoder,node=1,at_sync=3,duration_syncs=2")
    got = {k: [msg.arbitration_id for msg in (e.msg for e in cycle(p, k, now_s=0.001 * k))] for k in range(1, 7)}
    full = [0x080, 0x181, 0x182, 0x201]
    assert got == {1: full, 2: full, 3: [0x080, 0x182, 0x201], 4: [0x080, 0x182, 0x201], 5: full, 6: full}
    assert p.summary()["syncs"] == 6


def test_at_sync_ignores_wall_time_and_syncs_towards_the_controller():
    p = proxy("drop:frame=sync,at_sync=2")
    assert p.on_frame(sync(0), TO_CONTROLLER, 100.0) != []  # not from the controller: not counted
    assert p.on_frame(sync(1), TO_DRIVES, 0.0) != []
    assert p.on_frame(sync(2), TO_DRIVES, 0.0) == []
    assert p.syncs == 2


def test_a_fault_dropping_syncs_does_not_shift_another_faults_at_sync():
    p = proxy("drop:frame=sync,burst=2", "drop:frame=encoder,at_sync=2,burst=1")
    counts = [
        [N1.decode_encoder(e.msg.data).count for e in cycle(p, k, 0.0) if e.msg.arbitration_id == 0x181]
        for k in range(1, 4)
    ]
    assert counts == [[1001], [], [1003]]


# -- kinds -------------------------------------------------------------------------------------


def test_delay_releases_each_frame_at_its_time_and_later_frames_overtake():
    p = proxy("delay:frame=encoder,node=1,delay_s=0.002")
    assert p.on_frame(encoder(N1, 5), TO_CONTROLLER, 1.0) == []
    assert ids(p.on_frame(encoder(N2, 6), TO_CONTROLLER, 1.0005)) == [0x182]
    assert p.next_due_s() == pytest.approx(1.002)
    assert p.due(1.0019) == []
    assert wire(p.due(1.0025)) == [(pytest.approx(1.002), TO_CONTROLLER, 0x181, N1.encode_encoder(5, 0, 1))]
    assert p.next_due_s() is None
    assert p.summary()["faults"][0]["delayed"] == 1 and p.summary()["pending"] == 0


def test_duplicate_sends_copies_right_after():
    p = proxy("duplicate:frame=sync,copies=2")
    out = p.on_frame(sync(9), TO_DRIVES, 0.25)
    assert wire(out) == [(0.25, TO_DRIVES, 0x080, b"\x09")] * 3
    assert len({id(e.msg) for e in out}) == 3
    assert p.summary()["faults"][0]["duplicated"] == 2


@pytest.mark.parametrize(
    "spec, order",
    [
        ("reorder:frame=encoder", [2, 1, 4, 3, 6, 5]),
        ("reorder:frame=encoder,burst=1", [2, 1, 3, 4, 5, 6]),
        ("reorder:frame=encoder,every=3", [2, 1, 3, 5, 4, 6]),
    ],
)
def test_reorder_swaps_a_held_frame_with_the_next_matching_one(spec, order):
    p = proxy(spec)
    out = []
    for count in range(1, 7):
        out += p.on_frame(encoder(N1, count), TO_CONTROLLER, 0.0)
        out += p.on_frame(sync(count), TO_DRIVES, 0.0)  # not matching: passes at once
    assert [N1.decode_encoder(e.msg.data).count for e in out if e.msg.arbitration_id == 0x181] == order


def test_reorder_reports_a_frame_still_held():
    p = proxy("reorder:frame=sync")
    assert p.on_frame(sync(1), TO_DRIVES, 0.0) == []
    assert p.summary()["faults"][0]["holding"] == 1


@pytest.mark.parametrize("bits", [1, 2, 3])
def test_corrupt_flips_exactly_bits_of_the_payload_and_the_crc_catches_it(bits):
    for seed in range(20):
        p = proxy(f"corrupt:frame=encoder,bits={bits}", seed=seed)
        original = encoder(N1, 0x123456, 42)
        (out,) = p.on_frame(original, TO_CONTROLLER, 0.0)
        assert out.msg.arbitration_id == 0x181 and out.msg.dlc == 6
        flipped = sum(bin(a ^ b).count("1") for a, b in zip(out.msg.data, original.data))
        assert flipped == bits
        with pytest.raises(FrameError) as caught:
            N1.decode_encoder(out.msg.data)
        assert caught.value.kind == "crc"


def test_corrupt_is_deterministic_given_the_seed():
    def run(seed: int) -> list[bytes]:
        p = proxy("corrupt:bits=2,p=0.5", seed=seed)
        return [bytes(e.msg.data) for k in range(50) for e in p.on_frame(encoder(N1, k), TO_CONTROLLER, 0.0)]

    assert run(3) == run(3) and run(3) != run(4)


def test_corrupt_leaves_frames_without_payload_alone():
    p = proxy("corrupt")
    assert (
        len(
            p.on_frame(
                can.Message(arbitration_id=0x181, is_extended_id=False, is_remote_frame=True, dlc=6), TO_CONTROLLER, 0.0
            )
        )
        == 1
    )
    assert p.summary()["faults"][0]["no_payload"] == 1


def test_spoof_resends_the_payload_under_a_foreign_or_another_nodes_id():
    p = proxy("spoof:frame=encoder,node=1,as_id=0x183", "spoof:frame=encoder,node=2,as_id=0x181")
    one, two = encoder(N1, 77, 3), encoder(N2, 88, 3)
    assert wire(p.on_frame(one, TO_CONTROLLER, 0.0)) == [
        (0.0, TO_CONTROLLER, 0x181, bytes(one.data)),
        (0.0, TO_CONTROLLER, 0x183, bytes(one.data)),
    ]
    out = p.on_frame(two, TO_CONTROLLER, 0.0)
    assert ids(out) == [0x182, 0x181]
    with pytest.raises(FrameError) as caught:  # the CRC covers the id: not node 1's frame
        N1.decode_encoder(out[1].msg.data)
    assert caught.value.kind == "crc"
    with pytest.raises(FrameError):
        NodeCodec(3).decode_encoder(one.data)


def test_spoof_then_drop_replaces_the_original():
    p = proxy("spoof:id=0x182,as_id=0x181", "drop:id=0x182")
    assert ids(p.on_frame(encoder(N2, 1), TO_CONTROLLER, 0.0)) == [0x181]


@pytest.mark.parametrize(
    "offset, count, expected",
    [
        (100, 5, 105),
        (-10, 5, ENCODER_MODULUS - 5),  # wraps like the 24-bit field
        (1 << 20, ENCODER_MODULUS - 1, (1 << 20) - 1),
    ],
)
def test_encoder_jump_rewrites_the_count_with_a_valid_crc(offset, count, expected):
    p = proxy(f"encoder-jump:node=1,counts={offset}")
    (out,) = p.on_frame(encoder(N1, count, sync_counter=9, status=0x5), TO_CONTROLLER, 0.0)
    assert tuple(N1.decode_encoder(out.msg.data)) == (expected, 9, 0x5)
    (other,) = p.on_frame(encoder(N2, count), TO_CONTROLLER, 0.0)
    assert N2.decode_encoder(other.msg.data).count == count
    assert p.summary()["faults"][0] == {
        "kind": "encoder-jump",
        "source": f"--fault 'encoder-jump:node=1,counts={offset}'",
        "matched": 1,
        "rewritten": 1,
        "undecodable": 0,
    }


def test_encoder_freeze_holds_the_last_count_forwarded_before_it():
    p = proxy("encoder-freeze:node=1,at_sync=3,duration_syncs=3")
    counts = [
        N1.decode_encoder(e.msg.data) for k in range(1, 8) for e in cycle(p, k, 0.0) if e.msg.arbitration_id == 0x181
    ]
    assert [c.count for c in counts] == [1001, 1002, 1002, 1002, 1002, 1006, 1007]
    assert [c.sync_counter for c in counts] == [1, 2, 3, 4, 5, 6, 7]  # only the count is frozen


def test_encoder_faults_pass_frames_they_cannot_decode():
    p = proxy("corrupt:id=0x181", "encoder-jump:node=1,counts=5")
    (out,) = p.on_frame(encoder(N1, 1), TO_CONTROLLER, 0.0)
    with pytest.raises(FrameError):
        N1.decode_encoder(out.msg.data)
    assert p.summary()["faults"][1]["undecodable"] == 1


def test_babble_injects_at_its_rate_within_its_window():
    p = proxy("babble:rate_hz=1000,at_s=0.010,duration_s=0.0035,direction=to-drives")
    assert p.next_due_s() == pytest.approx(0.010)
    out = p.due(0.0115)
    assert wire(out) == [
        (pytest.approx(0.010), TO_DRIVES, 0x001, bytes(8)),
        (pytest.approx(0.011), TO_DRIVES, 0x001, (1).to_bytes(8, "little")),
    ]
    assert ids(p.due(1.0)) == [0x001, 0x001]  # 0.012 and 0.013; 0.014 is past the window
    assert p.next_due_s() is None
    assert all(e.msg.dlc == 8 and not e.msg.is_extended_id for e in out)
    assert p.summary()["directions"][TO_DRIVES]["injected"] == 4
    assert p.summary()["directions"][TO_CONTROLLER]["injected"] == 0


def test_babble_from_at_sync_starts_at_that_syncs_arrival():
    p = proxy("babble:id=0x010,rate_hz=100,at_sync=2,duration_syncs=1")
    p.on_frame(sync(1), TO_DRIVES, 0.5)
    assert p.due(1.0) == [] and p.next_due_s() is None
    p.on_frame(sync(2), TO_DRIVES, 1.25)
    assert p.next_due_s() == 1.25
    assert [(e.at_s, e.direction) for e in p.due(1.265)] == [
        (1.25, TO_DRIVES),
        (1.25, TO_CONTROLLER),
        (pytest.approx(1.26), TO_DRIVES),
        (pytest.approx(1.26), TO_CONTROLLER),
    ]
    p.on_frame(sync(3), TO_DRIVES, 1.275)  # the window ends here
    assert [e.at_s for e in p.due(2.0)] == [pytest.approx(1.27)] * 2
    assert p.next_due_s() is None


@pytest.mark.parametrize("name", sorted(ERROR_CLASSES))
def test_error_frames_carry_the_socketcan_class_and_details(name):
    p = proxy(f"error-frames:class={name},rate_hz=50,direction=to-controller")
    out = p.due(0.05)
    assert [e.at_s for e in out] == [0.0, pytest.approx(0.02), pytest.approx(0.04)]
    class_bits, crtl, prot, location = ERROR_CLASSES[name]
    for e in out:
        assert e.msg.is_error_frame and e.msg.arbitration_id == class_bits and e.direction == TO_CONTROLLER
        assert bytes(e.msg.data) == bytes((0, crtl, prot, location, 0, 0, 0, 0))


def test_bus_off_blocks_everything_both_ways_and_reports_like_socketcan():
    p = proxy("delay:frame=sync,delay_s=0.5", "babble:rate_hz=10", "bus-off:at_s=1.0,duration_s=2.0")
    assert p.on_frame(sync(1), TO_DRIVES, 0.75) == []  # due at 1.25, inside the bus-off
    babble_before = len(p.due(0.99))
    assert babble_before == 20  # 0.0 .. 0.9, both ways
    assert p.next_due_s() == 1.0
    out = p.due(1.0)
    assert [(e.direction, e.msg.arbitration_id, e.msg.is_error_frame, bytes(e.msg.data)) for e in out] == [
        (TO_DRIVES, CAN_ERR_BUSOFF, True, bytes(8)),
        (TO_CONTROLLER, CAN_ERR_BUSOFF, True, bytes(8)),
    ]
    assert CAN_ERR_BUSOFF == 0x40
    assert p.on_frame(encoder(N1, 1), TO_CONTROLLER, 1.5) == []
    assert p.on_frame(command(N1), TO_DRIVES, 2.9) == []
    assert p.due(2.99) == []  # the delayed SYNC and the babble are blocked too
    out = p.due(3.0)
    assert [(e.msg.arbitration_id, e.msg.is_error_frame) for e in out][:2] == [(CAN_ERR_RESTARTED, True)] * 2
    assert ids(out[2:]) == [0x001, 0x001]  # babbling again
    assert ids(p.on_frame(command(N1), TO_DRIVES, 3.0)) == [0x201]
    summary = p.summary()
    # babble at 1.0 .. 2.9 (20 ticks) each way, plus the SYNC delayed into the bus-off and a command
    assert summary["directions"][TO_DRIVES]["blocked"] == 20 + 2
    assert summary["directions"][TO_CONTROLLER]["blocked"] == 20 + 1  # and an ENCODER
    assert summary["faults"][2] == {
        "kind": "bus-off",
        "source": "--fault 'bus-off:at_s=1.0,duration_s=2.0'",
        "injected": 4,
        "blocked": 43,
    }


def test_faults_apply_in_order_each_to_what_the_last_left():
    p = proxy("duplicate:frame=sync", "corrupt:frame=sync", seed=1)
    out = p.on_frame(sync(0), TO_DRIVES, 0.0)
    assert len(out) == 2 and all(e.msg.data[0] != 0 for e in out)


def test_the_same_seed_gives_the_same_frames():
    faults = (
        "drop:p=0.1",
        "corrupt:p=0.1,bits=3",
        "delay:p=0.2,delay_s=0.0003",
        "duplicate:p=0.05",
        "reorder:frame=encoder,p=0.2",
        "babble:rate_hz=2000,at_sync=10,duration_syncs=5",
    )

    def run(seed: int) -> list[tuple[float, str, int, bytes]]:
        p = proxy(*faults, seed=seed)
        return wire([e for k in range(1, 200) for e in cycle(p, k, 0.001 * k)] + p.due(1.0))

    assert run(5) == run(5) and run(5) != run(6)


def test_the_summary_is_json_ready():
    p = proxy(
        "drop:p=0.5",
        "silence:node=1",
        "encoder-jump:node=1,counts=1",
        "encoder-freeze:node=1",
        "delay:delay_s=1",
        "spoof:as_id=1",
        "babble",
        "error-frames",
        "bus-off:at_s=5",
    )
    for k in range(3):
        cycle(p, k, 0.0)
    p.due(0.1)
    assert [f["kind"] for f in json.loads(json.dumps(p.summary()))["faults"]] == [
        "drop",
        "silence",
        "encoder-jump",
        "encoder-freeze",
        "delay",
        "spoof",
        "babble",
        "error-frames",
        "bus-off",
    ]


# -- bad specs ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "text, key",
    [
        ("nope", "unknown fault kind 'nope'"),
        ("drop:frm=sync", "frm: unknown key"),
        ("drop:direction=up", "direction:"),
        ("drop:p=2", "p:"),
        ("drop:p=-0.1", "p:"),
        ("drop:frame=syncs", "frame:"),
        ("drop:node=0", "node:"),
        ("drop:node=128", "node:"),
        ("drop:id=0x800", "id:"),
        ("drop:frame=sync,node=1", "node:"),
        ("drop:id=0x181,frame=status", "id:"),
        ("drop:id=0x181,node=2", "id:"),
        ("drop:burst=0", "burst:"),
        ("drop:burst=3,every=2", "burst:"),
        ("drop:at_s=-1", "at_s:"),
        ("drop:duration_s=0", "duration_s:"),
        ("drop:at_s=1,at_sync=2", "at_sync:"),
        ("drop:at_sync=2,duration_s=1", "duration_s:"),
        ("drop:duration_syncs=2", "duration_syncs:"),
        ("delay", "delay_s: required"),
        ("delay:delay_s=fast", "delay_s:"),
        ("duplicate:copies=0", "copies:"),
        ("corrupt:bits=0", "bits:"),
        ("spoof", "as_id: required"),
        ("spoof:as_id=0x1000", "as_id:"),
        ("babble:rate_hz=0", "rate_hz:"),
        ("babble:frame=sync", "frame: unknown key"),
        ("error-frames:class=loud", "class:"),
        ("bus-off:p=0.5", "p: unknown key"),
        ("encoder-jump:counts=5", "node: required"),
        ("encoder-jump:node=1", "counts: required"),
        ("encoder-jump:node=1,counts=0", "counts:"),
        ("encoder-freeze:node=1,direction=to-drives", "direction: unknown key"),
        ("silence:node=1,frame=status", "frame: unknown key"),
    ],
)
def test_bad_specs_raise_naming_the_fault_and_the_key(text, key):
    with pytest.raises(FaultSpecError) as caught:
        proxy(text)
    assert str(caught.value).startswith(f"--fault {text!r}: ") and key in str(caught.value)


def test_an_unknown_key_error_lists_every_known_key():
    with pytest.raises(FaultSpecError) as caught:
        proxy("drop:duraton_s=1")
    assert "duration_s" in str(caught.value) and "at_sync" in str(caught.value)


def test_every_kind_is_documented_in_the_cli_help():
    from hil.cli.fault_proxy import _EPILOG

    assert all(kind in _EPILOG for kind in KINDS)


def test_the_example_scenario_loads():
    specs = load_fault_file(CONFIG_DIR / "faults" / "bus-drop-encoder.toml")
    p = FaultProxy(specs)
    lost = [k for k in range(1, 1200) if not any(e.msg.arbitration_id == 0x181 for e in cycle(p, k, 0.0))]
    assert lost == [500, 501, 502] + list(range(1000, 1200, 10))


# -- the pump, between two virtual buses -------------------------------------------------------

_channels = itertools.count()


class Rig:
    """A controller endpoint and a drive endpoint on two virtual channels, a pump between them
    serving in a thread."""

    def __init__(self, faults: tuple[str, ...]) -> None:
        name = f"fault-proxy-test-{next(_channels)}-{time.monotonic_ns()}"
        self.controller = can.Bus(interface="virtual", channel=f"{name}-controller")
        self.drive = can.Bus(interface="virtual", channel=f"{name}-drives")
        self.proxy_controller = can.Bus(interface="virtual", channel=f"{name}-controller")
        self.proxy_drive = can.Bus(interface="virtual", channel=f"{name}-drives")
        self.pump = ProxyPump(self.proxy_controller, self.proxy_drive, FaultProxy([parse_fault(t) for t in faults]))
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.pump.serve, args=(self.stop.is_set,), daemon=True)
        self.thread.start()

    def close(self) -> None:
        self.stop.set()
        self.thread.join(5.0)
        assert not self.thread.is_alive()
        for bus in (self.controller, self.drive, self.proxy_controller, self.proxy_drive):
            bus.shutdown()


@pytest.fixture
def make_rig() -> Iterator[Callable[..., Rig]]:
    """``make_rig(*faults)``: a :class:`Rig`, closed after the test."""
    made: list[Rig] = []

    def make(*faults: str) -> Rig:
        made.append(Rig(faults))
        return made[-1]

    yield make
    for rig in made:
        rig.close()


def receive(bus: can.BusABC, count: int, timeout_s: float = 2.0) -> list[can.Message]:
    """Up to ``count`` frames, waiting at most ``timeout_s`` in all, then whatever else comes
    within 20 ms (so a frame too many is seen)."""
    got: list[can.Message] = []
    deadline = time.monotonic() + timeout_s
    while len(got) < count and (left := deadline - time.monotonic()) > 0:
        msg = bus.recv(left)
        if msg is not None:
            got.append(msg)
    while (msg := bus.recv(0.02)) is not None:
        got.append(msg)
    return got


def test_pump_forwards_both_ways_unchanged(make_rig):
    rig = make_rig()
    downstream = [sync(1), command(N1, 0.25, 1), command(N2, -0.5, 1), frame(0x1234567, b"xy", is_extended_id=True)]
    upstream = [encoder(N1, 111, 1), encoder(N2, 222, 1), frame(N1.status_id, bytes(8))]
    for msg in downstream:
        rig.controller.send(msg)
    for msg in upstream:
        rig.drive.send(msg)
    at_drives = receive(rig.drive, len(downstream))
    at_controller = receive(rig.controller, len(upstream))
    assert [(m.arbitration_id, m.is_extended_id, bytes(m.data)) for m in at_drives] == [
        (m.arbitration_id, m.is_extended_id, bytes(m.data)) for m in downstream
    ]
    assert [(m.arbitration_id, bytes(m.data)) for m in at_controller] == [
        (m.arbitration_id, bytes(m.data)) for m in upstream
    ]
    summary = rig.pump.summary()
    assert summary["directions"][TO_DRIVES]["sent"] == 4 and summary["directions"][TO_CONTROLLER]["sent"] == 3


def test_pump_drop_removes_exactly_the_matching_frames(make_rig):
    rig = make_rig("drop:frame=encoder,node=1,burst=3,every=10")
    for k in range(25):
        rig.drive.send(encoder(N1, k, k))
        rig.drive.send(encoder(N2, k, k))
    got = receive(rig.controller, 50 - 9)
    assert [N1.decode_encoder(m.data).count for m in got if m.arbitration_id == 0x181] == [
        k for k in range(25) if k % 10 >= 3
    ]
    assert [N2.decode_encoder(m.data).count for m in got if m.arbitration_id == 0x182] == list(range(25))
    assert rig.pump.summary()["faults"][0]["dropped"] == 9


def test_pump_corrupt_frames_fail_the_crc_and_jumped_ones_decode(make_rig):
    rig = make_rig("corrupt:id=0x182,bits=2", "encoder-jump:node=1,counts=-1000")
    for k in range(10):
        rig.drive.send(encoder(N1, 5000 + k, k))
        rig.drive.send(encoder(N2, 7000 + k, k))
    got = receive(rig.controller, 20)
    assert [N1.decode_encoder(m.data) for m in got if m.arbitration_id == 0x181] == [
        (4000 + k, k, 1) for k in range(10)
    ]
    corrupted = [m for m in got if m.arbitration_id == 0x182]
    assert len(corrupted) == 10
    for msg in corrupted:
        with pytest.raises(FrameError) as caught:
            N2.decode_encoder(msg.data)
        assert caught.value.kind == "crc"


def test_pump_releases_delayed_frames_on_time(make_rig):
    rig = make_rig("delay:frame=sync,delay_s=0.030")
    sent_at = time.time()
    rig.controller.send(sync(1))
    rig.controller.send(command(N1))
    first, second = receive(rig.drive, 2)
    assert first.arbitration_id == 0x201 and second.arbitration_id == 0x080
    assert 0.030 <= second.timestamp - sent_at < 0.030 + 0.020
    assert rig.pump.summary()["late_s_max"] < 0.020


def test_pump_injects_babble_and_bus_off_error_frames(make_rig):
    rig = make_rig(
        "babble:id=0x005,rate_hz=200,duration_s=0.05,direction=to-drives", "bus-off:at_s=0.1,direction=to-controller"
    )
    babble = receive(rig.drive, 10, timeout_s=1.0)
    assert [m.arbitration_id for m in babble] == [0x005] * 10
    (bus_off,) = receive(rig.controller, 1, timeout_s=1.0)
    assert bus_off.is_error_frame and bus_off.arbitration_id == CAN_ERR_BUSOFF
    rig.controller.send(sync(1))
    assert receive(rig.drive, 0, timeout_s=0.0) == []


class FailingSend(can.BusABC):
    """A bus whose every send fails (a full transmit queue), reading from a virtual channel."""

    def __init__(self, channel: str) -> None:
        self.inner = can.Bus(interface="virtual", channel=channel)
        super().__init__(channel=channel)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        raise can.CanOperationError("Transmit buffer full")

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return self.inner.recv(timeout), False

    def shutdown(self) -> None:
        self.inner.shutdown()
        super().shutdown()


def test_pump_counts_send_errors_and_keeps_going():
    name = f"fault-proxy-test-send-{time.monotonic_ns()}"
    controller = can.Bus(interface="virtual", channel=f"{name}-c")
    proxy_controller = can.Bus(interface="virtual", channel=f"{name}-c")
    drive = FailingSend(f"{name}-d")
    pump = ProxyPump(proxy_controller, drive, FaultProxy([]))
    stop = threading.Event()
    thread = threading.Thread(target=pump.serve, args=(stop.is_set,), daemon=True)
    thread.start()
    try:
        for k in range(5):
            controller.send(sync(k))
        deadline = time.monotonic() + 2.0
        while pump.summary()["directions"][TO_DRIVES]["send_errors"] < 5 and time.monotonic() < deadline:
            time.sleep(0.005)
        assert pump.summary()["directions"][TO_DRIVES]["send_errors"] == 5
        assert thread.is_alive()
    finally:
        stop.set()
        thread.join(5.0)
        for bus in (controller, proxy_controller, drive):
            bus.shutdown()


def test_pump_reraises_what_stopped_the_drive_side_reader():
    class Broken(FailingSend):
        def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
            raise RuntimeError("drive side broke")

    name = f"fault-proxy-test-broken-{time.monotonic_ns()}"
    controller = can.Bus(interface="virtual", channel=f"{name}-c")
    drive = Broken(f"{name}-d")
    try:
        with pytest.raises(RuntimeError, match="drive side broke"):
            ProxyPump(controller, drive, FaultProxy([])).serve(lambda: False)
    finally:
        controller.shutdown()
        drive.shutdown()


def test_pump_forwarding_latency_at_1khz(make_rig):
    """Each frame of a 1 kHz controller leaves the proxy within a few hundred µs (the virtual
    bus stamps a frame when it is sent: the test's send and the proxy's). Loose bound: the
    host is shared; the numbers measured are in the report."""
    rig = make_rig()
    latencies = []
    for k in range(300):
        sent_at = time.time()
        rig.controller.send(sync(k))
        msg = rig.drive.recv(1.0)
        assert msg is not None
        latencies.append(msg.timestamp - sent_at)
        time.sleep(max(0.0, sent_at + 0.001 - time.time()))
    latencies.sort()
    assert statistics.median(latencies) < 0.002, latencies
