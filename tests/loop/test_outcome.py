"""The loop's typed endings, stop records and requests: the enum values are the strings that went
on the wire before they were enums, the stop record's JSON is the dict it replaced, and a
stop's cycle (a field) is the one its reason names."""

from __future__ import annotations

import json
import re
from dataclasses import fields, replace

import numpy as np
import pytest

from hil.loop.outcome import Approach, LoopEnd, LoopOutcome, LoopPhase, Stop, StopKind, TimeToSafe
from hil.loop.requests import (
    ClearFaultRequest,
    EstopRequest,
    LoopRequest,
    Stage,
    StartRequest,
    StopCause,
    StopRequest,
    SwitchRequest,
)
from hil.loop.session import plan_run, resolve_rig, run_in_process
from hil.loop.timing import CycleTimes
from hil.run.record import Run
from hil.telemetry import messages

#: The stop kinds as the loop and the supervisor's limits wrote them before StopKind.
OLD_STOP_KINDS = (
    "position",
    "workspace",
    "velocity",
    "encoder-jump",
    "encoder-frozen",
    "torque",
    "torque-rate",
    "corrupted-frames",
    "error-frames",
    "bus-off",
    "encoder-missing",
    "drive-fault",
    "law-error",
    "law-overrun",
    "non-finite-torque",
    "bus-error",
    "no-first-sample",
    "estop",
    "stopped",
)


def test_the_stop_kinds_are_the_old_strings():
    assert tuple(StopKind) == OLD_STOP_KINDS
    for kind, old in zip(StopKind, OLD_STOP_KINDS):
        assert kind == old and str(kind) == old and f"{kind}" == old and json.dumps(kind) == json.dumps(old)


def test_the_loop_endings_phases_and_stages_are_the_old_strings():
    assert tuple(LoopEnd) == ("completed", "stopped", "estop", "safe-stop", "handover", "held")
    assert tuple(LoopPhase) == ("enabling", "running", "holding", "stopping")
    assert tuple(Stage) == ("queued", "taken", "committed", "withdrawn")
    assert f"run ended ({LoopEnd.SAFE_STOP}) before it was applied" == "run ended (safe-stop) before it was applied"


def test_time_to_safe_as_json_is_the_old_dict_in_its_order():
    record = TimeToSafe(123, 1, 4.5, None, zeroed_ns=130, confirmed_ns=None, zeroed_after_us=0.007)
    old = {  # as the loop built it: four keys at the stop, four when the drives were confirmed
        "detected_ns": 123,
        "joint": 1,
        "lateness_us": 4.5,
        "lateness_us_recent_max": None,
        "zeroed_ns": 130,
        "confirmed_ns": None,
        "zeroed_after_us": 0.007,
        "confirmed_after_ms": None,
    }
    assert record.as_dict() == old and list(record.as_dict()) == list(old)
    assert messages.dumps({"time_to_safe": record.as_dict()}) == messages.dumps({"time_to_safe": old})


def test_the_approach_as_json_is_the_old_dict_in_its_order():
    approach = Approach("move", (0.1, -1.2), (0.5, -1.0), (0.4, 0.2), 0.8, 0.2, 1.0, 1000, (1.0, 0.5), (2.0, 1.0))
    old = {  # as the loop built it
        "policy": "move",
        "from_rad": [0.1, -1.2],
        "to_rad": [0.5, -1.0],
        "distance_rad": [0.4, 0.2],
        "move_s": 0.8,
        "settle_s": 0.2,
        "duration_s": 1.0,
        "cycles": 1000,
        "peak_speed_rad_s": [1.0, 0.5],
        "peak_accel_rad_s2": [2.0, 1.0],
    }
    assert approach.as_dict() == old and list(approach.as_dict()) == list(old)
    assert messages.dumps(approach.as_dict()) == messages.dumps(old)


def _outcome(stop: Stop | None, ended: LoopEnd) -> LoopOutcome:
    return LoopOutcome(
        Run.from_rows(np.zeros((0, Run.COLUMNS))), CycleTimes(1, 1_000_000), stop, [0, 0], {}, 0.0, 0.0, ended=ended
    )


def test_the_outcome_reads_its_stop_record():
    completed = _outcome(None, LoopEnd.COMPLETED)
    assert (completed.stop_reason, completed.stop_kind, completed.stop_cycle, completed.time_to_safe) == (None,) * 4
    safe = TimeToSafe(1, None, None, None)
    stopped = _outcome(
        Stop(StopKind.LAW_ERROR, 100, "control law stopped at t = 0.1000 s (cycle 100): x", safe), LoopEnd.SAFE_STOP
    )
    assert stopped.stop_kind == "law-error" and stopped.stop_cycle == 100
    assert stopped.stop_reason == "control law stopped at t = 0.1000 s (cycle 100): x"
    assert stopped.time_to_safe == safe.as_dict()
    held = _outcome(Stop(StopKind.STOPPED, 7, "stopped by command at t = 0.0070 s"), LoopEnd.HELD)
    assert held.time_to_safe is None and held.stop_kind == StopKind.STOPPED  # a hold: the drives stay on


def test_a_stops_cycle_is_the_one_its_reason_names():
    """The field replaces parsing ``at t = … s`` out of the reason (the fault scenarios did)."""
    rig = resolve_rig("scara")
    assert rig.safety is not None
    # a torque-rate limit the law breaks within its first cycles: a violation, its reason formatted by the loop
    tight = replace(rig, safety=replace(rig.safety, torque_rate_limit_nm_per_s=(1.0, 1.0)))
    result, outcome, _ = run_in_process(plan_run(tight, "pd", None, 0.3))
    assert outcome.ended == LoopEnd.SAFE_STOP and outcome.stop is not None
    match = re.search(r"at t = ([0-9.]+) s", outcome.stop_reason or "")
    assert match is not None
    assert outcome.stop_cycle == int(round(float(match.group(1)) / rig.period_s))
    assert result["stop_reason"] == outcome.stop_reason and outcome.time_to_safe is not None
    assert list(outcome.time_to_safe) == [f.name for f in fields(TimeToSafe)]


def test_each_request_kind_carries_its_own_fields():
    assert StopRequest().cause == StopCause.COMMAND and not StopRequest().disables
    assert StopRequest(cause=StopCause.SHUTDOWN).disables
    assert EstopRequest("operator").reason == "operator" and EstopRequest().reason == "requested"
    assert {r.verb for r in (StopRequest(), EstopRequest(), ClearFaultRequest())} == {"stop", "estop", "clear-fault"}
    assert (StartRequest.verb, SwitchRequest.verb) == ("start", "switch")
    request: LoopRequest = ClearFaultRequest()
    assert request.stage == Stage.QUEUED and request.claim(commit=False) and request.stage == "taken"
    with pytest.raises(TypeError):
        StartRequest()  # type: ignore[call-arg]  # a start names its law and trajectory
