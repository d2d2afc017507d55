"""``hil fit-maps``: fitting writes a loadable map, ``--check`` reproduces the tables, bad input exits 2."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from hil.cli.fit_maps import main
from hil.fuzzy.maps import load_map
from hil_common import CONFIG_DIR

LOWCOST = CONFIG_DIR / "fuzzy" / "bjinv_lowcost_tables11-14.toml"
TRANSCRIBED = [
    CONFIG_DIR / "fuzzy" / "jt_table6.toml",
    CONFIG_DIR / "fuzzy" / "bjinv_accurate_tables7-10.toml",
    LOWCOST,
]


def test_fit_writes_a_map(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "lowcost.toml"
    assert main(["--preset", "paper-lowcost", "--epochs", "5", "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert "Table 4" in captured.out and "max ||Psi2||" in captured.out and f"wrote {out}" in captured.out
    assert "epoch    5/5" in captured.err  # progress on stderr
    fmap = load_map(out)
    assert fmap.matrix == "BJinv" and fmap.robot == "scara"
    assert [len(inp.mfs) for inp in fmap.elements[(1, 1)].inputs] == [3, 2]
    assert [len(inp.mfs) for inp in fmap.elements[(2, 2)].inputs] == [2, 2]


def test_fit_custom_setup_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "jt.toml"
    argv = ["--matrix", "JT", "--mf", "gbellmf", "--mfs", "2,2", "--order", "1", "--epochs", "2"]
    assert main(argv + ["--train", "polar:11x5", "--out", str(out), "--json", "--quiet"]) == 0
    captured = capsys.readouterr()
    assert captured.err == ""
    report = json.loads(captured.out)["maps"][0]
    assert report["matrix"] == "JT" and report["psi"] == "Psi1" and report["paper"] is None
    assert set(report["elements"]) == {"11", "12", "21", "22"}
    assert report["grid"]["n_points"] == 5003
    loaded = load_map(out)
    assert loaded.elements[(1, 2)].order == 1


def _fit_for_cicese(out: Path, capsys: pytest.CaptureFixture[str]) -> dict[str, Any]:
    argv = ["--robot", "cicese", "--matrix", "JT", "--inputs", "angle", "--mfs", "2", "--epochs", "1"]
    assert main(argv + ["--out", str(out), "--json", "--quiet"]) == 0
    report: dict[str, Any] = json.loads(capsys.readouterr().out)["maps"][0]
    return report


def test_fit_records_the_robot_and_check_uses_it(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "cicese_jt.toml"
    fitted = _fit_for_cicese(out, capsys)
    assert fitted["robot"] == "cicese" and load_map(out).robot == "cicese"
    assert main(["--check", str(out), "--json"]) == 0  # no --robot: the file's robot
    checked = json.loads(capsys.readouterr().out)["maps"][0]
    assert checked["robot"] == "cicese"
    for e, entry in checked["elements"].items():
        assert entry["rms"] == pytest.approx(fitted["elements"][e]["rms"], rel=1e-12)
    # the same map relabelled for the SCARA is compared with the SCARA's Jᵀ instead
    relabelled = tmp_path / "relabelled.toml"
    relabelled.write_text(out.read_text().replace('robot = "cicese"', 'robot = "scara"'), encoding="utf-8")
    assert main(["--check", str(relabelled), "--json"]) == 0
    other = json.loads(capsys.readouterr().out)["maps"][0]
    assert other["robot"] == "scara"
    # Jᵀ's first row, (-y, x), is that of any two-link arm; its second row holds l2 (0.45 vs 0.25 m)
    assert other["elements"]["11"]["rms"] == pytest.approx(checked["elements"]["11"]["rms"], rel=1e-12)
    for e in ("21", "22"):
        assert other["elements"][e]["rms"] > 1.5 * checked["elements"][e]["rms"], (e, other["elements"][e])
    # a matching --robot is accepted
    assert main(["--check", str(out), "--robot", "cicese", "--quiet"]) == 0


def test_check_refuses_another_robot(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "cicese_jt.toml"
    _fit_for_cicese(out, capsys)
    assert main(["--check", str(out), "--robot", "scara"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("hil fit-maps: error:"), err
    assert "made for robot 'cicese', not 'scara'" in err


def test_check_names_an_unknown_robot(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "unknown_robot.toml"
    path.write_text(LOWCOST.read_text().replace('robot = "scara"', 'robot = "puma560"'), encoding="utf-8")
    assert main(["--check", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{path}: robot: cannot load robot 'puma560'" in err, err


def test_check_reproduces_the_tables(capsys: pytest.CaptureFixture[str]) -> None:
    missing = [p.name for p in TRANSCRIBED if not p.exists()]
    if missing:
        pytest.skip(f"transcribed paper maps not written yet: {', '.join(missing)}")
    assert main(["--check", *map(str, TRANSCRIBED), "--json"]) == 0
    reports = {Path(r["file"]).name: r for r in json.loads(capsys.readouterr().out)["maps"]}
    lowcost = reports[LOWCOST.name]
    assert lowcost["paper"]["table"] == "Table 4"
    for entry in lowcost["elements"].values():
        assert entry["ratio_to_paper"] == pytest.approx(1.0, abs=0.003)
    assert reports["jt_table6.toml"]["psi_max"] > 1.0  # SEED_NOTES 000-10


def test_check_prints_a_table(capsys: pytest.CaptureFixture[str]) -> None:
    if not LOWCOST.exists():
        pytest.skip(f"{LOWCOST.name} not written yet")
    assert main(["--check", str(LOWCOST)]) == 0
    out = capsys.readouterr().out
    assert "0.5633" in out and "0.563" in out and "Table 4" in out


@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (["--mfs", "3"], "--matrix"),
        (["--preset", "paper-lowcost", "--mfs", "3,x"], "integers"),
        (["--preset", "paper-lowcost", "--mfs", "3,2,2"], "count"),
        (["--preset", "paper-jt", "--mfs", "3/3"], "four"),
        (["--preset", "nope"], "invalid choice"),
        (["--bogus"], "unrecognized"),
        (["--preset", "paper-jt", "--epochs", "-1"], "--epochs"),
        (["--preset", "paper-jt", "--train", "polar:3"], "--train"),
        (["--preset", "paper-jt", "--radius-max", "0.6"], "out of reach"),
        (["--preset", "paper-jt", "--angle-min", "1", "--angle-max", "0.5"], "--angle-min"),
        (["--check", "/nonexistent/map.toml"], "no such file"),
        (["--check", str(LOWCOST), "--preset", "paper-jt"], "--check"),
    ],
)
def test_bad_input_exits_2_with_one_line(argv: list[str], fragment: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(argv + ["--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("hil fit-maps: error:"), err
    assert fragment in err


def test_invalid_map_file_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('matrix = "JT"\nsource = "x"\n[elements.11]\ninputs = ["angle"]\n', encoding="utf-8")
    assert main(["--check", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "bad.toml" in err


def test_progress_rewrites_one_line_on_a_terminal() -> None:
    import io

    from hil.cli.fit_maps import _Progress
    from hil.fitting.quality import PAPER_ERRORS

    class Terminal(io.StringIO):
        def isatty(self) -> bool:
            return True

    stream = Terminal()
    progress = _Progress(stream, "BJinv", dict(PAPER_ERRORS["paper-lowcost"].specs), epochs=3)
    for element in ("11", "12"):
        for epoch in range(4):
            progress(element, epoch, 1.0 / (epoch + 1), 0.01)
    progress("21", 0, 1.0, 0.01)  # stopped early: the next element or done() ends the line
    progress.done()
    lines = stream.getvalue().split("\n")
    assert len(lines) == 4 and lines[-1] == ""
    assert lines[0].count("\r") == 4 and "BJinv11 3x2 trimf epoch    3/3" in lines[0]
    assert "BJinv21" in lines[2]
