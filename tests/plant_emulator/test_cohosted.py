"""The co-hosting buses: their shortcuts give what python-can's general paths give."""

from __future__ import annotations

import itertools
import threading
import time
from typing import Any

import can
import pytest

from plant_emulator.cohosted import CoHostedBus, LeanVirtualBus, copy_message, filter_table

SLOTS = [name for name in can.Message.__slots__ if name != "__weakref__"]

FRAMES = [
    can.Message(arbitration_id=0x181, is_extended_id=False, data=bytes([1, 2, 3, 4, 5, 6])),
    can.Message(arbitration_id=0x201, is_extended_id=False, dlc=4, data=bytearray(4)),
    can.Message(arbitration_id=0x00000181, is_extended_id=True, data=b"\x07"),
    can.Message(arbitration_id=0x601, is_extended_id=False, is_remote_frame=True, dlc=8),
    can.Message(arbitration_id=0x20000080, is_extended_id=True, is_error_frame=True, dlc=8, data=bytes(8)),
    can.Message(arbitration_id=0x080, is_extended_id=False),
    can.Message(arbitration_id=0x123, is_extended_id=False, data=[9, 8, 7], timestamp=12.5),
]


@pytest.mark.parametrize("msg", FRAMES)
@pytest.mark.parametrize("is_rx", [True, False])
def test_copy_message_is_the_constructors_copy(msg: can.Message, is_rx: bool) -> None:
    expected = can.Message(
        timestamp=3.25,
        arbitration_id=msg.arbitration_id,
        is_extended_id=msg.is_extended_id,
        is_remote_frame=msg.is_remote_frame,
        is_error_frame=msg.is_error_frame,
        dlc=msg.dlc,
        data=bytes(msg.data),
        channel="chan",
        is_rx=is_rx,
        check=False,
    )
    copy = copy_message(msg, 3.25, "chan", is_rx)
    for name in SLOTS:  # every slot set (an unset one raises AttributeError), to the same value and type
        assert getattr(copy, name) == getattr(expected, name), name
        assert type(getattr(copy, name)) is type(getattr(expected, name)), name
    assert copy.data is not msg.data  # the receiver's own buffer


FILTER_SETS: list[list[dict[str, Any]]] = [
    [{"can_id": code, "can_mask": 0x780, "extended": False} for code in (0x180, 0x380, 0x280)],
    [{"can_id": 0x181 + i, "can_mask": 0x7FF, "extended": False} for i in range(5)],
    [{"can_id": 0x181, "can_mask": 0x7FF}],  # no "extended": both kinds
    [{"can_id": 0x181, "can_mask": 0x7FF, "extended": True}, {"can_id": 0x100, "can_mask": 0x700}],
    [{"can_id": 0x1FFFFFFF, "can_mask": 0x1FFFF000, "extended": True}],
]


@pytest.mark.parametrize("filters", FILTER_SETS)
def test_filter_table_passes_what_python_can_passes(filters: list[dict[str, Any]]) -> None:
    bus = CoHostedBus(can.Bus(interface="virtual", channel="filter-table"), lambda: None, can_filters=filters)
    try:
        for can_id, extended in itertools.product(
            (
                0x000,
                0x080,
                0x100,
                0x181,
                0x182,
                0x185,
                0x186,
                0x1FF,
                0x281,
                0x381,
                0x481,
                0x7FF,
                0x1FFFF000,
                0x1FFFFFFF,
            ),
            (False, True),
        ):
            if not extended and can_id > 0x7FF:
                continue
            msg = can.Message(arbitration_id=can_id, is_extended_id=extended)
            assert bus._passes(msg) == bus._matches_filters(msg), (hex(can_id), extended)
    finally:
        bus.shutdown()
    assert filter_table(None) is None and filter_table([]) is None


def test_a_waiting_receive_gives_the_cohosted_node_turns() -> None:
    """A frame another thread sends the co-hosted node while the controller's receive waits
    (canopen's SDO client, its Notifier in recv) is answered within the wait, not after it."""
    channel = "cohosted-wait"
    node_bus = LeanVirtualBus(channel=channel)

    def answer() -> None:  # the co-hosted node: echo every request with id + 0x80
        while (request := node_bus.recv(0.0)) is not None:
            node_bus.send(
                can.Message(arbitration_id=request.arbitration_id + 0x80, is_extended_id=False, data=request.data)
            )

    bus = CoHostedBus(LeanVirtualBus(channel=channel), answer)
    try:  # the request goes out on the controller's own bus, from another thread
        timer = threading.Timer(
            0.05, lambda: bus.send(can.Message(arbitration_id=0x601, is_extended_id=False, data=bytes(8)))
        )
        started = time.monotonic()
        timer.start()
        reply = bus.recv(2.0)
        waited = time.monotonic() - started
        timer.join()
        assert reply is not None and reply.arbitration_id == 0x681
        assert waited < 1.0  # at the end of the 2-s wait without the turns
    finally:
        bus.shutdown()
        node_bus.shutdown()
