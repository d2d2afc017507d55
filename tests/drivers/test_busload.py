"""Worst-case bus load: the stuffed frame length formula, the DBC reading, and the two rigs."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import cantools
import pytest

from drivers.busload import bus_load, read_dbc_messages, worst_case_frame_bits
from drivers.protocol import DBC_PATH
from drivers.rig import load_rig

# By hand: 34 stuffable overhead bits (SOF 1, id 11, RTR 1, IDE 1, r0 1, DLC 4, CRC 15) plus the
# 8n data bits; at worst one stuff bit after the first 5 and then after every 4; then 13 bits that
# are never stuffed (CRC delimiter 1, ACK 2, EOF 7, interframe space 3).
HAND = {
    0: 34 + 8 + 13,  # 33 // 4 = 8 stuff bits
    1: 42 + 10 + 13,
    2: 50 + 12 + 13,
    3: 58 + 14 + 13,
    4: 66 + 16 + 13,
    5: 74 + 18 + 13,
    6: 82 + 20 + 13,
    7: 90 + 22 + 13,
    8: 98 + 24 + 13,
}


@pytest.mark.parametrize(("dlc", "bits"), HAND.items())
def test_worst_case_frame_bits_by_hand(dlc: int, bits: int) -> None:
    assert worst_case_frame_bits(dlc) == bits


def test_worst_case_frame_bits_table() -> None:
    assert [worst_case_frame_bits(n) for n in range(9)] == [55, 65, 75, 85, 95, 105, 115, 125, 135]


@pytest.mark.parametrize("dlc", [-1, 9, 64])
def test_worst_case_frame_bits_refuses_other_lengths(dlc: int) -> None:
    with pytest.raises(ValueError, match="outside 0..8"):
        worst_case_frame_bits(dlc)


def test_dbc_reading_equals_cantools() -> None:
    ours = read_dbc_messages()
    theirs = cantools.database.load_file(str(DBC_PATH))
    assert isinstance(theirs, cantools.database.can.Database)
    assert [(m.name, m.frame_id, m.dlc, m.sender) for m in ours.values()] == [
        (m.name, m.frame_id, m.length, m.senders[0]) for m in theirs.messages
    ]
    assert {name: m.dlc for name, m in ours.items()} == {
        "SYNC": 1,
        "ENCODER": 6,
        "CURRENT_CMD": 4,
        "STATUS": 8,
        "DRIVE_CONTROL": 2,
        "VELOCITY": 6,
    }


def test_the_runtime_path_does_not_import_cantools() -> None:
    code = (
        "import sys, drivers.busload, hil.cli.bus_load\n"
        "from drivers.busload import bus_load\nfrom drivers.rig import load_rig\n"
        "bus_load(load_rig('scara'))\n"
        "assert 'cantools' not in sys.modules, 'cantools imported at run time'\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr


def test_scara_load() -> None:
    load = bus_load(load_rig("scara"))
    rows = {f.name: (f.frame_ids, f.dlc, f.frame_bits, f.frames_per_s, f.bits_per_s) for f in load.frames}
    assert rows == {
        "SYNC": ((0x080,), 1, 65, 1000.0, 65_000.0),
        "ENCODER": ((0x181, 0x182), 6, 115, 2000.0, 230_000.0),
        "CURRENT_CMD": ((0x201, 0x202), 4, 95, 2000.0, 190_000.0),
        "STATUS": ((0x281, 0x282), 8, 135, 20.0, 2_700.0),
        "DRIVE_CONTROL": ((0x301, 0x302), 2, 75, 0.0, 0.0),
        "VELOCITY": ((0x381, 0x382), 6, 115, 0.0, 0.0),  # the rig differentiates positions
    }
    assert load.bits_per_s == pytest.approx(487_700.0)
    assert load.load == pytest.approx(0.4877)  # ≈ 48.8 % of 1 Mbit/s: just inside half the bus
    assert sum(f.load for f in load.frames) == pytest.approx(load.load)


def test_cicese_load() -> None:
    load = bus_load(load_rig("cicese"))
    assert [f.frames_per_s for f in load.frames] == [400.0, 800.0, 800.0, 20.0, 0.0, 0.0]
    assert load.bits_per_s == pytest.approx(196_700.0)  # 485 bit per 2.5 ms cycle + 2 700 bit/s STATUS
    assert load.load == pytest.approx(0.1967)


def test_drives_that_report_velocity_add_a_frame_each_per_cycle() -> None:
    scara = load_rig("scara")
    reporting = dataclasses.replace(scara, velocity_source="drive")
    assert bus_load(reporting).bits_per_s == pytest.approx(487_700.0 + 2 * 115 * 1000)  # 71.8 %: validation only


def test_load_scales_with_bitrate_and_status_period() -> None:
    scara = load_rig("scara")
    half_rate = dataclasses.replace(scara, bus=dataclasses.replace(scara.bus, bitrate_bit_s=500_000))
    assert bus_load(half_rate).load == pytest.approx(2 * 0.4877)
    fast_status = dataclasses.replace(scara, status_period_s=0.01)
    assert bus_load(fast_status).bits_per_s == pytest.approx(485_000.0 + 2 * 135 * 100)


def _dbc(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "table.dbc"
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ('VERSION ""\n', "no BO_ message lines"),
        ("BO_ 128 SYNC: 9 CONTROLLER\n", "DLC 9"),
        ("BO_ 128 SYNC: 1 CONTROLLER\nBO_ 128 SYNC: 1 CONTROLLER\n", "declared twice"),
    ],
    ids=["empty", "dlc-9", "twice"],
)
def test_malformed_dbc_is_refused(tmp_path: Path, text: str, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        read_dbc_messages(_dbc(tmp_path, text))


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("BO_ 128 HEARTBEAT: 1 DRIVE\n", "no function code"),
        ("BO_ 386 ENCODER: 6 DRIVE\n", "expected 0x181"),
    ],
    ids=["unknown-name", "wrong-id"],
)
def test_dbc_that_disagrees_with_the_protocol_is_refused(tmp_path: Path, text: str, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        bus_load(load_rig("scara"), _dbc(tmp_path, text))


def test_dlc_is_read_from_the_dbc(tmp_path: Path) -> None:
    # Widen ENCODER to 8 bytes in a copy: the load follows the file, not a constant.
    text = DBC_PATH.read_text().replace("BO_ 385 ENCODER: 6 DRIVE", "BO_ 385 ENCODER: 8 DRIVE")
    load = bus_load(load_rig("scara"), _dbc(tmp_path, text))
    assert load.bits_per_s == pytest.approx(487_700.0 + 2000 * (135 - 115))
