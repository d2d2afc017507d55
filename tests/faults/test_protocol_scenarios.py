"""The fault proxy and scenarios on every drive protocol: frames by role (drivers.frame_roles),
position rewrites pinned to bytes, the corruption census pinned to numbers, and the in-process
scenarios that apply to cia402 and ODrive run on their SCARA rigs."""

from __future__ import annotations

import random

import can
import pytest

from drivers.frame_roles import frame_roles
from drivers.rig import load_rig
from hil.faults.bus_faults import TO_CONTROLLER, TO_DRIVES
from hil.faults.catalogue import SCENARIOS
from hil.faults.corruption import census
from hil.faults.proxy import FaultProxy
from hil.faults.runner import format_table, run_one
from hil_common.fault_spec import FaultSpecError, parse_fault


def roles(rig: str):  # type: ignore[no-untyped-def]
    return frame_roles(load_rig(rig))


@pytest.mark.parametrize(
    "rig, role, node, ids",
    [
        ("scara", "encoder", 1, {0x181}),
        ("scara", "sync", None, {0x080}),
        ("scara", "current-cmd", 2, {0x202}),
        ("scara-cia402", "sample", 1, {0x181}),
        ("scara-cia402", "command", 2, {0x202}),
        ("scara-cia402", "status", 1, {0x701, 0x081}),
        ("scara-cia402", "watchdog-feed", None, {0x764}),
        ("scara-odrive", "sample", 1, {0x29}),
        ("scara-odrive", "sample-request", 1, {0x29}),
        ("scara-odrive", "command", 2, {0x4E}),
        ("scara-odrive", "status", 1, {0x21}),
    ],
)
def test_each_protocol_names_its_frames_by_role(rig, role, node, ids):
    found = roles(rig).ids(role, node)
    assert found is not None and (found >= ids if node is None else found == ids)


def test_odrive_request_and_answer_share_an_id_and_are_told_apart_by_the_remote_flag():
    p = FaultProxy([parse_fault("drop:frame=encoder,node=1,direction=both")], roles=roles("scara-odrive"))
    rtr = can.Message(arbitration_id=0x29, is_remote_frame=True, is_extended_id=False, dlc=8)
    answer = can.Message(arbitration_id=0x29, is_extended_id=False, data=bytes(8))
    assert len(p.on_frame(rtr, TO_DRIVES, 0.0)) == 1  # the request passes
    assert p.on_frame(answer, TO_CONTROLLER, 0.0) == []  # the answer is dropped
    assert p.syncs == 1  # the first axis's request starts a cycle


def test_a_frame_a_protocol_does_not_have_is_refused_naming_it():
    with pytest.raises(FaultSpecError, match="odrive has no velocity frames"):
        FaultProxy([parse_fault("drop:frame=velocity")], roles=roles("scara-odrive"))
    with pytest.raises(FaultSpecError, match="node: must be at most 63"):
        FaultProxy([parse_fault("drop:frame=encoder,node=64")], roles=roles("scara-odrive"))


@pytest.mark.parametrize(
    "rig, before, after",
    [
        # cia402 TPDO1: statusword 0x1237 (operation enabled, remote, follows), position actual INT32 0 → 10 000
        ("scara-cia402", "371200000000", "371210270000"),
        # odrive Get_Encoder_Estimates: pos 0 → 10 000 counts / 4096 = 2.44140625 turns (float32), vel 0
        ("scara-odrive", "0000000000000000", "00401c4000000000"),
    ],
)
def test_encoder_jump_rewrites_the_position_field_of_each_protocol(rig, before, after):
    r = roles(rig)
    p = FaultProxy([parse_fault("encoder-jump:node=1,counts=10000")], roles=r)
    assert r.position is not None and r.position.template(1).hex() == before
    frame = can.Message(arbitration_id=min(r.ids("sample", 1) or {0}), is_extended_id=False, data=bytes.fromhex(before))
    (out,) = p.on_frame(frame, TO_CONTROLLER, 0.0)
    assert out.msg.data.hex() == after


def test_cia402_position_wraps_as_int32():
    r = roles("scara-cia402")
    assert r.position is not None
    data = r.position.write(1, r.position.template(1), 2**31 + 5)
    assert r.position.read(1, data) == -(2**31) + 5


@pytest.mark.parametrize(
    "rig, bits, expected",
    [
        # of 2000 corrupted samples of joint 1: rejected, caught by the 0.05-rad jump limit, accepted
        # (with a position error / other fields only); the largest accepted error [rad]
        ("scara", 1, (2000, 0, 0, 0, 0, 0.0)),
        ("scara-cia402", 1, (130, 847, 1023, 481, 542, 0.03142)),
        ("scara-cia402", 3, (325, 1398, 277, 243, 34, 0.04712)),
        ("scara-odrive", 1, (0, 388, 1612, 609, 1003, 0.03142)),
        ("scara-odrive", 3, (0, 1022, 978, 759, 219, 0.04712)),
    ],
)
def test_the_corruption_census_of_each_protocol(rig, bits, expected):
    c = census(rig, bits=bits, frames=2000, q_range_rad=(0.5, 2.3))
    got = (
        c["rejected"],
        c["caught"],
        c["accepted"],
        c["accepted_moved"],
        c["accepted_other"],
        round(c["accepted_max_rad"], 5),
    )
    assert got == expected
    assert c["accepted_max_rad"] <= c["jump_limit_rad"]


_BY_NUMBER = {s.number: s for s in SCENARIOS}


@pytest.mark.parametrize(
    "rig, number",
    [
        ("scara-cia402", 2),
        ("scara-cia402", 7),
        ("scara-cia402", 13),
        ("scara-odrive", 4),
        ("scara-odrive", 7),
        ("scara-odrive", 12),
        ("scara-odrive", 2),
    ],
)
def test_scenarios_on_cia402_and_odrive(rig, number):
    outcome = run_one(_BY_NUMBER[number], rig, None)
    print(format_table([outcome]))
    assert outcome.status == "pass", (outcome.observation.failed_checks, outcome.observation.observed)


@pytest.mark.slow
@pytest.mark.parametrize("rig", ["scara-cia402", "scara-odrive"])
@pytest.mark.parametrize("number", [s.number for s in SCENARIOS if not s.needs])
def test_every_applicable_scenario(rig, number):
    outcome = run_one(_BY_NUMBER[number], rig, None)
    assert outcome.status in ("pass", "n/a"), (outcome.observation.failed_checks, outcome.observation.observed)


def test_wrap_is_not_applicable_to_odrive_and_says_why():
    outcome = run_one(_BY_NUMBER[10], "scara-odrive", None)
    assert outcome.status == "n/a" and "float32 turns do not wrap" in outcome.observation.observed


def test_the_census_is_deterministic_whatever_the_global_generator_did():
    first = census("scara-cia402", frames=50, q_range_rad=(1.0, 1.0))
    random.random()
    assert census("scara-cia402", frames=50, q_range_rad=(1.0, 1.0)) == first
