"""The fault-scenario suite of ``hil faults run``, run by pytest: every in-process scenario must
pass (the process scenarios that need a kernel CAN channel run in the VM,
``tests/test_vcan_faults.py``)."""

from __future__ import annotations

import json

import pytest

from hil.cli.faults import main
from hil.faults.catalogue import SCENARIOS
from hil.faults.runner import format_table, run_one, select

IN_PROCESS = [s for s in SCENARIOS if not s.needs]


def test_the_suite_has_the_eighteen_scenarios_of_the_issue_in_order():
    assert [s.number for s in SCENARIOS] == list(range(1, 19))
    assert len({s.name for s in SCENARIOS}) == 18
    assert [s.number for s in SCENARIOS if s.needs == "kernel-can"] == [1, 3]


@pytest.mark.parametrize("scenario", IN_PROCESS, ids=[s.name for s in IN_PROCESS])
def test_scenario(scenario):
    outcome = run_one(scenario, "scara", None)
    print(format_table([outcome]))
    assert outcome.status == "pass", (
        outcome.observation.failed_checks,
        outcome.observation.observed,
        outcome.observation.details.get("traceback"),
    )
    assert len(outcome.observation.checks) >= 2


def test_a_process_scenario_without_a_kernel_can_channel_is_skipped_saying_why():
    outcome = run_one(SCENARIOS[0], "scara", "virtual:x")
    assert outcome.status == "skip" and "kernel CAN channel" in outcome.observation.observed


def test_a_failed_check_fails_the_row_and_an_exception_is_an_error_row():
    from dataclasses import replace

    from hil.faults.scenarios import Observation

    def failing(rig):
        obs = Observation(observed="x")
        obs.check("something that did not hold", False)
        return obs

    def broken(rig):
        raise RuntimeError("boom")

    assert run_one(replace(SCENARIOS[1], body=failing), "scara", None).status == "FAIL"
    row = run_one(replace(SCENARIOS[1], body=broken), "scara", None)
    assert row.status == "error" and row.observation.observed == "RuntimeError: boom"
    assert "failed: something that did not hold" in format_table(
        [run_one(replace(SCENARIOS[1], body=failing), "scara", None)]
    )


def test_the_cli_lists_and_selects_and_refuses_an_unknown_scenario(capsys):
    assert main(["run", "--list"]) == 0
    listed = capsys.readouterr().out
    assert all(s.name in listed for s in SCENARIOS) and "[kernel-can]" in listed
    assert [s.number for s in select(["12", "drive-fault"])] == [12, 13]
    assert main(["run", "99"]) == 2
    assert "no scenario '99'" in capsys.readouterr().err


def test_the_cli_prints_one_json_object_per_scenario(capsys):
    assert main(["run", "--json", "1", "12"]) == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [(r["number"], r["status"]) for r in rows] == [(1, "skip"), (12, "pass")]
    assert rows[1]["time_to_safe_ms"] == 0.0 and rows[1]["details"]["stop_kind"] == "encoder-jump"
