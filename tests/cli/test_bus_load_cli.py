"""``hil bus-load`` as a user meets it: the table, the JSON, and the exit status over the limit."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from hil.cli.bus_load import main
from hil_common import CONFIG_DIR


def test_table_for_scara(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--rig", "scara"]) == 0
    out = capsys.readouterr().out
    assert "| frame | id(s) | DLC | worst-case bits | frames/s | bit/s | share |" in out
    assert "| SYNC | 0x080 | 1 | 65 | 1000 | 65000 | 6.50 % |" in out
    assert "| ENCODER | 0x181, 0x182 | 6 | 115 | 2000 | 230000 | 23.00 % |" in out
    assert "| CURRENT_CMD | 0x201, 0x202 | 4 | 95 | 2000 | 190000 | 19.00 % |" in out
    assert "| STATUS | 0x281, 0x282 | 8 | 135 | 20 | 2700 | 0.27 % |" in out
    assert "| total | | | | 5020 | 487700 | 48.77 % |" in out
    assert out.rstrip().endswith("bus load 48.77 % is within the limit of 50 %")


def test_json_for_cicese(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--rig", "cicese", "--json"]) == 0
    record = json.loads(capsys.readouterr().out)
    assert record["rig"] == "cicese" and record["bitrate_bit_s"] == 1_000_000
    assert record["load"] == pytest.approx(0.1967) and record["bits_per_s"] == pytest.approx(196_700.0)
    assert (record["max_load"], record["within_limit"]) == (0.5, True)
    assert [f["name"] for f in record["frames"]] == [
        "SYNC",
        "ENCODER",
        "CURRENT_CMD",
        "STATUS",
        "DRIVE_CONTROL",
        "VELOCITY",
    ]
    assert record["frames"][1]["frame_ids"] == [0x181, 0x182] and record["frames"][1]["frame_bits"] == 115


def test_over_the_limit_exits_1_and_says_the_limit(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--rig", "scara", "--max-load", "40"]) == 1
    captured = capsys.readouterr()
    assert "| total |" in captured.out
    assert captured.err.strip() == "hil bus-load: bus load 48.77 % exceeds the limit of 40 %"


def test_over_the_limit_with_json_still_prints_the_record(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--rig", "scara", "--max-load", "48.7", "--json"]) == 1
    captured = capsys.readouterr()
    assert json.loads(captured.out)["within_limit"] is False
    assert "exceeds the limit of 48.7 %" in captured.err


def test_slow_bus_from_a_rig_file_exceeds_the_default_limit(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    text = (CONFIG_DIR / "rigs" / "scara.toml").read_text()
    assert "bitrate_bit_s = 1_000_000" in text
    rig = tmp_path / "slow-bus.toml"
    rig.write_text(text.replace("bitrate_bit_s = 1_000_000", "bitrate_bit_s = 500_000"))
    assert main(["--rig", str(rig)]) == 1
    assert "bus load 97.54 % exceeds the limit of 50 %" in capsys.readouterr().err


@pytest.mark.parametrize("limit", ["0", "-5", "150"])
def test_impossible_limit_is_bad_input(limit: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--rig", "scara", "--max-load", limit]) == 2
    assert "--max-load" in capsys.readouterr().err


def test_unknown_rig_is_one_line_with_status_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--rig", "no-such-rig"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("hil bus-load: error: ") and "no-such-rig.toml: no such file" in err
    assert len(err.strip().splitlines()) == 1
