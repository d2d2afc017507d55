"""Rig files: both configured rigs load, their scaling matches the robots' limits, every bad input
is a ConfigError naming the file and the key, and the configuration CRC tracks exactly the fields
both ends must agree on."""

from __future__ import annotations

import copy
import dataclasses
import math
import tomllib
from pathlib import Path
from typing import Any, Callable

import pytest
import tomli_w

from drivers.rig import IDEAL_COUNTS_PER_RAD, JointDrive, Rig, load_rig, rig_path
from hil_common import CONFIG_DIR
from hil_common.config import ConfigError
from hil_common.robots import load_robot

SCARA_FILE = CONFIG_DIR / "rigs" / "scara.toml"


@pytest.fixture(scope="module")
def scara() -> Rig:
    return load_rig("scara")


@pytest.fixture(scope="module")
def cicese() -> Rig:
    return load_rig("cicese")


# -- the configured rigs ----------------------------------------------------------------------


def test_names_resolve_to_the_rig_files() -> None:
    assert rig_path("scara") == SCARA_FILE
    assert rig_path(SCARA_FILE) == SCARA_FILE
    assert load_rig(SCARA_FILE).path == SCARA_FILE


def test_scara_rig(scara: Rig) -> None:
    assert (scara.name, scara.robot, scara.controller) == ("scara", "scara", "pd-fm-lowcost")
    assert (scara.period_s, scara.timing, scara.watchdog_s, scara.status_period_s) == (0.001, "lockstep", 0.020, 0.1)
    assert (scara.bus.interface, scara.bus.channel, scara.bus.bitrate_bit_s) == ("socketcan", "vcan0", 1_000_000)
    assert [(j.name, j.node_id, j.direction, j.home_count) for j in scara.joints] == [
        ("joint1", 1, 1, 0),
        ("joint2", 2, -1, 0),
    ]
    assert scara.loop.encoder_deadline_s == 0.0005 and scara.loop.velocity_estimator == "backward-difference"


def test_scara_scaling(scara: Rig) -> None:
    for joint in scara.joints:
        # The encoder is on the motor, before the 1:100 harmonic drive.
        assert joint.counts_per_rad == pytest.approx(4096 * 100 / (2 * math.pi), rel=1e-15)
        assert joint.counts_per_rad == pytest.approx(65189.86469, abs=1e-5)
        assert joint.torque_per_amp_nm == pytest.approx(20.0, rel=1e-15)  # 0.2 N·m/A · 100


def test_scara_torque_limits_equal_the_robot_files(scara: Rig) -> None:
    robot = load_robot(scara.robot)
    assert robot.torque_limit_nm == (333.0, 157.0)
    assert tuple(j.torque_limit_nm for j in scara.joints) == pytest.approx(robot.torque_limit_nm, rel=1e-12)


def test_approach_tables(scara: Rig, cicese: Rig, tmp_path: Path) -> None:
    # the SCARA moves to the first point; the CICESE rig runs paper 001's experiment as printed
    # (hanging, straight into the trajectory: SEED_NOTES 001-5)
    assert scara.approach.policy == "move" and cicese.approach.policy == "direct"
    for rig in (scara, cicese):
        assert rig.safety is not None
        assert all(v < limit for v, limit in zip(rig.approach.max_speed_rad_s, rig.safety.velocity_limit_rad_s))
        assert rig.approach.tolerance_rad == (0.001, 0.001) and rig.approach.refuse_beyond_rad is None
    data = _scara_data()
    del data["approach"]
    path = tmp_path / "no-approach.toml"
    path.write_text(tomli_w.dumps(data))
    assert load_rig(path).approach.policy == "direct"  # a rig file without the table starts as it always did
    data = _scara_data()
    data["approach"] = {
        "policy": "refuse",
        "max_speed_rad_s": [1.0, 1.0],
        "max_accel_rad_s2": [1.0, 1.0],
        "refuse_beyond_rad": [0.2, 0.3],
    }
    path.write_text(tomli_w.dumps(data))
    assert load_rig(path).approach.refuse_beyond_rad == (0.2, 0.3)


def test_cicese_is_direct_drive(cicese: Rig) -> None:
    assert cicese.period_s == 0.0025
    for joint in cicese.joints:
        assert joint.gear_ratio == 1.0
        assert joint.counts_per_rad == pytest.approx(1_024_000 / (2 * math.pi), rel=1e-15)  # ≈ 163 000
        assert joint.torque_per_amp_nm == joint.torque_constant_nm_per_a
    robot = load_robot(cicese.robot)
    assert robot.torque_limit_nm == (150.0, 15.0)
    assert tuple(j.torque_limit_nm for j in cicese.joints) == pytest.approx(robot.torque_limit_nm, rel=1e-12)


