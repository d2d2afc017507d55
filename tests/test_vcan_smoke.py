"""Smoke tests of the kernel SocketCAN stack on a virtual CAN interface (vcan).

They need a real Linux CAN stack with a ``vcan`` interface that is up; the channel name is
taken from ``$HIL_VCAN`` (default ``vcan0``). Where it is absent they skip themselves. On a
machine without CAN support in its kernel, run them in a VM: ``bash tests/vcan_vm.sh``.
"""

from __future__ import annotations

import os
import socket
import time

import pytest

CHANNEL = os.environ.get("HIL_VCAN", "vcan0")


def _vcan_missing_reason() -> str | None:
    if not hasattr(socket, "AF_CAN"):
        return "this Python has no socket.AF_CAN (not Linux?)"
    try:
        socket.if_nametoindex(CHANNEL)
    except OSError:
        return f"CAN interface {CHANNEL!r} ($HIL_VCAN) is absent; run these tests in a VM with `bash tests/vcan_vm.sh`"
    try:
        with open(f"/sys/class/net/{CHANNEL}/operstate") as f:
            state = f.read().strip()
    except OSError:
        state = "unknown"
    # A vcan interface that is up reports "unknown" (it has no carrier); "down" means not set up.
    if state == "down":
        return f"CAN interface {CHANNEL!r} is down (`ip link set up {CHANNEL}`)"
    return None


_REASON = _vcan_missing_reason()

pytestmark = [
    pytest.mark.vcan,
    pytest.mark.skipif(_REASON is not None, reason=_REASON or ""),
]

# Generous: Python inside a VM under software emulation is ~50x slower than on the host.
TIMEOUT_S = 5.0


def _bus(**kwargs: object):  # type: ignore[no-untyped-def]
    import can  # imported here: `import can` alone takes ~12 s in an emulated VM

    return can.Bus(interface="socketcan", channel=CHANNEL, **kwargs)


def _recv_until(bus, pred, timeout: float = TIMEOUT_S):  # type: ignore[no-untyped-def]
    """The first received message for which ``pred`` holds, or None after ``timeout``."""
    deadline = time.monotonic() + timeout
    while (left := deadline - time.monotonic()) > 0:
        msg = bus.recv(timeout=left)
        if msg is not None and pred(msg):
            return msg
    return None


def test_frame_round_trip_and_kernel_filter() -> None:
    import can

    with _bus() as tx, _bus(can_filters=[{"can_id": 0x181, "can_mask": 0x7FF}]) as rx:
        # The filter is applied in the kernel (CAN_RAW_FILTER), not emulated in Python.
        assert rx._is_filtered  # noqa: SLF001 - python-can's own flag for a kernel filter

        # A frame with another id first: the filter must drop it, so the first frame that
        # rx sees is the 0x181 one sent after it.
        tx.send(can.Message(arbitration_id=0x201, data=b"\xde\xad", is_extended_id=False))
        tx.send(can.Message(arbitration_id=0x181, data=bytes(range(8)), is_extended_id=False))

        got = rx.recv(timeout=TIMEOUT_S)
        assert got is not None, "no frame received on the filtered bus"
        assert got.arbitration_id == 0x181
        assert not got.is_extended_id
        assert not got.is_error_frame
        assert bytes(got.data) == bytes(range(8))
        assert got.channel == CHANNEL
        # ... and nothing else comes through (the 0x201 frame was dropped in the kernel).
        assert rx.recv(timeout=0.5) is None


def test_error_frame_passes_through_vcan() -> None:
    import can

    # CAN_ERR_BUSOFF (0x40) as the error class. The class bits of the id are matched against
    # the receiver's CAN_RAW_ERR_FILTER mask, so an error frame with class 0 reaches no one.
    err = can.Message(arbitration_id=0x40, is_error_frame=True, is_extended_id=False, dlc=8, data=bytes(8))
    # python-can's socketcan bus sets CAN_RAW_ERR_FILTER = CAN_ERR_MASK (all classes) unless
    # ignore_rx_error_frames=True, which leaves the kernel default (no error frames).
    with _bus() as tx, _bus() as rx, _bus(ignore_rx_error_frames=True) as deaf:
        tx.send(err)
        got = _recv_until(rx, lambda m: m.is_error_frame)
        assert got is not None, "error frame not received on a bus with error frames enabled"
        assert got.arbitration_id & 0x1FFFFFFF == 0x40
        assert got.channel == CHANNEL

        # A marker frame after the error frame: once `deaf` has it, the error frame (queued
        # before it) would have arrived too if it were delivered at all.
        tx.send(can.Message(arbitration_id=0x7FF, data=b"\x01", is_extended_id=False))
        seen = []
        marker = _recv_until(deaf, lambda m: seen.append(m) or m.arbitration_id == 0x7FF)
        assert marker is not None, "marker frame not received"
        assert not any(m.is_error_frame for m in seen)
