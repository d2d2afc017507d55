"""The protocol's checksums: catalogue check values and the CRC-8 table against a bitwise reference."""

from __future__ import annotations

import pytest

from drivers.crc import (
    CRC8_INIT,
    CRC8_POLY,
    CRC8_TABLE,
    CRC8_XOR_OUT,
    crc8,
    crc8_register,
    crc16_ccitt,
    id_register,
)

CHECK = b"123456789"  # the input of the catalogue's check values (Greg Cook's CRC catalogue)


def _crc8_bitwise(data: bytes, init: int = CRC8_INIT) -> int:
    """CRC-8/SAE-J1850 one bit at a time: MSB first, polynomial x^8 + x^4 + x^3 + x^2 + 1."""
    register = init
    for byte in data:
        for bit in range(7, -1, -1):
            feedback = ((register >> 7) ^ (byte >> bit)) & 1
            register = (register << 1) & 0xFF
            if feedback:
                register ^= CRC8_POLY
    return register ^ CRC8_XOR_OUT


def _crc16_bitwise(data: bytes) -> int:
    """CRC-16/CCITT-FALSE one bit at a time: polynomial 0x1021, init 0xFFFF, no final xor."""
    register = 0xFFFF
    for byte in data:
        register ^= byte << 8
        for _ in range(8):
            register = ((register << 1) ^ 0x1021) & 0xFFFF if register & 0x8000 else (register << 1) & 0xFFFF
    return register


def test_parameters_are_sae_j1850() -> None:
    assert (CRC8_POLY, CRC8_INIT, CRC8_XOR_OUT) == (0x1D, 0xFF, 0xFF)


def test_crc8_check_value() -> None:
    assert crc8(CHECK) == 0x4B


def test_crc8_of_nothing_is_init_xor_out() -> None:
    assert crc8(b"") == 0x00


def test_crc16_check_value() -> None:
    assert crc16_ccitt(CHECK) == 0x29B1


def test_bitwise_references_give_the_check_values() -> None:
    # The references are independent of the table and of binascii: they must agree with the
    # catalogue on their own before they can judge anything.
    assert _crc8_bitwise(CHECK) == 0x4B
    assert _crc16_bitwise(CHECK) == 0x29B1


def test_table_equals_the_bitwise_register_after_one_byte() -> None:
    assert len(CRC8_TABLE) == 256
    for index in range(256):
        # One byte from a zero register: the entry itself (undo the final xor of the reference).
        assert CRC8_TABLE[index] == _crc8_bitwise(bytes((index,)), init=0) ^ CRC8_XOR_OUT, index


def test_table_spot_values() -> None:
    assert CRC8_TABLE[:4] == (0x00, 0x1D, 0x3A, 0x27)
    assert CRC8_TABLE[0x80] == 0x26
    assert CRC8_TABLE[0xFF] == 0xC4


@pytest.mark.parametrize(
    "data",
    [b"", b"\x00", b"\xff", CHECK, bytes(range(256)), b"\x01\x02" * 37],
    ids=["empty", "zero", "ff", "check", "all-bytes", "pattern"],
)
def test_crc8_equals_bitwise_reference(data: bytes) -> None:
    assert crc8(data) == _crc8_bitwise(data)


@pytest.mark.parametrize("data", [b"", CHECK, bytes(range(256))], ids=["empty", "check", "all-bytes"])
def test_crc16_equals_bitwise_reference(data: bytes) -> None:
    assert crc16_ccitt(data) == _crc16_bitwise(data)


def test_register_chains_across_a_split() -> None:
    # Running the register over the id bytes first, then the payload, equals one pass.
    head, tail = CHECK[:2], CHECK[2:]
    assert crc8_register(tail, crc8_register(head)) ^ CRC8_XOR_OUT == crc8(CHECK)


@pytest.mark.parametrize("can_id", [0x080, 0x181, 0x201, 0x27F, 0x301, 0x7FF])
def test_id_register_covers_the_id_little_endian(can_id: int) -> None:
    assert id_register(can_id) == crc8_register(can_id.to_bytes(2, "little"))
    assert id_register(can_id) ^ CRC8_XOR_OUT == crc8(bytes((can_id & 0xFF, can_id >> 8)))


def test_id_register_pinned() -> None:
    # id 0x201 (CURRENT_CMD of node 1) as bytes 01 02.
    assert id_register(0x201) == 0x37
    assert id_register(0x201) ^ CRC8_XOR_OUT == _crc8_bitwise(b"\x01\x02")
    assert id_register(0x201) != id_register(0x202)