def test_unit_conversions_invert_and_carry_the_direction(scara: Rig) -> None:
    joint1, joint2 = scara.joints
    assert joint1.counts_from_home(1.0) == pytest.approx(joint1.counts_per_rad)
    assert joint2.counts_from_home(1.0) == pytest.approx(-joint2.counts_per_rad)  # mounted the other way
    assert joint2.current_a(157.0) == pytest.approx(-7.85)
    assert joint2.torque_nm(-7.85) == pytest.approx(157.0)
    for joint in scara.joints:
        assert joint.joint_rad(joint.counts_from_home(0.7)) == pytest.approx(0.7, rel=1e-15)
        assert joint.torque_nm(joint.current_a(-42.0)) == pytest.approx(-42.0, rel=1e-15)


# -- bad input: ConfigError naming the file and the key ---------------------------------------


def _scara_data() -> dict[str, Any]:
    with SCARA_FILE.open("rb") as handle:
        return tomllib.load(handle)


def _set(path: str, value: Any) -> Callable[[dict[str, Any]], None]:
    """A mutation that sets ``a.b[0].c`` to ``value``."""

    def mutate(data: dict[str, Any]) -> None:
        *parents, last = path.split(".")
        node: Any = data
        for part in parents:
            name, _, index = part.partition("[")
            node = node[name] if not index else node[name][int(index[:-1])]
        node[last] = value

    return mutate


def _delete(key: str) -> Callable[[dict[str, Any]], None]:
    def mutate(data: dict[str, Any]) -> None:
        del data[key]

    return mutate


def _delete_in(table: str, key: str) -> Callable[[dict[str, Any]], None]:
    def mutate(data: dict[str, Any]) -> None:
        del data[table][key]

    return mutate


def _refuse_at(distance: list[float]) -> Callable[[dict[str, Any]], None]:
    def mutate(data: dict[str, Any]) -> None:
        data["approach"].update(policy="refuse", refuse_beyond_rad=distance)

    return mutate


def _duplicate_nodes(data: dict[str, Any]) -> None:
    data["joints"][1]["node_id"] = data["joints"][0]["node_id"]


def _three_joints(data: dict[str, Any]) -> None:
    data["joints"].append(copy.deepcopy(data["joints"][1]) | {"node_id": 3})


