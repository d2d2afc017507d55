"""Scenarios 1 and 3 without a kernel CAN channel: how they judge the drives (from the emulator's
own summary, the same words on every protocol), and how they are refused or skipped without
``--can``. The two-process runs themselves are ``tests/test_vcan_faults.py`` (in the VM)."""

from __future__ import annotations

import itertools
import json
import time

import pytest

from drivers.registry import open_drives
from drivers.rig import Rig, load_rig
from hil.cli.faults import main
from hil.faults.catalogue import SCENARIOS
from hil.faults.process_scenarios import emulator_summary, judge_silenced, watchdog_limit_s
from hil.faults.runner import run_one
from hil.faults.scenarios import Observation
from hil_common.robots import load_robot
from plant_emulator.cohosted import CoHostedBus, LeanVirtualBus, emulator_turn
from plant_emulator.emulator import Emulator

RIGS = ("scara", "scara-cia402", "scara-odrive")
_channels = itertools.count()


def _silenced_summary(rig: Rig) -> tuple[dict, float]:
    """The emulator's summary after a controller ran a few cycles and fell silent for the
    watchdog limit + one period (the emulator's clock moved on; the controller's went quiet).

    Returns the summary (through JSON, as ``hil emulate --json`` gives it) and the instant of
    the silence on the emulator's clock."""
    channel = f"process-scenarios-{next(_channels)}"
    shift = [0.0]

    def clock() -> float:
        return time.monotonic() + shift[0]

    emulator_bus = LeanVirtualBus(channel=channel)
    emulator = Emulator(
        rig, load_robot(rig.robot), emulator_bus, (0.3, -1.2), (0.0, 0.0), timing="lockstep", clock=clock
    )
    bus = CoHostedBus(LeanVirtualBus(channel=channel), emulator_turn(emulator, emulator_bus, rig.period_s, clock))
    try:
        emulator.poll(0.0)
        drives = open_drives(bus, rig)
        drives.configure(5.0)
        drives.enable(5.0)
        for _ in range(30):  # mid-move: torque applied
            drives.read(5.0)
            drives.write([0.2, 0.1])
        emulator.poll(0.0)
        assert all(d.enabled and d.torque_nm != 0.0 for d in emulator.drives)
        silenced = clock()
        shift[0] += watchdog_limit_s(rig) + rig.period_s  # the controller says nothing meanwhile
        emulator.poll(0.0)
        return json.loads(json.dumps(emulator.summary())), silenced
    finally:
        bus.shutdown()
        emulator_bus.shutdown()


@pytest.mark.parametrize("name", RIGS)
def test_the_summary_says_in_the_same_words_on_every_protocol_that_the_watchdogs_tripped(name):
    rig = load_rig(name)
    summary, silenced = _silenced_summary(rig)
    for drive in summary["drives"]:  # the protocol's own keys stay, the common ones are added
        assert {"joint", "node", "state", "fault", "enabled", "in_fault", "torque_nm"} <= set(drive)
        assert drive["in_fault"] and not drive["enabled"] and drive["torque_nm"] == 0.0
    assert [(f["node"], f["watchdog"]) for f in summary["faults"]] == [(j.node_id, True) for j in rig.joints]
    obs = Observation()
    judge_silenced(obs, summary, rig, silenced, "SIGKILL", slack_s=0.5)
    assert obs.passed, (obs.failed_checks, obs.observed)
    assert obs.time_to_safe_ms == pytest.approx(watchdog_limit_s(rig) * 1e3, abs=0.5e3)


def test_the_judge_fails_a_late_a_foreign_a_repeated_or_a_resumed_fault():
    rig = load_rig("scara-cia402")
    summary, silenced = _silenced_summary(rig)

    def failed(changed: dict) -> list[str]:
        obs = Observation()
        judge_silenced(obs, changed, rig, silenced, "SIGSTOP", slack_s=0.5)
        return obs.failed_checks

    late = json.loads(json.dumps(summary))
    late["faults"][1]["monotonic_s"] += 5.0
    assert any("within the watchdog limit" in name for name in failed(late))
    foreign = json.loads(json.dumps(summary))
    foreign["faults"][0]["watchdog"] = False
    assert failed(foreign) == ["each on its own watchdog"]
    again = json.loads(json.dumps(summary))
    again["faults"].append(dict(again["faults"][0], monotonic_s=again["faults"][0]["monotonic_s"] + 3.0))
    assert failed(again) == ["once (no fault cleared and entered again)"]
    resumed = json.loads(json.dumps(summary))
    resumed["drives"][0].update(enabled=True, in_fault=False, torque_nm=0.5)
    assert failed(resumed) == ["at the end no drive enabled, zero torque"]
    early = json.loads(json.dumps(summary))
    early["faults"][0]["monotonic_s"] = silenced - 1.0
    assert "no drive faulted before the controller was silenced" in failed(early)
    none = dict(summary, faults=[])
    assert "every drive faulted (0 of 2)" in failed(none)


def test_the_summary_is_the_last_json_object_on_the_emulators_stdout():
    summary = {"rig": "scara", "drives": [], "faults": []}
    assert emulator_summary(f'noise\n{{"not": "it"}}\n{json.dumps(summary)}\n') == summary
    with pytest.raises(ValueError, match="no JSON summary"):
        emulator_summary("hil emulate: interrupted\n{broken\n")


@pytest.mark.parametrize("name", RIGS)
def test_without_a_kernel_channel_they_are_skipped_on_every_rig_saying_why(name, capsys):
    for scenario in SCENARIOS[0], SCENARIOS[2]:
        outcome = run_one(scenario, name, None)
        assert outcome.status == "skip" and "kernel CAN channel" in outcome.observation.observed
    assert main(["run", "--json", "--rig", name, "1", "3"]) == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [(r["number"], r["status"]) for r in rows] == [(1, "skip"), (3, "skip")]


def test_a_can_that_is_no_kernel_channel_is_refused(capsys):
    assert main(["run", "--rig", "scara-odrive", "--can", "virtual:x", "1", "3"]) == 2
    assert "socketcan:CHANNEL" in capsys.readouterr().err


def test_the_process_scenarios_take_the_rig_and_the_channel(monkeypatch):
    import hil.faults.process_scenarios as process
    import hil.faults.runner as runner

    seen = []

    def silenced(rig, can_spec, how):
        seen.append((rig, can_spec, how.name))
        obs = Observation()
        obs.check("ran", True)
        return obs

    monkeypatch.setattr(runner, "socketcan_available", lambda channel: True)
    monkeypatch.setattr(process, "_controller_silenced", silenced)
    for scenario in SCENARIOS[0], SCENARIOS[2]:
        assert run_one(scenario, "scara-cia402", "socketcan:vcan0").status == "pass"
    assert seen == [("scara-cia402", "socketcan:vcan0", "SIGKILL"), ("scara-cia402", "socketcan:vcan0", "SIGSTOP")]
