"""The fault scenarios on the CICESE rigs (400 Hz, a vertical arm under gravity, joint-space
laws, holding at the end of a run) on every drive protocol: their cycle numbers, durations and
thresholds derive from the rig, not from the SCARA's 1 kHz task."""

from __future__ import annotations

from pathlib import Path

import pytest

from drivers.rig import load_rig
from hil.faults.catalogue import SCENARIOS
from hil.faults.runner import format_table, refusal, run_one, select
from hil.faults.scenarios import fault_cycle, figures, jump_counts, switch_target

RIGS = ("cicese", "cicese-cia402", "cicese-odrive")
FIXTURES = Path(__file__).resolve().parent / "rigs"


@pytest.mark.parametrize("rig, cycle, jump", [("scara", 500, 10_000), ("cicese", 200, 50_000)])
def test_the_fault_cycle_and_the_jump_derive_from_the_rig(rig, cycle, jump):
    # t = 0.5 s: cycle 500 at 1 kHz, 200 at 400 Hz; three times encoder_jump_rad, in counts
    assert fault_cycle(rig) == cycle
    assert jump_counts(rig, 1) == jump


def test_the_switch_goes_to_a_law_of_the_rigs_robot():
    assert switch_target("scara") == "pd"
    assert switch_target("cicese") == "pd-ff"  # pd has gains for the SCARA only


def test_joint_space_runs_are_compared_on_their_joint_figures():
    assert figures({"max_error_m": None, "rms_joint_error_deg": [0.1, 0.2], "peak_torque_nm": [1.0, 2.0]}) == [
        "rms_joint_error_deg",
        "peak_torque_nm",
    ]


@pytest.mark.parametrize("rig", ("scara", "scara-odrive", *RIGS))
def test_the_scara_and_cicese_rigs_are_accepted(rig):
    assert refusal(load_rig(rig)) is None


@pytest.mark.parametrize(
    "fixture, words",
    [
        ("cicese-no-safety.toml", ("no [safety] table",)),
        ("other-robot-rig.toml", ("robot 'cicese-payload'", "scara and cicese")),
    ],
)
def test_a_rig_the_scenarios_are_not_derived_for_is_refused_saying_why(fixture, words):
    why = refusal(load_rig(FIXTURES / fixture))
    assert why is not None and all(word in why for word in words), why


def _run(rig: str, number: int) -> None:
    outcome = run_one(select([str(number)])[0], rig, None)
    print(format_table([outcome]))
    assert outcome.status in ("pass", "n/a"), (
        outcome.observation.failed_checks,
        outcome.observation.observed,
        outcome.observation.details.get("traceback"),
    )
    # (a pass holds at least one check: the "ends safe" measurements of 5 and 7 on protocols
    # without a counter or CRC hold just that one)


@pytest.mark.parametrize("rig", RIGS)
@pytest.mark.parametrize("number", [2, 12, 13])
def test_a_few_scenarios_on_each_cicese_rig(rig, number):
    # the watchdog on commands (2), a jump beyond this rig's encoder_jump_rad (12), a drive's own
    # fault (13): about a second of wall time each
    _run(rig, number)


def test_the_jump_stops_in_the_cycle_it_arrived_at_400_hz():
    outcome = run_one(select(["12"])[0], "cicese", None)
    details = outcome.observation.details
    assert outcome.status == "pass" and details["stop_kind"] == "encoder-jump"
    assert details["time_to_safe_cycles"] == 0 and "at t = 0.5000 s" in details["stop_reason"]


@pytest.mark.slow
@pytest.mark.parametrize("rig", RIGS)
@pytest.mark.parametrize("number", [s.number for s in SCENARIOS if not s.needs])
def test_every_scenario_on_the_cicese_rigs(rig, number):
    _run(rig, number)