BAD = [
    ("wrong-type-period", _set("period_s", "fast"), "period_s", "expected a number"),
    ("wrong-type-node", _set("joints[0].node_id", 1.0), "joints[0].node_id", "expected an integer"),
    ("wrong-type-bitrate", _set("bus.bitrate_bit_s", "1M"), "bus.bitrate_bit_s", "expected an integer"),
    ("node-0", _set("joints[0].node_id", 0), "joints[0].node_id", "1..127"),
    ("node-128", _set("joints[1].node_id", 128), "joints[1].node_id", "1..127"),
    ("duplicate-nodes", _duplicate_nodes, "joints", "node ids must differ"),
    ("three-joints", _three_joints, "joints", "2 joints"),
    ("direction-2", _set("joints[0].direction", 2), "joints[0].direction", "1 or -1"),
    ("direction-0", _set("joints[1].direction", 0), "joints[1].direction", "1 or -1"),
    ("current-limit-too-big", _set("joints[0].current_limit_a", 32.768), "joints[0].current_limit_a", "32.767"),
    ("current-limit-zero", _set("joints[0].current_limit_a", 0.0), "joints[0].current_limit_a", "positive"),
    ("unknown-top-key", _set("colour", "red"), "colour", "unknown key"),
    ("unknown-joint-key", _set("joints[1].gear", 100), "joints[1].gear", "unknown key"),
    ("unknown-bus-key", _set("bus.speed", 1), "bus.speed", "unknown key"),
    ("unknown-loop-key", _set("controller_loop.gain", 1), "controller_loop.gain", "unknown key"),
    ("unknown-emulator-key", _set("emulator.noise", 1), "emulator.noise", "unknown key"),
    (
        "deadline-equals-period",
        _set("controller_loop.encoder_deadline_s", 0.001),
        "controller_loop.encoder_deadline_s",
        "shorter than period_s",
    ),
    (
        "deadline-above-period",
        _set("controller_loop.encoder_deadline_s", 0.002),
        "controller_loop.encoder_deadline_s",
        "shorter than period_s",
    ),
    (
        "cutoff-at-nyquist",
        _set("controller_loop.velocity_cutoff_hz", 500.0),
        "controller_loop.velocity_cutoff_hz",
        "Nyquist",
    ),
    ("watchdog-below-period", _set("watchdog_s", 0.0005), "watchdog_s", "at least one period"),
    ("home-count-2-24", _set("joints[0].home_count", 2**24), "joints[0].home_count", "below 2**24"),
    ("home-count-negative", _set("joints[0].home_count", -1), "joints[0].home_count", "at least 0"),
    ("missing-joints", _delete("joints"), "joints", "missing key"),
    ("empty-joints", _set("joints", []), "joints", "[[joints]]"),
    ("joints-not-tables", _set("joints", 2), "joints", "[[joints]]"),
    ("missing-bus", _delete("bus"), "bus", "missing key"),
    ("missing-period", _delete("period_s"), "period_s", "missing key"),
    ("bad-timing", _set("timing", "fast"), "timing", "lockstep, realtime"),
    (
        "bad-estimator",
        _set("controller_loop.velocity_estimator", "kalman"),
        "controller_loop.velocity_estimator",
        "must be one of",
    ),
    ("bad-approach-policy", _set("approach.policy", "jump"), "approach.policy", "must be one of"),
    ("approach-speed-missing", _delete_in("approach", "max_speed_rad_s"), "approach.max_speed_rad_s", "missing key"),
    ("approach-speed-zero", _set("approach.max_speed_rad_s", [0.0, 1.0]), "approach.max_speed_rad_s[0]", "positive"),
    (
        "approach-accel-nan",
        _set("approach.max_accel_rad_s2", [1.0, math.nan]),
        "approach.max_accel_rad_s2[1]",
        "finite",
    ),
    (
        "approach-speed-beyond-supervisor",
        _set("approach.max_speed_rad_s", [1.0, 6.0]),
        "approach.max_speed_rad_s",
        "velocity_limit_rad_s",
    ),
    ("approach-tolerance-one", _set("approach.tolerance_rad", [0.001]), "approach.tolerance_rad", "2"),
    ("approach-settle-negative", _set("approach.settle_s", -0.1), "approach.settle_s", "not be negative"),
    ("approach-settle-long", _set("approach.settle_s", 61.0), "approach.settle_s", "at most 60 s"),
    (
        "approach-refuse-without-distance",
        _set("approach.policy", "refuse"),
        "approach.refuse_beyond_rad",
        "missing key",
    ),
    (
        "approach-refuse-within-tolerance",
        _refuse_at([0.0005, 0.5]),
        "approach.refuse_beyond_rad",
        "must exceed tolerance_rad",
    ),
    (
        "approach-distance-without-refuse",
        _set("approach.refuse_beyond_rad", [0.5, 0.5]),
        "approach.refuse_beyond_rad",
        'policy "refuse" only',
    ),
    ("unknown-approach-key", _set("approach.speed", 1), "approach.speed", "unknown key"),
]


@pytest.mark.parametrize(("mutate", "key", "text"), [case[1:] for case in BAD], ids=[case[0] for case in BAD])
def test_bad_rig_names_file_and_key(
    tmp_path: Path, mutate: Callable[[dict[str, Any]], None], key: str, text: str
) -> None:
    data = _scara_data()
    mutate(data)
    path = tmp_path / "bad.toml"
    path.write_text(tomli_w.dumps(data))
    with pytest.raises(ConfigError) as raised:
        load_rig(path)
    assert (raised.value.path, raised.value.key) == (str(path), key)
    assert str(raised.value).startswith(f"{path}: {key}: ")
    assert text in raised.value.message


def test_the_unmodified_copy_loads(tmp_path: Path) -> None:
    # The fixture of the bad cases is itself good: each case fails for its own reason only.
    path = tmp_path / "good.toml"
    path.write_text(tomli_w.dumps(_scara_data()))
    assert load_rig(path).joints == load_rig("scara").joints


def test_missing_file_and_invalid_toml(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="no such file"):
        load_rig(tmp_path / "absent.toml")
    broken = tmp_path / "broken.toml"
    broken.write_text("name = \n")
    with pytest.raises(ConfigError, match="invalid TOML") as raised:
        load_rig(broken)
    assert raised.value.path == str(broken)


def test_robot_file_is_found_relative_to_the_rig(tmp_path: Path) -> None:
    data = _scara_data()
    data["robot"] = "robots/arm.toml"
    path = tmp_path / "rig.toml"
    path.write_text(tomli_w.dumps(data))
    assert load_rig(path).robot == str(tmp_path / "robots" / "arm.toml")


# -- the configuration CRC --------------------------------------------------------------------


