"""Controller files are validated at load: errors name the file and the dotted key."""

from __future__ import annotations

import pytest

from hil.control import available_controllers, load_controller
from hil_common import CONFIG_DIR
from hil_common.config import ConfigError
from hil_common.robots import load_robot


def _copy(tmp_path, name: str, old: str, new: str):
    text = (CONFIG_DIR / "controllers" / f"{name}.toml").read_text()
    assert old in text, f"{old!r} not in {name}.toml"
    text = text.replace(old, new)
    # Relative map paths must still point at the real files from the temporary copy.
    text = text.replace('"../fuzzy/', f'"{CONFIG_DIR / "fuzzy"}/')
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    "name, old, new, key",
    [
        ("pd", "kp_n_per_m = 20000.0", "kp_n_per_m = -1.0", "gains.kp_n_per_m"),
        ("pd", "kp_n_per_m = 20000.0", 'kp_n_per_m = "stiff"', "gains.kp_n_per_m"),
        ("pd", "kd_ns_per_m = 200.0", "kd_ns_per_m = 200.0\nki = 3.0", "gains.ki"),
        ("pd-mbt", "kp_per_s = 100.0", "", "gains.kp_per_s"),
        ("pd-ff", "kp_nm_per_rad = [70.7137, 41.7283]", "kp_nm_per_rad = [70.7137]", "gains.kp_nm_per_rad"),
        ("pd", 'law = "pd"', 'law = "pid"', "law"),
        ("pd-fm-lowcost", 'bjinv = "', 'bjinv = "missing-', ": maps.bjinv: "),
        ("pd-fm-lowcost", 'jt = "', 'typo = "x"\njt = "', "maps.typo"),
    ],
)
def test_bad_controller_file_names_file_and_key(tmp_path, name, old, new, key):
    path = _copy(tmp_path, name, old, new)
    robot = load_robot("cicese" if name == "pd-ff" else "scara")
    with pytest.raises(ConfigError) as caught:
        load_controller(path, robot)
    assert key in str(caught.value)
    assert str(tmp_path) in str(caught.value)


def test_map_file_of_the_wrong_matrix_is_refused(tmp_path):
    path = _copy(tmp_path, "pd-fm-lowcost", "bjinv_lowcost_tables11-14.toml", "jt_table6.toml")
    with pytest.raises(ConfigError, match="maps.bjinv.*expected BJinv"):
        load_controller(path, load_robot("scara"))


def test_map_made_for_another_robot_is_refused(tmp_path):
    text = (CONFIG_DIR / "fuzzy" / "jt_table6.toml").read_text()
    assert 'robot = "scara"' in text
    other = tmp_path / "jt_other.toml"
    other.write_text(text.replace('robot = "scara"', 'robot = "cicese"'))
    path = _copy(tmp_path, "pd-fm-lowcost", 'jt = "../fuzzy/jt_table6.toml"', f'jt = "{other}"')
    with pytest.raises(ConfigError, match="maps.jt.*made for robot 'cicese', not 'scara'"):
        load_controller(path, load_robot("scara"))


def test_available_controllers_are_the_papers_pairings():
    # The paper's four first, in its order; extras (named as such) after them.
    assert available_controllers("scara") == ["pd", "pd-mbt", "pd-fm-accurate", "pd-fm-lowcost", "slotine-li"]
    assert available_controllers("cicese") == ["pd-ff", "sfc-ff", "pd-ff-tuned", "sfc-ff-tuned"]  # tuned: hil tune
