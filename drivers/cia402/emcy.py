"""EMCY frames (CiA 301 §7.2.7): error codes named from the CiA 301 / CiA 402 tables, error
register bits, and a pure codec.

An EMCY (COB-ID 0x80 + node, 8 bytes) carries the error code (UNSIGNED16, 0x603F's value), the
error register (0x1001) and five manufacturer-specific bytes. Error code 0x0000 is "error reset
or no error": the drive's errors are gone.
"""

from __future__ import annotations

import struct
from enum import IntEnum, IntFlag
from typing import NamedTuple

from drivers.cia402.codec import FrameError

#: EMCY length [bytes].
EMCY_DLC = 8

#: Error codes (CiA 301 Table 21, CiA 402 Table 5): exact codes first; :func:`error_name`
#: falls back to the code's group (0xXY00, then 0xX000).
ERROR_CODES: dict[int, str] = {
    0x0000: "error reset or no error",
    0x1000: "generic error",
    0x2000: "current",
    0x2100: "current, device input side",
    0x2200: "current inside the device",
    0x2300: "current, device output side",
    0x2310: "continuous over current",
    0x2320: "short circuit / earth leakage",
    0x3000: "voltage",
    0x3100: "mains voltage",
    0x3200: "voltage inside the device",
    0x3210: "DC link over-voltage",
    0x3220: "DC link under-voltage",
    0x3300: "output voltage",
    0x4000: "temperature",
    0x4100: "ambient temperature",
    0x4200: "device temperature",
    0x4210: "excess temperature, device",
    0x4300: "drive temperature",
    0x4310: "excess temperature, drive",
    0x5000: "device hardware",
    0x5400: "power section",
    0x5500: "data storage",
    0x6000: "device software",
    0x6100: "internal software",
    0x6200: "user software",
    0x6300: "data set",
    0x7000: "additional modules",
    0x7100: "power",
    0x7300: "sensor",
    0x7305: "incremental sensor 1 fault",
    0x7500: "communication",
    0x8000: "monitoring",
    0x8100: "communication",
    0x8110: "CAN overrun (objects lost)",
    0x8120: "CAN in error passive mode",
    0x8130: "life guard error or heartbeat error",
    0x8140: "recovered from bus off",
    0x8150: "CAN-ID collision",
    0x8200: "protocol error",
    0x8210: "PDO not processed due to length error",
    0x8220: "PDO length exceeded",
    0x8230: "DAM MPDO not processed, destination object not available",
    0x8240: "unexpected SYNC data length",
    0x8250: "RPDO timeout",
    0x8300: "torque control",
    0x8311: "excess torque",
    0x8400: "velocity speed controller",
    0x8500: "position controller",
    0x8611: "following error",
    0x9000: "external error",
    0xF000: "additional functions",
    0xFF00: "device specific",
}


class EmcyCode(IntEnum):
    """The codes the emulated drive sends."""

    NO_ERROR = 0x0000
    DEVICE_HARDWARE = 0x5000
    HEARTBEAT = 0x8130
    PDO_LENGTH = 0x8210
    SYNC_LENGTH = 0x8240


class ErrorRegister(IntFlag):
    """0x1001 (CiA 301 Table 48)."""

    GENERIC = 1 << 0
    CURRENT = 1 << 1
    VOLTAGE = 1 << 2
    TEMPERATURE = 1 << 3
    COMMUNICATION = 1 << 4
    PROFILE = 1 << 5
    MANUFACTURER = 1 << 7


#: The error register bits each group of codes sets (besides GENERIC).
REGISTER_OF_GROUP: dict[int, ErrorRegister] = {
    0x2: ErrorRegister.CURRENT,
    0x3: ErrorRegister.VOLTAGE,
    0x4: ErrorRegister.TEMPERATURE,
    0x8: ErrorRegister.COMMUNICATION,
}


def error_name(code: int) -> str:
    """The error code's name (its group's, where the exact code is not in the tables)."""
    for key in (code, code & 0xFFF0, code & 0xFF00, code & 0xF000):
        if key in ERROR_CODES:
            return ERROR_CODES[key] if key == code else f"{ERROR_CODES[key]} (0x{code:04X})"
    return f"unknown error 0x{code:04X}"


def register_bits(register: int) -> list[str]:
    """The names of the error register's bits set, lower case."""
    return [flag.name.lower() for flag in ErrorRegister if flag.name and register & flag]


def register_for(code: int) -> int:
    """The error register a drive reports with error ``code`` (0 for no error)."""
    if code == 0:
        return 0
    return int(ErrorRegister.GENERIC | REGISTER_OF_GROUP.get(code >> 12, ErrorRegister(0)))


class Emcy(NamedTuple):
    """One EMCY frame, decoded (a named tuple: decoding stays well under 2 µs)."""

    code: int
    register: int
    manufacturer: bytes

    @property
    def is_reset(self) -> bool:
        """Error code 0: the drive's errors were reset."""
        return self.code == 0

    def describe(self) -> str:
        """``EMCY 0x8130 life guard error or heartbeat error, error register generic, communication``."""
        bits = register_bits(self.register)
        text = f"EMCY 0x{self.code:04X} {error_name(self.code)}"
        return f"{text}, error register {', '.join(bits)}" if bits else text


_EMCY = struct.Struct("<HB5s")


def encode_emcy(code: int, register: int, manufacturer: bytes = b"\x00" * 5) -> bytes:
    """An EMCY payload (8 bytes)."""
    return _EMCY.pack(code, register, manufacturer)


def decode_emcy(data: bytes | bytearray) -> Emcy:
    """Decode an EMCY payload.

    Raises
    ------
    FrameError
        ``dlc`` unless 8 bytes.
    """
    if len(data) != EMCY_DLC:
        raise FrameError("dlc", f"EMCY of {len(data)} bytes, expected {EMCY_DLC}")
    return Emcy._make(_EMCY.unpack(data))
