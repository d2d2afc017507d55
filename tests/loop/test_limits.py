"""The supervisor's per-cycle checks (rig ``[safety]``), one violation kind at a time."""

from __future__ import annotations

import math

import pytest

from drivers.rig import load_rig
from hil.loop.limits import CycleGuard
from hil_common.robots import load_robot

SCARA = load_rig("scara")
CICESE = load_rig("cicese")
Q = (1.0, -1.2)  # inside the SCARA's workspace


def guard(rig=SCARA):
    return CycleGuard(rig, load_robot(rig.robot).arm, rig.name == "cicese")


def measured(g, q=Q, dq=(0.0, 0.0), received=(True, True), q_previous=Q, periods=(1, 1), tau=(0.0, 0.0)):
    return g.measured(q, dq, received, q_previous, periods, tau)


def test_a_state_inside_every_limit_passes():
    g = guard()
    assert measured(g) is None
    assert g.command((10.0, -5.0), (10.0, -5.0), (9.0, -4.0)) is None
    assert g.frames(0, 0, 0, False) is None


@pytest.mark.parametrize(
    "q, kind, joint",
    [
        ((3.5, -1.2), "position", 0),
        ((1.0, 0.1), "position", 1),  # q2 ≥ 0 leaves the elbow-right branch
        ((1.0, -0.06), "workspace", None),  # r = 0.49996 m, beyond 0.495 m
        ((1.0, -2.69), None, None),  # r = 0.111 m: folded, but inside
    ],
)
def test_the_workspace(q, kind, joint):
    violation = measured(guard(), q=q, q_previous=q)
    if kind is None:
        assert violation is None
    else:
        assert violation is not None and (violation.kind, violation.joint) == (kind, joint), violation


def test_velocity_beyond_its_limit():
    violation = measured(guard(), dq=(0.0, -6.01))
    assert violation.kind == "velocity" and violation.joint == 1 and "-6.010 rad/s, limit 6 rad/s" in violation.message
    assert measured(guard(), dq=(0.0, math.nan)).kind == "velocity"  # NaN never passes a limit


def test_an_encoder_jump_scales_with_the_periods_since_the_last_frame():
    g = guard()
    jumped = (Q[0] + 0.06, Q[1])
    assert measured(g, q=jumped).kind == "encoder-jump"
    assert measured(guard(), q=jumped, periods=(2, 1)) is None  # 0.06 rad over two periods is 0.03 per period
    assert measured(guard(), q=jumped, received=(False, True)) is None  # a joint that did not answer holds


def test_an_angle_that_stands_still_under_torque_is_a_frozen_encoder():
    g = guard()
    window = round(SCARA.safety.frozen_window_s / SCARA.period_s)
    results = [measured(g, tau=(6.0, 0.0)) for _ in range(window + 1)]
    assert all(r is None for r in results[:window]) and results[window].kind == "encoder-frozen"
    assert results[window].joint == 0
    g = guard()  # below the torque threshold, or moving: never
    assert all(measured(g, tau=(4.9, 2.9)) is None for _ in range(3 * window))
    # one count of the SCARA's encoder (1.5e-5 rad) per cycle is motion
    assert all(
        measured(g, q=(Q[0] + 1.5e-5 * i, Q[1]), q_previous=(Q[0] + 1.5e-5 * max(0, i - 1), Q[1]), tau=(50.0, 0.0))
        is None
        for i in range(3 * window)
    )


def test_the_frozen_check_subtracts_gravity_on_the_vertical_arm():
    arm = load_robot("cicese").arm
    q = (1.0, 0.5)
    g = guard(CICESE)
    holding = arm.gravity(q)  # the torque that holds the arm still: a still count is right
    assert all(measured(g, q=q, q_previous=q, tau=holding) is None for _ in range(100))
    pushing = (holding[0] + 9.0, holding[1])
    results = [measured(g, q=q, q_previous=q, tau=pushing) for _ in range(100)]
    assert any(r is not None and r.kind == "encoder-frozen" for r in results)


def test_a_torque_step_beyond_the_rate_limit_and_the_first_command_exempt():
    g = guard()
    step = SCARA.safety.torque_rate_limit_nm_per_s[1] * SCARA.period_s
    assert g.command((0.0, step), (0.0, step), (0.0, 0.0)) is None
    violation = g.command((0.0, step + 0.01), (0.0, step + 0.01), (0.0, 0.0))
    assert violation.kind == "torque-rate" and violation.joint == 1
    assert g.command((333.0, 157.0), (333.0, 157.0), None) is None


def test_a_demand_beyond_the_torque_limit_saturates_or_stops_per_the_rig():
    from dataclasses import replace

    assert guard().command((1e6, 0.0), (333.0, 0.0), None) is None  # "saturate": the loop clips it
    strict = replace(SCARA, safety=replace(SCARA.safety, torque_over_limit="stop"))
    violation = guard(strict).command((333.5, 0.0), (333.0, 0.0), None)
    assert violation.kind == "torque" and violation.joint == 0


def test_corrupted_and_error_frames_within_the_window_and_bus_off():
    g = guard()
    window = round(SCARA.safety.frame_window_s / SCARA.period_s)
    limit = SCARA.safety.bad_frame_limit
    # one corrupted frame per 60 cycles forever: 16-17 per window, below the limit of 20
    assert all(g.frames(k, k // 60, 0, False) is None for k in range(5 * window))
    g = guard()
    verdicts = [g.frames(k, k // 40, 0, False) for k in range(3 * window)]  # 25 per window
    first = next(k for k, v in enumerate(verdicts) if v is not None)
    assert verdicts[first].kind == "corrupted-frames" and first <= 40 * (limit + 1)
    g = guard()
    assert g.frames(0, 0, 0, False) is None
    assert g.frames(1, 0, SCARA.safety.error_frame_limit + 1, False).kind == "error-frames"
    assert guard().frames(7, 0, 1, True).kind == "bus-off"


def test_a_rate_anomaly_is_reported_once_per_window():
    g = guard()
    window = round(SCARA.safety.frame_window_s / SCARA.period_s)
    normal = [g.rate_anomaly(k, 2 * k) for k in range(2 * window)]
    assert normal == [None] * (2 * window)
    g = guard()
    babbling = [g.rate_anomaly(k, 20 * k) for k in range(3 * window)]
    reports = [k for k, note in enumerate(babbling) if note]
    assert len(reports) == 3 and reports[1] - reports[0] > window  # one per window
    assert "babbling node" in babbling[reports[0]]


def test_the_windows_count_from_the_run_start_not_from_the_client_s_first_frame():
    g = guard()
    before = SCARA.safety.error_frame_limit * 5  # error frames of earlier runs and between runs
    assert all(g.frames(k, before, before, False) is None for k in range(100))
    assert g.frames(100, before, before + SCARA.safety.error_frame_limit + 1, False).kind == "error-frames"