def test_config_crc_pinned(scara: Rig, cicese: Rig) -> None:
    # The drive computes the same CRC from its own configuration: its text must not drift.
    assert [scara.config_crc(j) for j in scara.joints] == [46683, 9703]
    assert [cicese.config_crc(j) for j in cicese.joints] == [1902, 6066]


AGREED_JOINT_FIELDS = {
    "node_id": 9,
    "counts_per_motor_rev": 4097.0,
    "gear_ratio": 101.0,
    "torque_constant_nm_per_a": 0.21,
    "current_limit_a": 16.0,
    "direction": -1,
    "home_count": 1,
    "home_rad": 0.5,
}


@pytest.mark.parametrize(("field", "value"), list(AGREED_JOINT_FIELDS.items()))
def test_config_crc_changes_with_each_agreed_joint_field(scara: Rig, field: str, value: Any) -> None:
    joint = scara.joints[0]
    assert getattr(joint, field) != value
    assert scara.config_crc(dataclasses.replace(joint, **{field: value})) != scara.config_crc(joint)


@pytest.mark.parametrize(("field", "value"), [("period_s", 0.002), ("watchdog_s", 0.030)])
def test_config_crc_changes_with_the_timing(scara: Rig, field: str, value: float) -> None:
    changed: Rig = dataclasses.replace(scara, **{field: value})  # type: ignore[arg-type]
    assert all(changed.config_crc(j) != scara.config_crc(j) for j in scara.joints)


def test_config_crc_ignores_what_the_drive_need_not_know(scara: Rig) -> None:
    other = dataclasses.replace(
        scara,
        name="other",
        description="another description",
        controller="pd",
        timing="realtime",
        status_period_s=0.5,
        bus=dataclasses.replace(scara.bus, channel="can0", bitrate_bit_s=500_000),
        loop=dataclasses.replace(scara.loop, velocity_estimator="bdf2", max_consecutive_misses=9),
        emulator=dataclasses.replace(scara.emulator, encoder_noise_counts=3.0, seed=7),
    )
    joint = scara.joints[0]
    renamed = dataclasses.replace(joint, name="shoulder")
    assert other.config_crc(renamed) == scara.config_crc(joint)


def test_config_crc_differs_between_the_two_joints(scara: Rig) -> None:
    assert scara.config_crc(scara.joints[0]) != scara.config_crc(scara.joints[1])


# -- ideal sensors ----------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["scara", "cicese"])
def test_with_ideal_sensors(name: str) -> None:
    rig = load_rig(name)
    home = (0.7, -1.3)
    ideal = rig.with_ideal_sensors(home)
    for before, after, q in zip(rig.joints, ideal.joints, home, strict=True):
        assert after.counts_per_rad == pytest.approx(IDEAL_COUNTS_PER_RAD, rel=1e-14)
        assert IDEAL_COUNTS_PER_RAD == 2.0**28
        assert (after.home_count, after.home_rad) == (0, q)  # homed at the start pose
        assert after.joint_rad(after.counts_from_home(q + 0.01)) == pytest.approx(q + 0.01, abs=1e-15)
        # Only the encoder resolution and home change; the torque path is untouched.
        assert (
            dataclasses.replace(
                after, counts_per_motor_rev=before.counts_per_motor_rev, home_count=before.home_count, home_rad=0.0
            )
            == before
        )
        assert ideal.config_crc(after) != rig.config_crc(before)  # both ends must be given the same
    assert (ideal.emulator.encoder_noise_counts, ideal.emulator.encoder_latency_cycles) == (0.0, 0)
    assert (ideal.loop.velocity_estimator, ideal.loop.velocity_cutoff_hz) == ("bdf2", 0.0)
    assert ideal.emulator.seed == rig.emulator.seed and ideal.period_s == rig.period_s
    assert load_rig(name) == rig  # frozen: the original is unchanged


def test_joint_drive_is_frozen(scara: Rig) -> None:
    joint: JointDrive = scara.joints[0]
    with pytest.raises(dataclasses.FrozenInstanceError):
        joint.node_id = 5  # type: ignore[misc]


@pytest.mark.parametrize(
    "key, old, new, message",
    [
        (
            "emulator.encoder_latency_cycles",
            "encoder_latency_cycles = 0",
            "encoder_latency_cycles = 1001",
            "at most 1000",
        ),
        ("period_s", "period_s = 0.001 ", "period_s = 0.00001 ", "at least 0.0001 s"),
    ],
)
def test_bounds_that_would_exhaust_the_emulator_are_refused(tmp_path, key, old, new, message):
    text = rig_path("scara").read_text()
    assert old in text
    path = tmp_path / "rig.toml"
    path.write_text(text.replace(old, new))
    with pytest.raises(ConfigError, match=f"{key}: {message}"):
        load_rig(path)
