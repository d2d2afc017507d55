"""``hil simulate`` and the ``hil`` dispatcher as a user meets them."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from hil.cli import main
from hil.run.metrics import RESULT_KEYS
from hil_common import CONFIG_DIR


def test_json_has_the_stable_keys(capsys):
    assert main(["simulate", "--robot", "scara", "--controller", "pd", "--duration", "1", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert list(result)[: len(RESULT_KEYS)] == list(RESULT_KEYS)
    assert result["robot"] == "scara" and result["controller"] == "pd" and result["period_s"] == 0.001
    assert result["coulomb_friction_nm"] == [0.0, 0.0]


def test_joint_space_json_reports_joint_keys_and_coulomb_values(capsys):
    assert main(["simulate", "--robot", "cicese", "--controller", "pd-ff", "--duration", "6", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["max_error_m"] is None and len(result["rms_joint_error_ss_deg"]) == 2
    assert result["coulomb_friction_nm"] == [1.0, 0.3] and result["period_s"] == 0.0025


def test_compare_prints_every_controller_with_paper_figures(capsys):
    assert main(["simulate", "--robot", "cicese", "--compare", "--duration", "6"]) == 0
    out = capsys.readouterr().out
    assert "pd-ff" in out and "sfc-ff" in out and "17.175" in out and "15.218" in out


def test_plot_writes_a_png(tmp_path, capsys):
    target = tmp_path / "run.png"
    assert main(["simulate", "--robot", "scara", "--controller", "pd", "--duration", "0.5", "--plot", str(target)]) == 0
    assert target.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _robot_copy(tmp_path, old: str, new: str):
    text = (CONFIG_DIR / "robots" / "scara.toml").read_text()
    assert old in text
    text = text.replace(old, new).replace(
        '"../trajectories/bertol-wave.toml"', f'"{CONFIG_DIR / "trajectories" / "bertol-wave.toml"}"'
    )
    path = tmp_path / "robot.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    "old, new, key",
    [
        ("m1_kg = 11.40", "m1_kg = -11.40", "parameters.m1_kg"),
        ("m1_kg = 11.40", 'm1_kg = "heavy"', "parameters.m1_kg"),
        ("control_period_s = 0.001", "control_period_s = 0.0", "defaults.control_period_s"),
        ("kr = 100.0", "kr = 100.0\ngear = 3", "parameters.gear"),
    ],
)
def test_bad_robot_file_is_one_line_exit_2_naming_file_and_key(tmp_path, capsys, old, new, key):
    path = _robot_copy(tmp_path, old, new)
    assert main(["simulate", "--robot", str(path), "--controller", "pd"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and str(path) in err and key in err and "Traceback" not in err


def test_pairing_refusal_exits_2(capsys):
    assert main(["simulate", "--robot", "cicese", "--controller", "pd-mbt"]) == 2
    assert "hil simulate: error:" in capsys.readouterr().err


def test_unknown_command_exits_2(capsys):
    assert main(["no-such-command"]) == 2


def test_console_script_runs_as_a_process():
    done = subprocess.run(
        [sys.executable, "-m", "hil", "simulate", "--controller", "pd", "--duration", "0.2", "--json"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["controller"] == "pd"


def test_run_shorter_than_the_steady_state_gives_null_not_nan(capsys):
    assert main(["simulate", "--robot", "cicese", "--controller", "pd-ff", "--duration", "0.5", "--json"]) == 0

    def refuse(constant):
        raise AssertionError(f"invalid JSON constant {constant}")

    result = json.loads(capsys.readouterr().out, parse_constant=refuse)
    assert result["rms_joint_error_ss_deg"] is None and len(result["rms_joint_error_deg"]) == 2


def test_no_command_prints_usage_to_stderr_and_exits_2(capsys):
    assert main([]) == 2
    assert "usage: hil COMMAND" in capsys.readouterr().err


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--period", "0"], "--period"),
        (["--substeps", "0"], "--substeps"),
        (["--duration", "0.0001"], "shorter than one control period"),
        (["--start", "hanging", "--controller", "pd-mbt"], "singularity"),
        (["--start", "1,2,3"], "Q1,Q2"),
        (["--trajectory", "kelly-joint", "--controller", "pd"], "joint space"),
    ],
)
def test_unusable_arguments_exit_2_with_one_line(capsys, extra, message):
    assert main(["simulate", "--robot", "scara", *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err


def test_fuzzy_map_stability_precondition_is_reported(capsys):
    assert main(["simulate", "--controller", "pd-fm-lowcost", "--duration", "0.2"]) == 0
    out = capsys.readouterr().out
    assert "max ||Psi1|| = 3.03" in out and "FAILS" in out and "max ||Psi2|| = 0.329" in out
    assert main(["simulate", "--controller", "pd-fm-lowcost", "--duration", "0.2", "--json"]) == 0
    psi = json.loads(capsys.readouterr().out)["map_psi_max"]
    assert psi["JT"] > 1.0 > psi["BJinv"]
