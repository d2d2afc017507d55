"""The population simulator against the scalar one: every member of a batch equals its own
``simulate`` + ``summarise`` on every figure; failures stay with their member; members without a
population form run as scalar simulations in forked workers."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import pytest

from hil.control import load_controller, operational
from hil.control.base import Controller
from hil.control.joint import SfcFeedforwardParams
from hil.control.registry import controller_path
from hil.control.vectorised import BUILTIN_FORMS, batch_form
from hil.control.vectorised.fuzzy import population_evaluator
from hil.fuzzy.sectorial import load_sectorial
from hil.fuzzy.takagi_sugeno import FuzzyDomainError, FuzzyInput, MembershipFunction, TakagiSugeno
from hil.run import metrics
from hil.run.record import summarise
from hil.run.start import TrajectoryError, start_state
from hil.sim.batch import simulate_population
from hil.sim.simulate import SimulationError, simulate
from hil.trajectories import load_trajectory
from hil_common.config import load_toml
from hil_common.robots import Robot, load_robot

#: Relative agreement of every figure (issue 14).
REL_TOL = 1e-9
#: Figures that are timings, not results of the simulation.
TIMINGS = ("compute_us_median",)


def _rel(a: Any, b: Any) -> float:
    if isinstance(a, list):
        return max(_rel(x, y) for x, y in zip(a, b, strict=True))
    if a is None or b is None or isinstance(a, str):
        return 0.0 if a == b else math.inf
    return 0.0 if a == b else abs(a - b) / max(abs(a), abs(b))


def assert_agrees(batch: dict[str, Any], scalar: dict[str, Any]) -> None:
    assert list(batch) == list(scalar)
    for key in scalar:
        if key not in TIMINGS:
            assert _rel(batch[key], scalar[key]) <= REL_TOL, (key, batch[key], scalar[key])


def _gains(base: Controller, **gains: Any) -> Controller:
    label = ",".join(f"{v}" for v in gains.values())
    return dataclasses.replace(base, name=f"{base.name}[{label}]", params=dataclasses.replace(base.params, **gains))


def _sfc_member(base: Controller, scale: float) -> Controller:
    """sfc-ff with support points and singletons of both joints scaled (another GA candidate)."""
    sfcs = load_sectorial(load_toml(controller_path("sfc-ff")).table("sfc"))
    phis = []
    for sfc in sfcs:
        scaled = dataclasses.replace(
            sfc,
            error_support_deg=tuple(v * scale for v in sfc.error_support_deg),
            rate_support_deg_s=tuple(v / scale for v in sfc.rate_support_deg_s),
            output_nm=tuple(v * scale for v in sfc.output_nm),
        )
        phis.append(scaled.compile())
    params = SfcFeedforwardParams(
        arm=base.params.arm, phi=(phis[0], phis[1]), viscous_nms_per_rad=base.params.viscous_nms_per_rad
    )
    return dataclasses.replace(base, name=f"sfc-ff[x{scale}]", params=params)


def population(robot: Robot, name: str) -> list[Controller]:
    """Several members of one law with different parameters (the file's first)."""
    base = load_controller(name, robot)
    if name == "pd":
        return [base] + [_gains(base, kp_n_per_m=kp, kd_ns_per_m=kd) for kp, kd in ((8000.0, 90.0), (45000.0, 350.0))]
    if name in ("pd-mbt", "slotine-li", "pd-fm-accurate"):
        return [base] + [_gains(base, kp_per_s=kp, kd_ns_per_m=kd) for kp, kd in ((40.0, 120.0), (160.0, 420.0))]
    if name == "pd-fm-lowcost":  # and members of the other map set: one law, maps of two kinds
        other = load_controller("pd-fm-accurate", robot)
        return [
            base,
            _gains(base, kp_per_s=60.0, kd_ns_per_m=150.0),
            other,
            _gains(other, kp_per_s=150.0, kd_ns_per_m=90.0),
        ]
    if name == "pd-ff":
        return [base] + [
            _gains(base, kp_nm_per_rad=kp, kv_nms_per_rad=kv)
            for kp, kv in (((30.0, 12.0), (5.0, 1.5)), ((140.0, 80.0), (20.0, 9.0)))
        ]
    assert name == "sfc-ff"
    return [base, _sfc_member(base, 0.6), _sfc_member(base, 1.7)]


LAWS = [("scara", name) for name in ("pd", "pd-mbt", "pd-fm-accurate", "pd-fm-lowcost", "slotine-li")] + [
    ("cicese", "pd-ff"),
    ("cicese", "sfc-ff"),
]


def run_both(
    robot_name: str, controllers: list[Controller], duration_s: float, **kwargs: Any
) -> tuple[list[dict[str, Any]], list[dict[str, Any] | str]]:
    """Batch results and, per member, its scalar summary (or its SimulationError's text)."""
    robot = load_robot(robot_name)
    trajectory = load_trajectory(robot.trajectory)
    q0, dq0 = start_state(robot.arm, trajectory, robot.start)
    period, substeps = robot.control_period_s, robot.integrator_substeps
    batch = simulate_population(robot, controllers, trajectory, q0, dq0, duration_s, period, substeps, **kwargs)
    scalar: list[dict[str, Any] | str] = []
    for controller in controllers:
        try:
            run = simulate(robot, controller, trajectory, q0, dq0, duration_s, period, substeps)
        except SimulationError as error:
            scalar.append(str(error))
        else:
            scalar.append(summarise(robot, controller, run, period))
    return batch, scalar


@pytest.mark.parametrize("robot_name,name", LAWS)
def test_every_member_equals_its_scalar_run(robot_name, name, monkeypatch):
    # the joint-space steady-state figure (t >= 5 s) is exercised within a short run
    monkeypatch.setattr(metrics, "STEADY_STATE_FROM_S", 0.25)
    robot = load_robot(robot_name)
    members = population(robot, name)
    assert all(batch_form(c) is BUILTIN_FORMS[members[0].law] for c in members)
    batch, scalar = run_both(robot_name, members, 0.3 if robot_name == "scara" else 0.5)
    figures = set()
    for b, s in zip(batch, scalar, strict=True):
        assert isinstance(s, dict)
        assert_agrees(b, s)
        figures.add(b["rms_error_m"] or b["rms_joint_error_deg"][0])
    assert len(figures) == len(members)  # the members differ: the test can tell them apart
    assert batch[0]["rms_joint_error_ss_deg" if robot_name == "cicese" else "var_error_m2"] is not None


@pytest.mark.long
@pytest.mark.parametrize("robot_name,name", LAWS)
def test_every_member_equals_its_scalar_run_over_the_whole_task(robot_name, name):
    robot = load_robot(robot_name)
    batch, scalar = run_both(robot_name, population(robot, name), load_trajectory(robot.trajectory).duration_s)
    for b, s in zip(batch, scalar, strict=True):
        assert isinstance(s, dict)
        assert_agrees(b, s)


def test_result_keys_are_summarise_keys_with_the_chatter_figure():
    batch, scalar = run_both("scara", [load_controller("pd", load_robot("scara"))], 0.05)
    assert list(batch[0]) == list(metrics.RESULT_KEYS) == list(scalar[0])  # type: ignore[arg-type]
    assert batch[0]["torque_variation_nm"][0] > 0.0


def test_torque_variation_is_the_sum_of_absolute_steps():
    torque = np.array([[0.0, 0.0], [1.0, -1.0], [0.0, 2.0], [0.5, 2.0]])
    assert metrics.torque_variation(torque) == [2.5, 4.0]
    assert metrics.torque_variation(torque[:1]) == [0.0, 0.0]


def test_a_failing_member_reports_the_scalar_reason_and_the_others_go_on():
    robot = load_robot("cicese")
    base = load_controller("pd-ff", robot)
    # Gains so large that Kp q̃ + Kv q̃̇ overflows to -inf at cycle 16 (t = 0.04 s), from the hanging start.
    wild = _gains(base, kp_nm_per_rad=(1.1e308, 41.0), kv_nms_per_rad=(1e308, 4.0))
    members = [base, wild, _gains(base, kp_nm_per_rad=(50.0, 20.0), kv_nms_per_rad=(8.0, 2.0))]
    batch, scalar = run_both("cicese", members, 0.1)
    assert scalar[1] == "stopped at t = 0.0400 s (cycle 16): law returned torque (-inf, 61.7295706146904)"
    assert batch[1]["error"] == scalar[1] and batch[1]["cycle"] == 16 and batch[1]["time_s"] == pytest.approx(0.04)
    assert batch[1]["rms_joint_error_deg"] is None and list(batch[1])[: len(metrics.RESULT_KEYS)] == list(
        metrics.RESULT_KEYS
    )
    for j in (0, 2):
        assert "error" not in batch[j]
        assert_agrees(batch[j], scalar[j])  # type: ignore[arg-type]


def test_a_singular_start_stops_the_laws_that_invert_the_jacobian_only():
    robot = load_robot("scara")
    trajectory = load_trajectory(robot.trajectory)
    members = [load_controller("pd-mbt", robot), load_controller("pd", robot), load_controller("slotine-li", robot)]
    q0 = (0.3, 0.0)  # stretched arm: det J = 0
    batch = simulate_population(robot, members, trajectory, q0, (0.0, 0.0), 0.01, 0.001, 2)
    with pytest.raises(SimulationError) as scalar:
        simulate(robot, members[0], trajectory, q0, (0.0, 0.0), 0.01, 0.001, 2)
    assert batch[0]["error"] == str(scalar.value) and batch[0]["cycle"] == 0
    assert "singularity" in batch[2]["error"] and batch[2]["cycle"] == 0
    assert "error" not in batch[1] and batch[1]["duration_s"] == pytest.approx(0.01)


class _FlakyForm:
    """A user law's population form: pd, but member 1's torque is NaN from cycle 3 on."""

    def __init__(self) -> None:
        self.calls = 0

    def stack(self, params_list):
        return BUILTIN_FORMS[operational.pd_law].stack(params_list)

    def law(self, q, dq, ref, params, memory):
        tau, memory = BUILTIN_FORMS[operational.pd_law].law(q, dq, ref, params, memory)
        self.calls += 1
        if self.calls > 3 and len(tau) == 3:
            tau[1] = np.nan
        return tau, memory


class _BrokenForm(_FlakyForm):
    def law(self, q, dq, ref, params, memory):
        raise RuntimeError("boom")


def test_a_declared_form_is_used_and_its_failures_stay_with_its_members():
    robot = load_robot("scara")
    base = load_controller("pd", robot)
    flaky, broken = _FlakyForm(), _BrokenForm()
    members = [dataclasses.replace(_gains(base, kd_ns_per_m=kd), batch=flaky) for kd in (150.0, 200.0, 250.0)]
    members.append(dataclasses.replace(base, name="broken", batch=broken))
    batch, scalar = run_both("scara", members, 0.02)
    assert batch_form(members[0]) is flaky
    assert batch[1]["cycle"] == 3 and "batch form of law pd[200.0] returned torque (nan, nan)" in batch[1]["error"]
    assert batch[3]["cycle"] == 0 and "raised RuntimeError: boom" in batch[3]["error"]
    for j in (0, 2):
        assert_agrees(batch[j], scalar[j])  # type: ignore[arg-type]


def test_members_without_a_form_run_in_forked_workers_in_order():
    robot = load_robot("scara")
    base = load_controller("pd", robot)
    # A law that is not a built-in function (a closure: it could not even be pickled).
    own_law = lambda q, dq, ref, p, memory: operational.pd_law(q, dq, ref, p, memory)  # noqa: E731
    own = [dataclasses.replace(_gains(base, kp_n_per_m=kp), law=own_law) for kp in (12000.0, 30000.0, math.inf)]
    members = [own[0], base, own[1], own[2]]
    assert batch_form(own[0]) is None
    batch, scalar = run_both("scara", members, 0.1, workers=2)
    for j in (0, 1, 2):
        assert_agrees(batch[j], scalar[j])  # type: ignore[arg-type]
    assert batch[0]["controller"] == own[0].name and batch[2]["controller"] == own[1].name
    assert batch[3]["error"] == scalar[3] and f"(cycle {batch[3]['cycle']})" in scalar[3]


def test_population_fuzzy_evaluation_marks_only_the_members_outside_the_map():
    # Two triangles with a gap between them: no rule fires for 1 < x < 2.
    ts = TakagiSugeno(
        (
            FuzzyInput(
                "x", (MembershipFunction("trimf", (-1.0, 0.0, 1.0)), MembershipFunction("trimf", (2.0, 3.0, 4.0)))
            ),
        ),
        0,
        ((1.0,), (5.0,)),
    )
    scalar = ts.compile()
    x = np.array([0.5, 1.5, 2.5, -0.25])
    with np.errstate(invalid="ignore"):
        values = population_evaluator([scalar] * len(x))(x)
    assert values[0] == scalar(0.5) and values[2] == scalar(2.5) and values[3] == scalar(-0.25)
    assert not np.isfinite(values[1])
    with pytest.raises(FuzzyDomainError):
        scalar(1.5)


def test_bad_calls_are_refused():
    robot = load_robot("scara")
    trajectory = load_trajectory(robot.trajectory)
    q0, dq0 = start_state(robot.arm, trajectory, robot.start)
    joint_law = load_controller("pd-ff", load_robot("cicese"))
    with pytest.raises(TrajectoryError, match="joint space"):
        simulate_population(robot, [joint_law], trajectory, q0, dq0, 0.1, 0.001, 2)
    with pytest.raises(TrajectoryError, match="shorter than one control period"):
        simulate_population(robot, [load_controller("pd", robot)], trajectory, q0, dq0, 1e-4, 0.001, 2)
    with pytest.raises(ValueError, match="workers"):
        simulate_population(robot, [load_controller("pd", robot)], trajectory, q0, dq0, 0.1, 0.001, 2, workers=0)
    with pytest.raises(TypeError, match="stack"):
        batch_form(dataclasses.replace(load_controller("pd", robot), batch=object()))


def test_a_large_population_split_between_workers_gives_the_same_results_in_order():
    robot = load_robot("scara")
    trajectory = load_trajectory(robot.trajectory)
    q0, dq0 = start_state(robot.arm, trajectory, robot.start)
    base = load_controller("pd-mbt", robot)
    members = [_gains(base, kp_per_s=40.0 + 2.0 * k, kd_ns_per_m=200.0) for k in range(70)]  # > 2 x MIN_CHUNK
    one = simulate_population(robot, members, trajectory, q0, dq0, 0.05, 0.001, 2)
    two = simulate_population(robot, members, trajectory, q0, dq0, 0.05, 0.001, 2, workers=2)
    strip = lambda rs: [{k: v for k, v in r.items() if k not in TIMINGS} for r in rs]  # noqa: E731
    assert strip(one) == strip(two)
    assert [r["controller"] for r in two] == [m.name for m in members]
