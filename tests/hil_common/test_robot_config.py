"""Robot files of configs/robots/: the papers' values load, and bad files fail naming file and key."""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest

from hil_common import CONFIG_DIR
from hil_common.config import ConfigError
from hil_common.models.cicese import CiceseParams
from hil_common.models.scara import ScaraParams
from hil_common.robots import Robot, load_robot

ROBOT_NAMES = ("scara", "cicese")


def test_scara_has_paper000_table1_values() -> None:
    robot = load_robot("scara")
    p = robot.params
    assert isinstance(p, ScaraParams)
    assert (p.l1_m, p.l2_m, p.lc1_m, p.lc2_m) == (0.25, 0.25, 0.118, 0.116)
    assert (p.m1_kg, p.m2_kg, p.m3_kg, p.m4_kg) == (11.40, 19.40, 2.00, 1.50)
    assert (p.i1_kgm2, p.i2_kgm2, p.i3_kgm2, p.i4_kgm2) == (0.23, 0.16, 0.10, 0.10)
    assert (p.j1_kgm2, p.j2_kgm2, p.kr) == (5.0e-5, 5.0e-5, 100.0)
    assert (p.mu1_nms_per_rad, p.mu2_nms_per_rad) == (11.50, 6.00)
    assert p.coulomb_friction_nm == (0.0, 0.0)  # Eq. (7): viscous only
    assert robot.torque_limit_nm == (333.0, 157.0)
    assert robot.control_period_s == 0.001
    assert robot.elbow == "right" and robot.arm.elbow_sign == -1
    assert robot.arm.gravity((0.4, -1.0)) == (0.0, 0.0)
    assert robot.trajectory.resolve() == (CONFIG_DIR / "trajectories" / "bertol-wave.toml").resolve()
    assert (robot.start, robot.duration_s) == ("on-trajectory", 20.0)


def test_cicese_has_paper001_sec51_values() -> None:
    robot = load_robot("cicese")
    p = robot.params
    assert isinstance(p, CiceseParams)
    assert (p.l1_m, p.l2_m, p.lc1_m, p.lc2_m) == (0.450, 0.450, 0.091, 0.091)
    assert (p.m1_kg, p.m2_kg, p.i1_kgm2, p.i2_kgm2) == (23.902, 3.880, 1.266, 0.093)
    assert (p.fv1_nms_per_rad, p.fv2_nms_per_rad, p.g_m_s2) == (2.288, 0.175, 9.81)
    assert (p.fc1_nm, p.fc2_nm) == (1.0, 0.3)  # SEED_NOTES 001-2 defaults
    assert robot.torque_limit_nm == (150.0, 15.0)
    assert robot.control_period_s == 0.0025
    assert robot.arm.coefficients.base_angle_rad == -math.pi / 2
    assert robot.trajectory.resolve() == (CONFIG_DIR / "trajectories" / "kelly-joint.toml").resolve()
    assert (robot.start, robot.duration_s) == ("hanging", 10.0)


@pytest.mark.parametrize("name", ROBOT_NAMES)
def test_name_and_path_load_the_same_robot(name: str) -> None:
    by_name = load_robot(name)
    by_path = load_robot(CONFIG_DIR / "robots" / f"{name}.toml")
    assert by_name.name == name and by_name.model == name
    assert by_name.params == by_path.params
    assert by_name.integrator_substeps >= 1


# -- bad files -----------------------------------------------------------------------------------


def write_copy(tmp_path: Path, name: str, edit=None) -> Path:
    """A copy of the real robot file, the trajectory made absolute, then one ``edit(text)``."""
    source = CONFIG_DIR / "robots" / f"{name}.toml"
    trajectory = load_robot(name).trajectory.resolve()
    text = set_line(source.read_text(), "trajectory", f"trajectory = '{trajectory.as_posix()}'")
    if edit is not None:
        text = edit(text)
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return path


def set_line(text: str, key: str, line: str) -> str:
    """Replace the one line assigning ``key`` (every key is unique across a robot file)."""
    new, count = re.subn(rf"^{re.escape(key)}\s*=.*$", lambda _: line, text, count=1, flags=re.M)
    assert count == 1, f"no line for {key}"
    return new


def replace(key: str, value: str):
    return lambda text: set_line(text, key, f"{key} = {value}")


def delete(key: str):
    return lambda text: set_line(text, key, "")


def insert_after(header: str, line: str):
    def edit(text: str) -> str:
        assert header in text
        return text.replace(header, f"{header}\n{line}", 1)

    return edit


def prepend(line: str):
    return lambda text: f"{line}\n{text}"


