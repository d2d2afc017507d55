"""A start away from the trajectory's first point, in process over the virtual bus: the loop moves
the arm there first (phase ``approach`` in telemetry, not in the figures) or refuses the start
naming the distance; a start on the trajectory starts exactly as without an approach; from
random reachable poses of both arms no limit of the supervisor trips."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import replace
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers.client import DriveError
from drivers.rig import Rig
from hil.loop.controller_loop import ControllerLoop, LoopOutcome, ServiceHooks, StartRefused
from hil.loop.requests import LoopRequest, StartRequest, StopRequest
from hil.loop.session import RunPlan, cohosted_bus, plan_run, resolve_rig, result_of, run_in_process
from hil.telemetry.publisher import RAW_FIELDS
from hil.telemetry.state import PHASE_APPROACH, PHASE_HOLD, PHASE_TRAJECTORY

PHASE, CYCLE, T = RAW_FIELDS.index("phase"), RAW_FIELDS.index("cycle"), RAW_FIELDS.index("t_s")
DQ = (RAW_FIELDS.index("dq1"), RAW_FIELDS.index("dq2"))
TAU = (RAW_FIELDS.index("tau1"), RAW_FIELDS.index("tau2"))

#: Far from the first point: the SCARA where an estop left it (inside its limits, elbow right),
#: the CICESE arm hanging.
FAR = {"scara": "2.8,-2.4", "cicese": "hanging"}


def moving(rig_name: str, policy: str = "move", **changes: Any) -> Rig:
    rig = resolve_rig(rig_name)
    return replace(rig, approach=replace(rig.approach, policy=policy, **changes))


def run_with_telemetry(
    plan: RunPlan,
    inbox: deque[LoopRequest] | None = None,
) -> tuple[dict[str, Any], LoopOutcome, list[tuple[Any, ...]], list[tuple[Any, ...]], dict[str, Any]]:
    """The loop over the co-hosted emulator with service hooks: result, outcome, telemetry
    tuples, events and the emulator's summary."""
    rig, bus, emulator_bus = cohosted_bus(plan.rig, plan.robot, plan.trajectory, plan.start)
    samples: deque[tuple[Any, ...]] = deque()
    events: list[tuple[Any, ...]] = []
    hooks = ServiceHooks(
        run_number=1,
        samples=samples,
        inbox=inbox if inbox is not None else deque(),
        end_of_run="disable",
        blend_cycles=50,
        on_trajectory_end=lambda outcome: None,
        on_event=lambda kind, message, level="info", **data: events.append((kind, message, data)),
    )
    try:
        loop = ControllerLoop(rig, plan.robot, plan.controller, plan.trajectory, bus, plan.duration_s, False, hooks)
        outcome = loop.run()
        return result_of(replace(plan, rig=rig), outcome, 0.0), outcome, list(samples), events, bus.emulator.summary()
    finally:
        bus.shutdown()
        emulator_bus.shutdown()


def approach_measures(samples: list[tuple[Any, ...]], period_s: float) -> dict[str, list[float]]:
    """Over the approach cycles: the largest |q̇| [rad/s] and torque step per cycle [N·m] per
    joint (the first command, from the drives' zero, excluded as the supervisor does)."""
    rows = np.array([[s[DQ[0]], s[DQ[1]], s[TAU[0]], s[TAU[1]]] for s in samples if s[PHASE] == PHASE_APPROACH])
    everything = np.array([[s[TAU[0]], s[TAU[1]]] for s in samples])
    return {
        "max_speed_rad_s": np.max(np.abs(rows[:, :2]), axis=0).tolist(),
        "max_torque_step_nm": np.max(np.abs(np.diff(rows[:, 2:], axis=0)), axis=0).tolist(),
        "max_torque_nm": np.max(np.abs(rows[:, 2:]), axis=0).tolist(),
        # the step into the trajectory and over the whole run
        "max_torque_step_run_nm": np.max(np.abs(np.diff(everything, axis=0)), axis=0).tolist(),
    }


# -- starts on the trajectory: exactly as before ---------------------------------------------


def test_an_on_trajectory_start_has_no_approach_and_the_same_figures_as_direct():
    plan = plan_run(resolve_rig("scara"), "pd-fm-lowcost", None, 1.0)
    assert plan.rig.approach.policy == "move"
    moved, outcome, _ = run_in_process(plan)
    direct, _, _ = run_in_process(replace(plan, rig=moving("scara", "direct")))
    assert moved["approach"] is None and outcome.approach is None
    keys = ("max_error_m", "rms_error_m", "var_error_m2", "peak_torque_nm", "cycles")
    assert {k: moved[k] for k in keys} == {k: direct[k] for k in keys}


