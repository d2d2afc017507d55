"""The checksums of the drive protocol (``hil_drive.dbc``).

CRC-8/SAE-J1850 (polynomial 0x1D, init 0xFF, final xor 0xFF, not reflected) protects every
frame but SYNC, as in AUTOSAR E2E profile 1. It runs over the frame's 11-bit id (two bytes,
little-endian) and then the payload before the crc byte, so the same bytes sent under another
node's id fail the check. CRC-16/CCITT-FALSE fingerprints a drive's configuration.
"""

from __future__ import annotations

import binascii

CRC8_POLY = 0x1D
CRC8_INIT = 0xFF
CRC8_XOR_OUT = 0xFF


def _crc8_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ CRC8_POLY) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


#: crc register after one byte, indexed by (register xor byte)
CRC8_TABLE = _crc8_table()


def crc8_register(data: bytes | bytearray, register: int = CRC8_INIT) -> int:
    """Run the CRC-8 register over ``data`` (no final xor), starting from ``register``.

    Starting from the register left by the id bytes lets a codec do the id once per node.
    """
    table = CRC8_TABLE
    for byte in data:
        register = table[register ^ byte]
    return register


def crc8(data: bytes | bytearray) -> int:
    """CRC-8/SAE-J1850 of ``data``; the check value of ``b"123456789"`` is 0x4B."""
    return crc8_register(data) ^ CRC8_XOR_OUT


def id_register(can_id: int) -> int:
    """The CRC-8 register after the two id bytes of ``can_id`` (little-endian)."""
    return crc8_register(bytes((can_id & 0xFF, can_id >> 8)))


def crc16_ccitt(data: bytes) -> int:
    """CRC-16/CCITT-FALSE (polynomial 0x1021, init 0xFFFF); check value of ``b"123456789"`` 0x29B1."""
    return binascii.crc_hqx(data, 0xFFFF)