@pytest.mark.parametrize("name", ROBOT_NAMES)
def test_edited_copy_loads_before_any_edit(tmp_path: Path, name: str) -> None:
    copy = load_robot(write_copy(tmp_path, name))
    assert copy.params == load_robot(name).params
    assert copy.path == tmp_path / f"{name}.toml"


BAD_EDITS = [
    # (id, edit, dotted key, words of the message)
    ("unknown-parameter", insert_after("[parameters]", "bogus_kg = 1.0"), "parameters.bogus_kg", "unknown key"),
    ("unknown-top-level", prepend('colour = "red"'), "colour", "unknown key"),
    ("unknown-default", insert_after("[defaults]", "speed = 2"), "defaults.speed", "unknown key"),
    ("missing-mass", delete("m1_kg"), "parameters.m1_kg", "missing key"),
    ("missing-period", delete("control_period_s"), "defaults.control_period_s", "missing key"),
    ("missing-name", delete("name"), "name", "missing key"),
    ("mass-as-string", replace("m1_kg", '"11.4"'), "parameters.m1_kg", "expected a number"),
    ("length-as-bool", replace("l2_m", "true"), "parameters.l2_m", "expected a number"),
    ("zero-mass", replace("m1_kg", "0.0"), "parameters.m1_kg", "must be positive"),
    ("negative-mass", replace("m2_kg", "-3.0"), "parameters.m2_kg", "must be positive"),
    ("zero-length", replace("l1_m", "0"), "parameters.l1_m", "must be positive"),
    ("negative-length", replace("l2_m", "-0.25"), "parameters.l2_m", "must be positive"),
    ("zero-period", replace("control_period_s", "0.0"), "defaults.control_period_s", "must be positive"),
    ("negative-period", replace("control_period_s", "-0.001"), "defaults.control_period_s", "must be positive"),
    ("period-as-string", replace("control_period_s", '"1 ms"'), "defaults.control_period_s", "expected a number"),
    ("zero-substeps", replace("integrator_substeps", "0"), "defaults.integrator_substeps", "at least 1"),
    ("float-substeps", replace("integrator_substeps", "2.5"), "defaults.integrator_substeps", "expected an integer"),
    ("bad-elbow", replace("elbow", '"up"'), "kinematics.elbow", "must be one of"),
    ("short-limits", replace("torque_nm", "[100.0]"), "limits.torque_nm", "expected 2 numbers"),
    ("negative-limit", replace("torque_nm", "[100.0, -1.0]"), "limits.torque_nm[1]", "must be positive"),
    ("bad-start", replace("start", '"flying"'), "defaults.start", "must be one of"),
    ("no-trajectory-file", replace("trajectory", '"nowhere.toml"'), "defaults.trajectory", "no such file"),
    # finite, but squared beyond the float range (was an OverflowError out of the model)
    ("huge-length", replace("l1_m", "1e308"), "parameters", "coefficients are not finite"),
    (
        "huge-inertias",
        lambda text: replace("i1_kgm2", "1.7e308")(replace("i2_kgm2", "1.7e308")(text)),
        "parameters",
        "coefficients are not finite",
    ),  # their sum overflows to inf, silently
    ("integer-beyond-float", replace("m1_kg", "1" + "0" * 400), "parameters.m1_kg", "integer of 1329 bits"),
]


@pytest.mark.parametrize("name", ROBOT_NAMES)
@pytest.mark.parametrize(("edit", "key", "words"), [b[1:] for b in BAD_EDITS], ids=[b[0] for b in BAD_EDITS])
def test_bad_value_names_file_and_key(tmp_path: Path, name: str, edit, key: str, words: str) -> None:
    path = write_copy(tmp_path, name, edit)
    with pytest.raises(ConfigError) as caught:
        load_robot(path)
    error = caught.value
    assert error.key == key
    assert Path(error.path) == path
    assert str(error).startswith(f"{path}: {key}: ")
    assert words in str(error)


@pytest.mark.parametrize("name", ROBOT_NAMES)
def test_malformed_toml_names_the_file(tmp_path: Path, name: str) -> None:
    path = write_copy(tmp_path, name, replace("l1_m", "= 0.25"))
    with pytest.raises(ConfigError) as caught:
        load_robot(path)
    assert caught.value.key == ""
    assert str(caught.value).startswith(f"{path}: invalid TOML")


def test_missing_file_names_the_file(tmp_path: Path) -> None:
    path = tmp_path / "absent.toml"
    with pytest.raises(ConfigError, match=re.escape(f"{path}: no such file")):
        load_robot(path)


def test_robot_fixture_covers_both_robots(robot: Robot) -> None:
    assert robot.name in ROBOT_NAMES
    assert robot.path.name == f"{robot.name}.toml"