def test_an_on_trajectory_start_publishes_no_approach_sample():
    plan = plan_run(moving("cicese"), "sfc-ff", None, 0.5, "on-trajectory")
    result, outcome, samples, events, _ = run_with_telemetry(plan)
    assert result["approach"] is None and not [e for e in events if e[0] == "approach"]
    assert {s[PHASE] for s in samples} == {PHASE_TRAJECTORY} and len(samples) == result["cycles"] == 200
    assert [s[CYCLE] for s in samples] == list(range(200)) and samples[0][T] == 0.0


# -- starts far away: the approach -----------------------------------------------------------


@pytest.mark.parametrize(
    ("rig_name", "controller", "duration_s"),
    [("scara", "pd-fm-lowcost", 1.0), ("scara", "pd-mbt", 1.0), ("cicese", "sfc-ff", 1.0), ("cicese", "pd-ff", 1.0)],
)
def test_a_far_start_approaches_first_and_trips_no_limit(rig_name, controller, duration_s):
    rig = moving(rig_name)
    plan = plan_run(rig, controller, None, duration_s, FAR[rig_name])
    result, outcome, samples, events, emulator = run_with_telemetry(plan)
    assert result["stop_reason"] is None and outcome.ended == "completed"
    approach = result["approach"]
    n = approach["cycles"]
    assert approach["policy"] == "move" and n == math.ceil(approach["duration_s"] / rig.period_s - 1e-9)
    assert (
        approach["move_s"] + approach["settle_s"]
        <= approach["duration_s"]
        < approach["move_s"] + 0.2 + 2 * rig.period_s
    )
    for j in (0, 1):
        assert approach["peak_speed_rad_s"][j] <= rig.approach.max_speed_rad_s[j] * (1 + 1e-12)
        assert approach["peak_accel_rad_s2"][j] <= rig.approach.max_accel_rad_s2[j] * (1 + 1e-12)
    # telemetry: n approach cycles before the trajectory's, at negative times, one cycle index
    phases = [s[PHASE] for s in samples]
    trajectory_cycles = int(round(duration_s / rig.period_s))
    assert phases == [PHASE_APPROACH] * n + [PHASE_TRAJECTORY] * trajectory_cycles
    assert [s[CYCLE] for s in samples] == list(range(n + trajectory_cycles))
    assert samples[0][T] == pytest.approx(-n * rig.period_s) and samples[n - 1][T] < 0 and samples[n][T] == 0.0
    assert [e[0] for e in events] == ["approach"] and "rad away" in events[0][1]
    # the figures are the trajectory's: its cycles only
    assert result["cycles"] == trajectory_cycles and len(outcome.run.time_s) == trajectory_cycles
    assert outcome.run.time_s[0] == 0.0 and emulator["syncs"] == n + trajectory_cycles
    # within the supervisor's limits with a wide margin, and what the approach asked for
    measures = approach_measures(samples, rig.period_s)
    assert rig.safety is not None
    rate = [r * rig.period_s for r in rig.safety.torque_rate_limit_nm_per_s]
    for j in (0, 1):
        assert measures["max_speed_rad_s"][j] < 1.2 * rig.approach.max_speed_rad_s[j]
        assert measures["max_torque_step_nm"][j] < 0.25 * rate[j]
        assert measures["max_torque_step_run_nm"][j] < rate[j]


def test_after_the_approach_the_figures_are_those_of_a_start_on_the_trajectory():
    on, _, _ = run_in_process(plan_run(moving("scara"), "pd-fm-lowcost", None, 5.0))
    far, _, _, _, _ = run_with_telemetry(plan_run(moving("scara"), "pd-fm-lowcost", None, 5.0, FAR["scara"]))
    assert far["approach"] is not None and on["approach"] is None
    assert far["cycles"] == on["cycles"] == 5000
    assert far["max_error_m"] == pytest.approx(on["max_error_m"], rel=0.2)  # 5.0564e-3 m both, measured
    assert far["rms_error_m"] == pytest.approx(on["rms_error_m"], rel=0.05)
    assert far["peak_torque_nm"] == pytest.approx(on["peak_torque_nm"], rel=0.05)
    cicese_on, _, _ = run_in_process(plan_run(moving("cicese"), "sfc-ff", None, 6.0, "on-trajectory"))
    cicese_far, _, _ = run_in_process(plan_run(moving("cicese"), "sfc-ff", None, 6.0, "hanging"))
    assert cicese_far["approach"] is not None
    for key in ("rms_joint_error_deg", "rms_joint_error_ss_deg"):
        assert cicese_far[key] == pytest.approx(cicese_on[key], rel=0.1), key


