"""``hil drives scan`` end to end: the real CLI against a protocol's emulated drives served on a
thread on python-can's virtual bus (the emulator process, in this process), its exit status,
table, JSON, and ``--watch`` reading the joint angles without enabling anything."""

from __future__ import annotations

import itertools
import json
import math
import threading
from dataclasses import replace
from typing import Iterator

import pytest

from drivers.rig import Rig, load_rig
from hil.cli import main
from hil_common.robots import load_robot
from plant_emulator.cohosted import LeanVirtualBus
from plant_emulator.emulator import Emulator

_channels = itertools.count()
Q0_RAD = (1.0, -1.0)


class ServedEmulator:
    """An emulator of ``rig`` serving virtual channel :attr:`channel` on a thread."""

    def __init__(self, rig: Rig) -> None:
        self.channel = f"drives-cli-{next(_channels)}"
        self.bus = LeanVirtualBus(channel=self.channel)
        self.emulator = Emulator(rig, load_robot(rig.robot), self.bus, Q0_RAD, (0.0, 0.0))
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self.emulator.serve, args=(self._stop.is_set,), daemon=True)
        self._started = False

    def start(self) -> "ServedEmulator":
        self._thread.start()
        self._started = True
        return self

    def close(self) -> None:
        self._stop.set()
        if self._started:
            self._thread.join(5.0)
        self.bus.shutdown()


@pytest.fixture
def served() -> Iterator[list[ServedEmulator]]:
    made: list[ServedEmulator] = []
    yield made
    for emulator in made:
        emulator.close()


def _serve(made: list[ServedEmulator], rig: Rig, silent: int | None = None) -> str:
    emulator = ServedEmulator(rig)
    if silent is not None:
        emulator.emulator.drive_set.silent[silent] = True
    made.append(emulator.start())
    return f"virtual:{emulator.channel}"


@pytest.mark.parametrize("rig_name", ["scara", "scara-cia402", "scara-odrive"])
def test_the_rigs_drives_exit_0_with_a_table(
    served: list[ServedEmulator], rig_name: str, capsys: pytest.CaptureFixture[str]
) -> None:
    can = _serve(served, load_rig(rig_name))
    status = main(["drives", "scan", "--rig", rig_name, "--can", can, "--listen", "0.3"])
    out = capsys.readouterr().out
    assert status == 0, out
    lines = out.splitlines()
    assert lines[0].endswith(f"on {can}: 2 node(s) answered")
    assert lines[1].split()[:3] == ["node", "joint", "state"]
    assert lines[2].split()[:2] == ["1", "joint1"] and lines[2].endswith("yes")
    assert lines[3].split()[:2] == ["2", "joint2"] and lines[3].endswith("yes")


def test_a_missing_drive_exits_1_and_says_which(
    served: list[ServedEmulator], capsys: pytest.CaptureFixture[str]
) -> None:
    can = _serve(served, load_rig("scara-odrive"), silent=1)
    assert main(["drives", "scan", "--rig", "scara-odrive", "--can", can, "--listen", "0.3"]) == 1
    out = capsys.readouterr().out
    assert "node 2 (joint2): no answer from node 2 (joint2)" in out.splitlines()
    assert out.splitlines()[3].endswith("missing")


def test_json_names_the_mismatch(served: list[ServedEmulator], capsys: pytest.CaptureFixture[str]) -> None:
    rig = load_rig("scara-cia402")
    settings = rig.drive.settings
    wrong = replace(settings, joints=(replace(settings.joints[0], vendor_id=0x1234), *settings.joints[1:]))
    can = _serve(served, replace(rig, drive=replace(rig.drive, settings=wrong)))
    assert main(["drives", "scan", "--rig", "scara-cia402", "--can", can, "--listen", "0.3", "--json"]) == 1
    record = json.loads(capsys.readouterr().out)
    assert record["ok"] is False and record["protocol"] == "cia402" and record["rig"] == "scara-cia402"
    first, second = record["drives"]
    assert (first["node"], first["expected"], second["expected"]) == (1, "mismatch", "yes")
    assert first["differences"] == ["vendor id 0x1018:01 (identity) is 0x00001234, the rig gives 0x000004A1"]
    assert first["details"]["vendor_id"] == 0x1234


def test_without_a_rig_lists_what_answers(served: list[ServedEmulator], capsys: pytest.CaptureFixture[str]) -> None:
    can = _serve(served, load_rig("scara"))
    assert main(["drives", "scan", "--protocol", "hil-drive", "--can", can, "--listen", "0.3", "--json"]) == 0
    record = json.loads(capsys.readouterr().out)
    assert [(d["node"], d["expected"], d["state"]) for d in record["drives"]] == [
        (1, "no", "disabled"),
        (2, "no", "disabled"),
    ]


def test_nothing_on_the_bus_exits_1(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["drives", "scan", "--protocol", "odrive", "--can", "virtual:drives-cli-empty", "--listen", "0.1"]) == 1
    assert "nothing answered" in capsys.readouterr().out


@pytest.mark.parametrize("rig_name", ["scara", "scara-cia402", "scara-odrive"])
def test_watch_reads_the_angles_with_the_drives_disabled(
    served: list[ServedEmulator], rig_name: str, capsys: pytest.CaptureFixture[str]
) -> None:
    can = _serve(served, load_rig(rig_name))
    status = main(["drives", "scan", "--rig", rig_name, "--can", can, "--listen", "0.3", "--watch", "0.35", "--json"])
    lines = capsys.readouterr().out.splitlines()
    assert status == 0
    readings = [json.loads(line) for line in lines[1:]]
    assert 3 <= len(readings) <= 5  # one every 0.1 s
    for reading in readings:
        assert reading["fresh"] == [True, True]
        # the arm rests where the emulator put it, to one encoder count (65 190 counts/rad)
        assert reading["position_rad"] == pytest.approx(Q0_RAD, abs=2 / 65190)
    emulator = served[0].emulator
    assert all(not drive.enabled for drive in emulator.drives)
    assert emulator.summary()["faults"] == []


def test_watch_prints_degrees_too(served: list[ServedEmulator], capsys: pytest.CaptureFixture[str]) -> None:
    can = _serve(served, load_rig("scara"))
    assert main(["drives", "scan", "--rig", "scara", "--can", can, "--listen", "0.25", "--watch", "0.15"]) == 0
    watch = [line for line in capsys.readouterr().out.splitlines() if line.startswith("t ")]
    assert watch and f"joint1 +0.99999 rad ({math.degrees(0.99999):+8.3f}°)" in watch[0]  # 1 rad to the count below


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--listen", "0.2"], "give --rig, or --protocol and --can"),
        (["--protocol", "cia402", "--listen", "0.2"], "give --rig, or --protocol and --can"),
        (["--protocol", "cia402", "--can", "virtual:x", "--watch", "1"], "--watch needs --rig"),
        (
            ["--rig", "scara", "--protocol", "odrive", "--can", "virtual:x"],
            "rig scara is on protocol hil-drive, not odrive",
        ),
        (["--can", "nocolon"], "argument --can"),
        (["--listen", "0"], "argument --listen: must be a number in (0, 60] s"),
        (["--protocol", "canopen"], "argument --protocol: invalid choice"),
    ],
)
def test_bad_arguments_exit_2_with_one_line(argv: list[str], message: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["drives", "scan", *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1


def test_the_group_lists_its_actions(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["drives", "--help"]) == 0
    assert "  scan " in capsys.readouterr().out
    assert main(["drives", "frobnicate"]) == 2
    assert "unknown action 'frobnicate'" in capsys.readouterr().err
