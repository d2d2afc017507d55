"""``hil run`` as a user meets it on a host without vcan0: every way it cannot start is one line
on stderr with the right exit status (2 bad input, 1 drives that cannot be started)."""

from __future__ import annotations

import pytest

from drivers.transport import CREATE_VCAN0, socketcan_available
from hil.cli.run import main
from hil_common import CONFIG_DIR

SCARA_RIG = CONFIG_DIR / "rigs" / "scara.toml"


def one_line(capsys: pytest.CaptureFixture[str]) -> str:
    """The single stderr line (nothing on stdout, no traceback)."""
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.splitlines()
    assert len(lines) == 1, captured.err
    assert "Traceback" not in lines[0] and lines[0].startswith("hil run: ")
    return lines[0]


def rig_file(tmp_path, old: str, new: str):
    text = SCARA_RIG.read_text()
    assert text.count(old) == 1, old
    path = tmp_path / "rig.toml"
    path.write_text(text.replace(old, new))
    return path


@pytest.mark.skipif(socketcan_available("vcan0"), reason="this host has vcan0")
def test_missing_vcan0_exits_2_with_the_commands_that_create_it(capsys):
    assert CREATE_VCAN0 == "modprobe vcan; ip link add dev vcan0 type vcan; ip link set up vcan0"
    assert main(["--can", "socketcan:vcan0", "--duration", "0.2"]) == 2
    line = one_line(capsys)
    assert "socketcan:vcan0" in line and CREATE_VCAN0 in line


@pytest.mark.skipif(socketcan_available("vcan0"), reason="this host has vcan0")
def test_the_rigs_own_bus_is_vcan0_and_fails_the_same_way(capsys):
    assert main(["--duration", "0.2"]) == 2
    assert CREATE_VCAN0 in one_line(capsys)


@pytest.mark.parametrize(
    ("can_spec", "named"),
    [
        ("nosuchiface:x", "'nosuchiface'"),
        ("novalue", "INTERFACE:CHANNEL"),
        (":x", "INTERFACE:CHANNEL"),
        ("virtual:", "INTERFACE:CHANNEL"),
    ],
)
def test_an_unusable_can_spec_exits_2_with_one_line(capsys, can_spec, named):
    assert main(["--can", can_spec, "--duration", "0.2"]) == 2
    line = one_line(capsys)
    assert line.startswith("hil run: error: ") and named in line


def test_no_emulator_on_the_bus_exits_1_naming_the_silent_drives(tmp_path, capsys):
    path = rig_file(tmp_path, "startup_timeout_s = 2.0", "startup_timeout_s = 0.2")
    assert 'robot = "scara"' in path.read_text()  # a robot name, resolved from configs/ not tmp_path
    assert main(["--rig", str(path), "--can", "virtual:nobody", "--duration", "0.2"]) == 1
    line = one_line(capsys)
    assert line.startswith("hil run: cannot start: ")
    assert "no STATUS from drive node 1 (joint1), node 2 (joint2) within 0.2 s on virtual:nobody" in line


@pytest.mark.parametrize("priority", ["100", "-1"])
def test_rt_priority_outside_0_to_99_exits_2(capsys, priority):
    assert main(["--rt-priority", priority, "--can", "virtual:nobody", "--duration", "0.2"]) == 2
    assert one_line(capsys) == "hil run: error: --rt-priority must be 0..99 (0: normal priority)"


def test_a_controller_for_another_robot_exits_2_naming_both_robots(capsys):
    assert main(["--controller", "sfc-ff", "--can", "virtual:nobody", "--duration", "0.2"]) == 2
    line = one_line(capsys)
    assert "sfc-ff" in line and "'cicese'" in line and "'scara'" in line


@pytest.mark.parametrize(
    ("old", "new", "key", "message"),
    [
        ("seed = 1\n", "seed = 1\nbogus = 3\n", "emulator.bogus", "unknown key"),
        ('name = "scara"\n', 'name = "scara"\nspeed = 1\n', "speed", "unknown key"),
        ("period_s = 0.001 ", 'period_s = "fast"', "period_s", "expected a number"),
        ("node_id = 2\n", 'node_id = "two"\n', "node_id", "integer"),
        ("startup_timeout_s = 2.0", "startup_timeout_s = -1.0", "controller_loop.startup_timeout_s", ""),
    ],
)
def test_a_bad_rig_file_exits_2_naming_file_and_key(tmp_path, capsys, old, new, key, message):
    path = rig_file(tmp_path, old, new)
    assert main(["--rig", str(path), "--can", "virtual:nobody", "--duration", "0.2"]) == 2
    line = one_line(capsys)
    assert line.startswith(f"hil run: error: {path}: ")
    assert key in line and message in line


def test_a_missing_rig_file_exits_2_naming_it(tmp_path, capsys):
    path = tmp_path / "absent.toml"
    assert main(["--rig", str(path)]) == 2
    assert one_line(capsys) == f"hil run: error: {path}: no such file"


def test_lockstep_on_what_looks_like_a_real_bus_needs_an_explicit_choice(capsys):
    assert main(["--can", "socketcan:can0", "--duration", "0.1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "looks like a real bus: give --realtime for real drives" in err[0]
    # saying --realtime (or --lockstep) gets past the guard, to the missing channel
    assert main(["--can", "socketcan:can0", "--realtime", "--duration", "0.1"]) == 2
    assert "socketcan:can0 does not exist" in capsys.readouterr().err