def test_a_stop_in_the_approach_holds_where_the_arm_is_with_no_trajectory_cycle():
    inbox: deque[LoopRequest] = deque()
    plan = plan_run(moving("scara"), "pd", None, 1.0, FAR["scara"])
    rig, bus, emulator_bus = cohosted_bus(plan.rig, plan.robot, plan.trajectory, plan.start)
    samples: deque[tuple[Any, ...]] = deque()
    held: list[LoopOutcome] = []

    def on_trajectory_end(outcome: LoopOutcome) -> None:
        held.append(outcome)
        inbox.append(StopRequest())  # and now stop the hold too

    def on_event(kind: str, message: str, level: str = "info", **data: Any) -> None:
        if kind == "approach":  # the first sample decided: stop at the next cycle boundary
            inbox.append(StopRequest())

    hooks = ServiceHooks(
        run_number=1,
        samples=samples,
        inbox=inbox,
        end_of_run="hold",
        blend_cycles=50,
        on_trajectory_end=on_trajectory_end,
        on_event=on_event,
    )
    try:
        outcome = ControllerLoop(rig, plan.robot, plan.controller, plan.trajectory, bus, 1.0, False, hooks).run()
    finally:
        bus.shutdown()
        emulator_bus.shutdown()
    assert held and len(held[0].run.time_s) == 0 and held[0].approach is not None
    assert held[0].stop_reason is not None and "t = -" in held[0].stop_reason
    assert outcome.ended == "stopped" and {s[PHASE] for s in samples} <= {PHASE_APPROACH, PHASE_HOLD}


# -- refusal ---------------------------------------------------------------------------------


def test_refuse_names_the_distance_and_never_enables_the_drives():
    rig = moving("scara", "refuse", refuse_beyond_rad=(0.1, 0.1))
    plan = plan_run(rig, "pd-fm-lowcost", None, 1.0, FAR["scara"])
    with pytest.raises(StartRefused) as refused:
        run_in_process(plan)
    message = str(refused.value)
    assert isinstance(refused.value, DriveError)  # the service's "cannot start": idle, drives disabled
    assert "\n" not in message and "2.1064 / 1.0477 rad (joint1 / joint2)" in message
    assert "refuse_beyond_rad 0.1 / 0.1 rad" in message
    rig, bus, emulator_bus = cohosted_bus(plan.rig, plan.robot, plan.trajectory, plan.start)
    try:
        with pytest.raises(StartRefused):
            ControllerLoop(rig, plan.robot, plan.controller, plan.trajectory, bus, 1.0, False).run()
        summary = bus.emulator.summary()
    finally:
        bus.shutdown()
        emulator_bus.shutdown()
    assert summary["syncs"] == 1  # the one SYNC that measured the pose
    assert [d["state"] for d in summary["drives"]] == ["disabled", "disabled"]
    assert [d["current_a"] for d in summary["drives"]] == [0.0, 0.0]


def test_refuse_moves_a_start_within_its_distance():
    rig = moving("scara", "refuse", refuse_beyond_rad=(3.0, 3.0))
    result, _, _ = run_in_process(plan_run(rig, "pd-fm-lowcost", None, 0.5, FAR["scara"]))
    assert result["stop_reason"] is None and result["approach"]["policy"] == "refuse"


# -- direct: the papers' experiment ----------------------------------------------------------


def test_direct_runs_the_trajectory_from_wherever_the_arm_is():
    # the CICESE rig's own policy: paper 001 starts hanging, straight into the trajectory
    plan = plan_run(resolve_rig("cicese"), "sfc-ff", None, 0.5)
    assert plan.start == "hanging" and plan.rig.approach.policy == "direct"
    result, outcome, samples, _, _ = run_with_telemetry(plan)
    assert result["approach"] is None and {s[PHASE] for s in samples} == {PHASE_TRAJECTORY}
    assert outcome.run.q_rad[0] == pytest.approx((0.0, 0.0), abs=1e-5)


