"""The supervisor's state machine: the one table of modes, walked pair by pair."""

from __future__ import annotations

import itertools
import json

import pytest

from hil.supervisor import LATCHED, MODES, TRANSITIONS, Mode, Supervisor, TransitionRefused


def test_the_normal_cycle_is_idle_enabling_running_stopping_idle():
    supervisor = Supervisor()
    for mode in ("enabling", "running", "stopping", "idle"):
        supervisor.change(mode, None)
    assert supervisor.mode == "idle" and supervisor.stop_reason is None


@pytest.mark.parametrize("mode", MODES)
def test_estop_is_reachable_from_every_mode_and_fault_from_every_mode_but_estop(mode):
    assert "estop" in TRANSITIONS[mode] or mode == "estop"
    assert ("fault" in TRANSITIONS[mode]) == (mode not in ("fault", "estop"))


@pytest.mark.parametrize("latched", sorted(LATCHED))
@pytest.mark.parametrize("target", ["idle", "enabling", "running", "stopping"])
def test_a_latched_mode_is_left_only_by_clear_fault(latched, target):
    supervisor = Supervisor(mode=latched, stop_reason="why")
    with pytest.raises(TransitionRefused):
        supervisor.change(target, None)
    assert (supervisor.mode, supervisor.stop_reason) == (latched, "why")
    if target == "idle":
        supervisor.change("idle", None, clearing=True)
        assert supervisor.mode == "idle"


def test_idle_goes_to_running_directly_only_while_holding():
    with pytest.raises(TransitionRefused, match="only a start taken over while holding"):
        Supervisor().change("running", None)
    supervisor = Supervisor(mode="idle", holding=True)
    assert supervisor.change("running", None) == ("idle", True)
    assert (supervisor.mode, supervisor.holding) == ("running", False)


def test_holding_is_a_flag_of_idle_only():
    with pytest.raises(TransitionRefused, match="flag of idle"):
        Supervisor(mode="running").change("stopping", None, holding=True)


@pytest.mark.parametrize("before, after", list(itertools.product(MODES, MODES)))
def test_every_pair_of_modes_follows_the_table(before, after):
    supervisor = Supervisor(mode=before, holding=before == "idle")
    allowed = after == before or after in TRANSITIONS[before]
    if allowed and before in LATCHED and after not in (before, "estop"):
        allowed = False  # only with clearing=True
    if allowed:
        supervisor.change(after, "reason")
        assert supervisor.mode == after
    else:
        with pytest.raises(TransitionRefused):
            supervisor.change(after, "reason")
        assert supervisor.mode == before


def test_running_clears_the_stop_reason_and_a_fault_keeps_its_reason():
    supervisor = Supervisor(mode="enabling", stop_reason="old")
    supervisor.change("running", "ignored")
    assert supervisor.stop_reason is None
    supervisor.change("fault", "torque-rate: joint 2 …")
    assert supervisor.stop_reason == "torque-rate: joint 2 …"
    supervisor.change("estop", None)
    assert supervisor.stop_reason == "torque-rate: joint 2 …"


def test_the_modes_and_their_table_are_the_old_strings():
    """status.mode goes on the wire as the member's value: the strings of before the enum."""
    assert MODES == ("idle", "enabling", "running", "stopping", "fault", "estop")
    assert all(isinstance(mode, Mode) and json.dumps(mode) == f'"{mode.value}"' for mode in MODES)
    old = {
        "idle": {"enabling", "running", "stopping", "fault", "estop"},
        "enabling": {"running", "idle", "stopping", "fault", "estop"},
        "running": {"idle", "stopping", "fault", "estop"},
        "stopping": {"idle", "fault", "estop"},
        "fault": {"idle", "estop"},
        "estop": {"idle"},
    }
    assert {str(mode): {str(to) for to in targets} for mode, targets in TRANSITIONS.items()} == old
    assert LATCHED == {"fault", "estop"}
    assert Supervisor().change("enabling", None) == ("idle", False) and Supervisor(mode="fault").mode == "fault"
