"""Rig files of every protocol: the ``[drive]`` table, node ids per protocol, and the checks
that span tables, refused when the file is read with the file and the key named."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from drivers.registry import PROTOCOLS
from drivers.rig import load_rig
from hil_common import CONFIG_DIR
from hil_common.config import ConfigError

RIGS = CONFIG_DIR / "rigs"


@pytest.mark.parametrize(
    ("name", "protocol"),
    [
        ("scara", "hil-drive"),
        ("cicese", "hil-drive"),
        ("scara-cia402", "cia402"),
        ("cicese-cia402", "cia402"),
        ("scara-odrive", "odrive"),
        ("cicese-odrive", "odrive"),
    ],
)
def test_every_shipped_rig_loads_with_its_protocol(name: str, protocol: str) -> None:
    rig = load_rig(name)
    assert rig.drive.protocol == protocol
    assert (rig.drive.settings is None) == (PROTOCOLS[protocol].settings is None)
    twin = load_rig(name.split("-")[0])  # the same arm on hil-drive: same task, limits and scaling
    assert (rig.robot, rig.controller, rig.period_s, rig.safety) == (
        twin.robot,
        twin.controller,
        twin.period_s,
        twin.safety,
    )


def _edited(tmp_path: Path, name: str, pattern: str, replacement: str) -> Path:
    text = (RIGS / f"{name}.toml").read_text()
    edited, count = re.subn(pattern, replacement, text, count=1, flags=re.MULTILINE)
    assert count == 1, pattern
    path = tmp_path / f"{name}.toml"
    path.write_text(edited)  # robots and the EDS are named, not paths: the copy reads as the original
    return path


@pytest.mark.parametrize(
    ("name", "pattern", "replacement", "key", "says"),
    [
        (
            "scara-cia402",
            r"^controller_node_id = 100",
            "controller_node_id = 2",
            "drive.controller_node_id",
            "is a drive's node id",
        ),
        (
            "scara-cia402",
            r"^controller_heartbeat_s = 0.005",
            "controller_heartbeat_s = 0.02",
            "drive.controller_heartbeat_s",
            "shorter than watchdog_s",
        ),
        (
            "scara-cia402",
            r"^rated_torque_mnm = 500",
            "rated_torque_mnm = 50",
            "joints[0].cia402.rated_torque_mnm",
            "does not fit 1..32767",
        ),
        ("scara-odrive", r"^node_id = 1$", "node_id = 64", "joints[0].node_id", "must be 0..63 on odrive"),
        ("scara", r"^node_id = 1$", "node_id = 0", "joints[0].node_id", "must be 1..127 on hil-drive"),
        ("scara", r"^\[bus\]", '[drive]\nprotocol = "moteus"\n\n[bus]', "drive.protocol", "moteus"),
    ],
)
def test_a_rig_that_disagrees_is_refused_naming_the_key(
    tmp_path: Path, name: str, pattern: str, replacement: str, key: str, says: str
) -> None:
    path = _edited(tmp_path, name, pattern, replacement)
    with pytest.raises(ConfigError) as caught:
        load_rig(path)
    assert caught.value.key == key and str(path) in str(caught.value) and says in str(caught.value)