# -- from anywhere ---------------------------------------------------------------------------


def reachable_poses(rig_name: str, controller: str) -> st.SearchStrategy[tuple[float, float]]:
    """Joint angles at rest inside the rig's safety position limits (a 0.05-rad margin); for
    the SCARA's operational-space laws also inside the workspace annulus and away from the
    singularities (|sin q2| ≥ the robot's margin) with the same margin, and for a law with
    fuzzy maps inside the maps' workspace (outside it no rule of the paper's maps fires: the
    law is not defined there, approach or not)."""
    rig = resolve_rig(rig_name)
    assert rig.safety is not None
    low, high = rig.safety.position_min_rad, rig.safety.position_max_rad
    margin = 0.05
    poses = st.tuples(st.floats(low[0] + margin, high[0] - margin), st.floats(low[1] + margin, high[1] - margin))
    if rig_name == "scara":
        plan = plan_run(rig, controller, None, 0.1)
        arm, radius, maps = plan.robot.arm, rig.safety.workspace_radius_m, plan.controller.maps
        assert radius is not None

        def reachable(q: tuple[float, float]) -> bool:
            x = arm.forward_kinematics(q)
            r, angle = math.hypot(*x), math.atan2(x[1], x[0])
            inside_maps = all(
                m.workspace.angle_min_rad + 0.02 <= angle <= m.workspace.angle_max_rad - 0.02
                and m.workspace.radius_min_m + 0.01 <= r <= m.workspace.radius_max_m - 0.01
                for m in maps
            )
            return (
                radius[0] + 0.01 <= r <= radius[1] - 0.01
                and abs(math.sin(q[1])) >= plan.robot.min_abs_sin_q2 + margin
                and inside_maps
            )

        poses = poses.filter(reachable)
    return poses


@pytest.mark.parametrize(
    ("rig_name", "controller"), [("scara", "pd-mbt"), ("scara", "pd-fm-lowcost"), ("cicese", "sfc-ff")]
)
def test_from_random_reachable_poses_no_supervisor_limit_trips(rig_name, controller):
    rig = moving(rig_name)
    seen: list[dict[str, Any]] = []

    @settings(
        max_examples=15,
        derandomize=True,
        database=None,
        deadline=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
    )
    @given(q0=reachable_poses(rig_name, controller))
    def check(q0: tuple[float, float]) -> None:
        plan = plan_run(rig, controller, None, 0.2, f"{q0[0]!r},{q0[1]!r}")
        result, outcome, samples, _, _ = run_with_telemetry(plan)
        assert result["stop_reason"] is None, f"from q0 = {q0}: {result['stop_reason']}"
        assert outcome.ended == "completed"
        if result["approach"] is not None:
            seen.append(approach_measures(samples, rig.period_s) | {"approach_s": result["approach"]["duration_s"]})

    check()
    assert seen  # random poses are far from the first point
    MEASURED[(rig_name, controller)] = seen


#: What the property test measured, per (rig, controller) (printed by ``-s`` runs of this file).
MEASURED: dict[tuple[str, str], list[dict[str, Any]]] = {}


def test_the_service_answers_a_refused_start_and_stays_idle_with_the_drives_disabled(hub_session):
    from hil.service.controller_service import ControllerService
    from hil.service.endpoint import ServiceEndpoint

    rig = moving("scara", "refuse", refuse_beyond_rad=(0.1, 0.1))
    plan = plan_run(rig, "pd-fm-lowcost", None, 1.0, FAR["scara"])
    rig, bus, emulator_bus = cohosted_bus(plan.rig, plan.robot, plan.trajectory, plan.start)
    service = ControllerService(rig, bus, duration_s=1.0)
    endpoint = ServiceEndpoint(service, hub_session)
    endpoint.start()
    try:
        request = StartRequest(service.controller, service.trajectory)
        service.run_once(request)
        summary = bus.emulator.summary()
    finally:
        endpoint.close()
        bus.shutdown()
        emulator_bus.shutdown()
    assert request.done.is_set() and not request.ok
    assert request.message.startswith("cannot start: start refused: the arm is 2.1064 / 1.0477 rad")
    assert (service.mode, service.holding) == ("idle", False) and "start refused" in (service.stop_reason or "")
    assert [d["state"] for d in summary["drives"]] == ["disabled", "disabled"] and summary["syncs"] == 1
