"""Opening the drive bus: any python-can interface, named as ``INTERFACE:CHANNEL``.

The controller and the emulator each get a ``can.BusABC`` from here and nothing else about
the hardware: ``socketcan:vcan0`` on a bench, ``socketcan:can0`` or ``pcan:PCAN_USBBUS1`` on the
real arm, ``virtual:NAME`` for two nodes in one process.
"""

from __future__ import annotations

import os
import socket
from typing import Any, Sequence

import can

#: What to run on a Linux host that has no vcan0 yet.
CREATE_VCAN0 = "modprobe vcan; ip link add dev vcan0 type vcan; ip link set up vcan0"


class BusOpenError(RuntimeError):
    """The named interface or channel cannot be opened; the message says which and what to do."""


def parse_can_spec(spec: str) -> tuple[str, str]:
    """Split ``INTERFACE:CHANNEL`` (e.g. ``socketcan:vcan0``).

    Raises
    ------
    ValueError
        When either part is missing, or python-can has no such interface.
    """
    interface, sep, channel = spec.partition(":")
    if not sep or not interface or not channel:
        raise ValueError(f"--can expects INTERFACE:CHANNEL such as socketcan:vcan0 or virtual:bench; got {spec!r}")
    if interface not in can.VALID_INTERFACES:
        raise ValueError(
            f"unknown CAN interface {interface!r} in {spec!r}; python-can has {', '.join(sorted(can.VALID_INTERFACES))}"
        )
    return interface, channel


def socketcan_available(channel: str) -> bool:
    """Whether this host has a network interface ``channel`` and a kernel with CAN sockets."""
    if not hasattr(socket, "AF_CAN") or not os.path.exists(f"/sys/class/net/{channel}"):
        return False
    try:
        with socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW):
            return True
    except OSError:
        return False


def open_bus(
    interface: str,
    channel: str,
    bitrate_bit_s: int | None = None,
    filters: Sequence[dict[str, Any]] | None = None,
    error_frames: bool = True,
) -> can.BusABC:
    """Open a python-can bus.

    Parameters
    ----------
    interface, channel
        python-can interface name and channel.
    bitrate_bit_s
        Bit rate for interfaces that set it (socketcan takes it from ``ip link``).
    filters
        Receive filters (python-can ``can_filters``).
    error_frames
        Socketcan: also receive error frames, so that bus errors are counted.

    Raises
    ------
    BusOpenError
        One line naming the interface and channel; for a missing socketcan channel, the
        commands that create vcan0.
    """
    kwargs: dict[str, Any] = {"can_filters": list(filters) if filters else None}
    if interface == "socketcan":
        if not socketcan_available(channel):
            raise BusOpenError(
                f"CAN channel socketcan:{channel} does not exist on this host (or its kernel has no CAN "
                f"support); for a virtual bus run: {CREATE_VCAN0}"
            )
    elif bitrate_bit_s is not None and interface not in ("virtual",):
        kwargs["bitrate"] = bitrate_bit_s
    try:
        bus = can.Bus(interface=interface, channel=channel, **kwargs)
    except can.CanInterfaceNotImplementedError as error:
        raise BusOpenError(f"CAN interface {interface!r} is not available: {error}") from None
    except (can.CanError, OSError, ValueError) as error:
        raise BusOpenError(f"cannot open CAN channel {interface}:{channel}: {error}") from None
    if interface == "socketcan" and error_frames:
        _receive_error_frames(bus)
    return bus


def _receive_error_frames(bus: can.BusABC) -> None:
    """Ask the kernel for every class of error frame (CAN_RAW_ERR_FILTER = all bits)."""
    sock = getattr(bus, "socket", None)
    if sock is not None:
        sol_can_raw = getattr(socket, "SOL_CAN_RAW", 101)
        can_raw_err_filter = getattr(socket, "CAN_RAW_ERR_FILTER", 2)
        sock.setsockopt(sol_can_raw, can_raw_err_filter, 0x1FFFFFFF)
