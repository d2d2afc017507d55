"""``hil report`` as a user meets it: the tables of a real run with the controller's figures
alongside, --json, --out, --compare; a cut file is a partial report (exit 0), a figure that
differs exit 1, a file that is not a recording one line and exit 2, never a traceback."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from hil.cli.report import main
from hil.loop.session import plan_run, resolve_rig, run_in_process
from hil.recording.synthetic import write_run
from hil.recording.writer import RecordingWriter


@pytest.fixture(scope="module")
def scara_run() -> tuple[Any, dict[str, Any], Any]:
    plan = plan_run(resolve_rig("scara"), duration_s=1.0)
    result, outcome, _ = run_in_process(plan)
    return plan, json.loads(json.dumps(result)), outcome


@pytest.fixture
def recording(tmp_path: Path, scara_run: tuple[Any, dict[str, Any], Any]) -> Path:
    plan, result, outcome = scara_run
    path = tmp_path / "scara.mcap"
    with RecordingWriter(path) as writer:
        write_run(writer, plan, result, outcome, hold_cycles=50)
    return path


def test_the_tables_show_our_figures_and_the_controllers_side_by_side(recording, scara_run, capsys):
    _, result, _ = scara_run
    assert main([str(recording)]) == 0
    captured = capsys.readouterr()
    assert captured.err == ""
    out = captured.out
    assert "paper 000 (operational space)" in out and "controller's result" in out
    assert out.count(f"{result['max_error_m']:.4e}") == 2 and out.count(f"{result['rms_error_m']:.4e}") == 2
    assert "= controller (" in out and "DIFFERS" not in out
    assert "loop timing" in out and "cycle continuity" in out


def test_json_has_the_same_figures_as_the_result(recording, scara_run, capsys):
    _, result, _ = scara_run
    assert main([str(recording), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    run = data["runs"][0]
    for key in ("max_error_m", "rms_error_m", "var_error_m2", "deadline_misses", "cycles"):
        assert run["result"][key] == pytest.approx(result[key], rel=1e-12, abs=0)
    assert run["complete"] and data["mismatches"] == 0 and data["partial"] is False


def test_out_writes_plots_and_the_report_files(recording, tmp_path, capsys):
    out = tmp_path / "rep"
    assert main([str(recording), "--out", str(out)]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == ["report.json", "report.txt", "scara-run1-timing.png", "scara-run1.png"]
    assert f"figure: {out / 'scara-run1.png'}" in capsys.readouterr().out


def test_compare_puts_every_run_in_one_table(recording, tmp_path, capsys):
    other = tmp_path / "other.mcap"
    other.write_bytes(recording.read_bytes())
    assert main(["--compare", str(recording), str(other), "--out", str(tmp_path / "cmp")]) == 0
    out = capsys.readouterr().out
    table = out.split("paper 000")[1].split("\n\n")[0]
    assert "scara.mcap run 1" in table and "other.mcap run 1" in table
    assert (tmp_path / "cmp" / "compare-operational.png").exists()


def test_a_cut_recording_is_a_partial_report(recording, tmp_path, capsys):
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(recording.read_bytes()[: recording.stat().st_size * 2 // 3])
    assert main([str(cut)]) == 0
    out = capsys.readouterr().out
    assert "NOT closed properly (partial)" in out and "missing: " in out and "no controller result" in out


def test_a_figure_that_differs_is_exit_1_with_a_line_saying_which(tmp_path, scara_run, capsys):
    plan, result, outcome = scara_run
    wrong = dict(result, rms_error_m=result["rms_error_m"] * 1.001)
    path = tmp_path / "wrong.mcap"
    with RecordingWriter(path) as writer:
        write_run(writer, plan, wrong, outcome)
    assert main([str(path)]) == 1
    captured = capsys.readouterr()
    assert "DIFFERS: rms_error_m" in captured.out
    assert (
        captured.err.strip()
        == "hil report: wrong.mcap run 1: figures differ from the controller's own result: rms_error_m"
    )


@pytest.mark.parametrize(
    ("content", "named"),
    [(b"", "empty file"), (b"%PDF-1.4\n" + b"x" * 64, "not an MCAP file"), (None, "no such file")],
)
def test_a_file_that_is_not_a_recording_is_one_line_and_exit_2(tmp_path, capsys, content, named):
    path = tmp_path / "bad.mcap"
    if content is not None:
        path.write_bytes(content)
    assert main([str(path)]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.splitlines()
    assert (
        len(lines) == 1 and lines[0].startswith(f"hil report: error: {path}: {named}") and "Traceback" not in lines[0]
    )


def test_no_file_is_a_usage_error(capsys):
    assert main([]) == 2
    assert capsys.readouterr().err.startswith("hil report: error: give a recording")


def test_the_hil_command_runs_it(recording):
    done = subprocess.run(
        [sys.executable, "-m", "hil", "report", str(recording), "--json"], capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["runs"][0]["complete"] is True
