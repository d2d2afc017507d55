"""Space files: dotted keys of the controller file with bounds, checked against that file."""

from __future__ import annotations

import pytest

from hil.tune.space import apply, base_values, read_space
from hil_common import CONFIG_DIR
from hil_common.config import ConfigError, Table, load_toml

SFC = CONFIG_DIR / "controllers" / "sfc-ff.toml"
PD_FF = CONFIG_DIR / "controllers" / "pd-ff.toml"


def _space(parameters: dict[str, object], **top: object) -> Table:
    return Table({"parameters": parameters, **top}, "space.toml")


def test_the_shipped_spaces_read_against_their_controllers():
    for space_name, controller in (
        ("sfc-ff-cicese", SFC),
        ("pd-ff-cicese", PD_FF),
        ("pd-mbt-scara", CONFIG_DIR / "controllers" / "pd-mbt.toml"),
    ):
        document = load_toml(controller).data
        space = read_space(load_toml(CONFIG_DIR / "tune" / f"{space_name}.toml"), document, str(controller))
        assert all(p.low <= p.high for p in space.parameters)
        assert len(base_values(space, document)) == len(space.parameters)


def test_array_elements_and_nested_keys_are_found_and_overridden_alone():
    document = load_toml(SFC).data
    space = read_space(
        _space({"sfc.joint1.output_nm[1]": [5.0, 150.0], "sfc.joint2.error_support_deg[1]": [1, 30]}),
        document,
        str(SFC),
    )
    assert base_values(space, document) == [82.29, 5.982]
    candidate = apply(space, document, [90.0, 7.5])
    assert candidate["sfc"]["joint1"]["output_nm"] == [0, 90.0, 204.5]
    assert candidate["sfc"]["joint2"]["error_support_deg"] == [0, 7.5, 36.67, 163.5]
    assert document["sfc"]["joint1"]["output_nm"] == [0, 82.29, 204.5]  # the base document is untouched


def test_a_scalar_key_is_overridden():
    document = {"gains": {"kp_per_s": 100.0, "kd_ns_per_m": 200.0}}
    space = read_space(_space({"gains.kp_per_s": [10, 400]}), document, "c.toml")
    assert apply(space, document, [42.0])["gains"] == {"kp_per_s": 42.0, "kd_ns_per_m": 200.0}


@pytest.mark.parametrize(
    ("parameters", "words"),
    [
        ({"gains.kp_nm_per_rad[0]": [50.0, 10.0]}, ("parameters.gains.kp_nm_per_rad[0]", "min 50 > max 10")),
        (
            {"gains.kp_nm_per_rad[2]": [1.0, 10.0]},
            ("gains.kp_nm_per_rad[2] is not in the controller file", "pd-ff.toml"),
        ),
        ({"gains.kp": [1.0, 10.0]}, ("gains.kp is not in the controller file",)),
        ({"gains": [1.0, 10.0]}, ("is not a number",)),
        ({"law": [1.0, 10.0]}, ("is not a number ('pd-ff')",)),
        ({"gains.kp_nm_per_rad[0]": [1.0]}, ("expected 2 numbers, got 1",)),
        ({"gains.kp_nm_per_rad[0]": [1.0, float("inf")]}, ("finite",)),
        ({"gains..kp": [1.0, 2.0]}, ("expected a dotted key",)),
        ({}, ("parameters", "no parameters to tune")),
    ],
)
def test_a_bad_space_is_refused_naming_file_and_key(parameters, words):
    with pytest.raises(ConfigError) as caught:
        read_space(_space(parameters), load_toml(PD_FF).data, str(PD_FF))
    message = str(caught.value)
    assert message.startswith("space.toml: ")
    for word in words:
        assert word in message, message


def test_an_unknown_top_level_key_is_refused():
    with pytest.raises(ConfigError, match="space.toml: objective: unknown key"):
        read_space(_space({"gains.kp_nm_per_rad[0]": [1, 2]}, objective=["rms_error"]), load_toml(PD_FF).data, "c")
