"""Objectives from a run's result dict; the penalty for a failed member; refused combinations."""

from __future__ import annotations

import math

import pytest

from hil.tune.objectives import PENALTY, check_objectives, objective_values

JOINT_RESULT = {
    "rms_joint_error_deg": [3.0, 4.0],
    "rms_joint_error_ss_deg": [0.1, 0.7],
    "max_joint_error_deg": [20.0, 35.0],
    "peak_torque_nm": [150.0, 15.0],
    "torque_variation_nm": [1000.0, 200.0],
}
OPERATIONAL_RESULT = {
    "rms_error_m": 0.004,
    "max_error_m": 0.006,
    "peak_torque_nm": [14.0, 9.0],
    "torque_variation_nm": [3.0, 2.0],
}


def test_joint_space_figures():
    names = ("rms_error", "max_error", "ss_rms_error", "peak_torque", "torque_variation")
    values = objective_values(JOINT_RESULT, names, "joint")
    assert values == pytest.approx([math.sqrt((9 + 16) / 2), 35.0, math.sqrt((0.01 + 0.49) / 2), 150.0, 1200.0])


def test_operational_space_figures():
    names = ("rms_error", "max_error", "peak_torque", "torque_variation")
    assert objective_values(OPERATIONAL_RESULT, names, "operational") == [0.004, 0.006, 14.0, 5.0]


def test_a_failed_member_gets_the_penalty_on_every_objective():
    assert objective_values({"error": "stopped at t = 0.1 s"}, ("rms_error", "peak_torque"), "joint") == [PENALTY] * 2
    nan_result = dict(JOINT_RESULT, peak_torque_nm=[math.nan, 1.0])
    assert objective_values(nan_result, ("peak_torque",), "joint") == [PENALTY]


@pytest.mark.parametrize(
    ("names", "space", "duration", "words"),
    [
        (("speed",), "joint", 10.0, "unknown objective 'speed'"),
        (("ss_rms_error",), "operational", 20.0, "joint-space figure"),
        (("ss_rms_error",), "joint", 4.0, "longer than 5 s"),
        (("rms_error", "rms_error"), "joint", 10.0, "named twice"),
        ((), "joint", 10.0, "no objective"),
    ],
)
def test_impossible_objectives_are_named(names, space, duration, words):
    assert words in (check_objectives(names, space, duration) or "")


def test_possible_objectives_pass():
    assert check_objectives(("rms_error", "ss_rms_error", "torque_variation"), "joint", 10.0) is None
