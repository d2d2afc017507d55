"""An SDO server (CiA 301 §7.2.4): expedited and segmented upload and download, pure.

:meth:`SdoServer.handle` takes one request payload (COB-ID 0x600 + node) and returns the
response payload (0x580 + node); the objects themselves are behind two callables, so the
server knows the protocol and nothing of the drive. Block transfers are refused (abort
0x05040001); a request of another length than 8 is ignored (CiA 301: SDOs are 8 bytes).
"""

from __future__ import annotations

import struct
from typing import Callable

from drivers.cia402.objects import SdoAbort

#: Reads object (index, sub) → its bytes, or raises :class:`SdoAbortError`.
Reader = Callable[[int, int], bytes]
#: Writes bytes to object (index, sub), or raises :class:`SdoAbortError`.
Writer = Callable[[int, int, bytes], None]

_HEADER = struct.Struct("<BHB")
_ABORT = struct.Struct("<BHBI")


class SdoAbortError(Exception):
    """A request the server refuses, with its abort code (:class:`~drivers.cia402.objects.SdoAbort`)."""

    def __init__(self, code: int) -> None:
        self.code = code
        super().__init__(f"SDO abort 0x{code:08X}")


def abort_frame(index: int, subindex: int, code: int) -> bytes:
    """An abort transfer payload."""
    return _ABORT.pack(0x80, index, subindex, code)


class SdoServer:
    """One node's SDO server.

    Parameters
    ----------
    read, write
        Access to the object dictionary (each raises :class:`SdoAbortError` to refuse).
    """

    def __init__(self, read: Reader, write: Writer) -> None:
        self._read = read
        self._write = write
        self._upload: bytes | None = None  # a segmented upload's remaining bytes
        self._download: bytearray | None = None  # a segmented download's bytes so far
        self._size = 0  # the size a segmented download announced
        self._where = (0, 0)  # its object
        self._toggle = 0
        #: Requests refused, by abort code.
        self.aborts: dict[int, int] = {}

    def _abort(self, index: int, subindex: int, code: int) -> bytes:
        self._upload = self._download = None
        self.aborts[code] = self.aborts.get(code, 0) + 1
        return abort_frame(index, subindex, code)

    def handle(self, request: bytes | bytearray) -> bytes | None:
        """The response to one request payload; None: no response (a malformed request, or
        the client's own abort)."""
        if len(request) != 8:
            return None
        command = request[0]
        ccs = command >> 5
        index, subindex = self._where
        try:
            if ccs == 1:  # initiate download
                _, index, subindex = _HEADER.unpack_from(request)
                self._where = (index, subindex)
                return self._initiate_download(command, index, subindex, bytes(request[4:]))
            if ccs == 0:  # download segment
                return self._download_segment(command, request)
            if ccs == 2:  # initiate upload
                _, index, subindex = _HEADER.unpack_from(request)
                self._where = (index, subindex)
                return self._initiate_upload(index, subindex)
            if ccs == 3:  # upload segment
                return self._upload_segment(command)
            if ccs == 4:  # abort from the client
                self._upload = self._download = None
                return None
            return self._abort(index, subindex, SdoAbort.COMMAND)
        except SdoAbortError as error:
            return self._abort(index, subindex, error.code)

    def _initiate_download(self, command: int, index: int, subindex: int, data: bytes) -> bytes:
        expedited, size_indicated = command & 0x02, command & 0x01
        self._upload = self._download = None
        if expedited:
            length = 4 - ((command >> 2) & 0x03) if size_indicated else 4
            self._write(index, subindex, data[:length])
            return _HEADER.pack(0x60, index, subindex) + b"\x00" * 4
        self._size = struct.unpack_from("<I", data)[0] if size_indicated else -1
        self._download = bytearray()
        self._toggle = 0
        return _HEADER.pack(0x60, index, subindex) + b"\x00" * 4

    def _download_segment(self, command: int, request: bytes | bytearray) -> bytes:
        index, subindex = self._where
        if self._download is None:
            raise SdoAbortError(SdoAbort.COMMAND)
        toggle = (command >> 4) & 1
        if toggle != self._toggle:
            raise SdoAbortError(SdoAbort.TOGGLE)
        unused = (command >> 1) & 0x07
        self._download += request[1 : 8 - unused]
        response = bytes([0x20 | toggle << 4]) + b"\x00" * 7
        self._toggle ^= 1
        if command & 0x01:  # the last segment
            data, self._download = bytes(self._download), None
            if self._size >= 0 and len(data) != self._size:
                raise SdoAbortError(SdoAbort.LENGTH)
            self._write(index, subindex, data)
        return response

    def _initiate_upload(self, index: int, subindex: int) -> bytes:
        self._upload = self._download = None
        data = self._read(index, subindex)
        if len(data) <= 4:
            command = 0x43 | (4 - len(data)) << 2
            return _HEADER.pack(command, index, subindex) + data.ljust(4, b"\x00")
        self._upload = data
        self._toggle = 0
        return _HEADER.pack(0x41, index, subindex) + struct.pack("<I", len(data))

    def _upload_segment(self, command: int) -> bytes:
        if self._upload is None:
            raise SdoAbortError(SdoAbort.COMMAND)
        toggle = (command >> 4) & 1
        if toggle != self._toggle:
            raise SdoAbortError(SdoAbort.TOGGLE)
        chunk, rest = self._upload[:7], self._upload[7:]
        last = not rest
        self._upload = None if last else rest
        self._toggle ^= 1
        return bytes([toggle << 4 | (7 - len(chunk)) << 1 | int(last)]) + chunk.ljust(7, b"\x00")
