"""Expedited SDO requests and their responses, pure: what :class:`drivers.cia402.bus.Cia402Bus`
sends on the raw bus after configuration, to walk the power state machine (enable, disable,
fault reset) without canopen's Notifier thread. Values of at most 4 bytes only (expedited).
"""

from __future__ import annotations

import struct

from drivers.cia402.codec import FrameError

_HEADER = struct.Struct("<BHB")


class SdoAborted(Exception):
    """The server aborted the transfer (``code``: the CiA 301 abort code)."""

    def __init__(self, code: int) -> None:
        self.code = code
        super().__init__(f"SDO abort 0x{code:08X}")


def upload_request(index: int, subindex: int) -> bytes:
    """Initiate upload (read) of (index, sub)."""
    return _HEADER.pack(0x40, index, subindex) + b"\x00" * 4


def download_request(index: int, subindex: int, data: bytes) -> bytes:
    """Expedited download (write) of 1..4 bytes to (index, sub), size indicated."""
    if not 1 <= len(data) <= 4:
        raise ValueError(f"an expedited download carries 1..4 bytes, got {len(data)}")
    return _HEADER.pack(0x23 | (4 - len(data)) << 2, index, subindex) + data.ljust(4, b"\x00")


def parse_response(data: bytes | bytearray, index: int, subindex: int) -> bytes:
    """The data of a response to a request for (index, sub): the uploaded bytes, or b"" for a
    download's confirmation.

    Raises
    ------
    SdoAborted
        An abort transfer for that object.
    FrameError
        ``dlc`` unless 8 bytes; ``value`` for another object's response, a segmented upload or
        an unknown command.
    """
    if len(data) != 8:
        raise FrameError("dlc", f"SDO response of {len(data)} bytes, expected 8")
    command, got_index, got_sub = _HEADER.unpack_from(data)
    if (got_index, got_sub) != (index, subindex):
        raise FrameError(
            "value", f"SDO response for 0x{got_index:04X}:{got_sub:02X}, asked 0x{index:04X}:{subindex:02X}"
        )
    if command == 0x80:
        raise SdoAborted(struct.unpack_from("<I", data, 4)[0])
    if command == 0x60:
        return b""
    if command & 0xE3 == 0x43:  # expedited upload, size indicated
        return bytes(data[4 : 8 - ((command >> 2) & 0x03)])
    if command == 0x42:  # expedited, size not indicated
        return bytes(data[4:8])
    raise FrameError("value", f"SDO response command 0x{command:02X} is no expedited answer")
