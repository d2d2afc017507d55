"""The offline simulator reproduces what the papers claim (issue [core] §7 "Must hold")."""

from __future__ import annotations

import dataclasses
import math
import pickle

import pytest

from hil.control import load_controller
from hil.run.record import summarise
from hil.run.start import TrajectoryError, check_reachable, check_start, start_state
from hil.sim.simulate import SimulationError, simulate
from hil.trajectories import BertolWave, load_trajectory
from hil_common.robots import load_robot


def run_paper_task(robot_name: str, controller_name: str, duration_s: float | None = None):
    robot = load_robot(robot_name)
    trajectory = load_trajectory(robot.trajectory)
    duration = duration_s or trajectory.duration_s
    controller = load_controller(controller_name, robot)
    q0, dq0 = start_state(robot.arm, trajectory, robot.start)
    series = simulate(
        robot, controller, trajectory, q0, dq0, duration, robot.control_period_s, robot.integrator_substeps
    )
    return summarise(robot, controller, series, robot.control_period_s)


@pytest.fixture(scope="module")
def scara_results():
    return {name: run_paper_task("scara", name) for name in ("pd", "pd-mbt", "pd-fm-accurate", "pd-fm-lowcost")}


@pytest.mark.parametrize(
    "name, paper_max_error_m",
    [("pd", 2.0e-2), ("pd-mbt", 6.0e-3), ("pd-fm-accurate", 6.0e-3), ("pd-fm-lowcost", 6.0e-3)],
)
def test_scara_max_error_within_20_percent_of_paper(scara_results, name, paper_max_error_m):
    measured = scara_results[name]["max_error_m"]
    assert abs(measured - paper_max_error_m) <= 0.2 * paper_max_error_m, f"{name}: {measured:.3e} m"


def test_scara_model_terms_halve_the_torque_of_pd(scara_results):
    """Sec. 6.2: ≈ 30 N·m for PD, ≈ 15 N·m with model terms (mapped or exact)."""
    pd_peak = max(scara_results["pd"]["peak_torque_nm"])
    for name in ("pd-mbt", "pd-fm-accurate", "pd-fm-lowcost"):
        assert max(scara_results[name]["peak_torque_nm"]) < 0.75 * pd_peak


def test_full_slotine_li_with_an_exact_model_tracks_far_better_than_the_printed_mbt(scara_results):
    """The extra law keeps C̄ẋ_r and F̄ẋ_r, which pd-mbt (as printed) drops (SEED_NOTES 000-3)."""
    full = run_paper_task("scara", "slotine-li")
    assert full["max_error_m"] < 0.05 * scara_results["pd-mbt"]["max_error_m"]


def test_scara_runs_never_saturate(scara_results):
    assert all(result["saturated_fraction"] == 0.0 for result in scara_results.values())


def test_cicese_sfc_beats_pd_ff_in_steady_state_on_both_joints():
    pd_ff = run_paper_task("cicese", "pd-ff")
    sfc = run_paper_task("cicese", "sfc-ff")
    for joint in (0, 1):
        assert sfc["rms_joint_error_ss_deg"][joint] < pd_ff["rms_joint_error_ss_deg"][joint]
    assert pd_ff["max_error_m"] is None and pd_ff["rms_joint_error_deg"] is not None


def test_result_keys_are_the_documented_ones():
    result = run_paper_task("scara", "pd", duration_s=0.5)
    from hil.run.metrics import RESULT_KEYS

    assert list(result)[: len(RESULT_KEYS)] == list(RESULT_KEYS)
    assert result["rms_joint_error_deg"] is None and result["max_error_m"] > 0
    assert len(result["peak_torque_nm"]) == 2
    assert result["duration_s"] == pytest.approx(0.5)


def test_unreachable_trajectory_is_refused_naming_time_and_point():
    robot = load_robot("scara")
    too_far = BertolWave(radius_m=0.52, amplitude_m=0.01)  # starts at 0.52 m > l1 + l2
    with pytest.raises(TrajectoryError, match=r"t = \d+\.\d+ s.*out of reach"):
        check_reachable(robot.arm, too_far, robot.min_abs_sin_q2, too_far.duration_s)


def test_trajectory_near_singularity_is_refused():
    robot = load_robot("scara")
    nearly_stretched = BertolWave(radius_m=0.45, amplitude_m=0.0497)  # touches 0.4997 m: |sin q2| < 0.1
    with pytest.raises(TrajectoryError, match="singularity"):
        check_reachable(robot.arm, nearly_stretched, robot.min_abs_sin_q2, nearly_stretched.duration_s)


def test_trajectory_outside_the_fuzzy_maps_workspace_is_refused():
    robot = load_robot("scara")
    controller = load_controller("pd-fm-lowcost", robot)
    inside_reach = BertolWave(radius_m=0.22, amplitude_m=0.02)  # reachable, but inside r = 0.295 m
    with pytest.raises(TrajectoryError, match=r"t = 0\.000 s.*leaves the workspace of the JT map"):
        check_reachable(robot.arm, inside_reach, robot.min_abs_sin_q2, 1.0, controller.maps)
    check_reachable(robot.arm, inside_reach, robot.min_abs_sin_q2, 1.0)  # fine for a law without maps


def test_singular_start_is_refused_for_operational_laws():
    robot = load_robot("scara")
    trajectory = load_trajectory(robot.trajectory)
    with pytest.raises(TrajectoryError, match="singularity"):
        check_start(robot.arm, trajectory, (0.3, 0.0), robot.min_abs_sin_q2)
    check_start(robot.arm, load_trajectory("kelly-joint"), (0.0, 0.0), robot.min_abs_sin_q2)


def test_non_finite_torque_from_a_law_stops_the_simulation():
    robot = load_robot("scara")
    trajectory = load_trajectory(robot.trajectory)
    good = load_controller("pd", robot)
    broken = dataclasses.replace(good, params=dataclasses.replace(good.params, kp_n_per_m=math.inf))
    q0, dq0 = start_state(robot.arm, trajectory, "on-trajectory")
    with pytest.raises(SimulationError, match=r"cycle \d+\): law returned torque"):
        simulate(robot, broken, trajectory, q0, dq0, 0.1, 0.001, 2)


def test_paper_trajectories_pass_the_check():
    for name in ("scara", "cicese"):
        robot = load_robot(name)
        trajectory = load_trajectory(robot.trajectory)
        check_reachable(robot.arm, trajectory, robot.min_abs_sin_q2, trajectory.duration_s)


def test_non_finite_reference_stops_the_simulation_and_says_where():
    robot = load_robot("scara")
    paper = load_trajectory(robot.trajectory)

    class BrokenAfterHalfSecond:
        name, space, duration_s = "broken", paper.space, 1.0

        def sample(self, t_s):
            ref = paper.sample(t_s)
            return ref if t_s < 0.5 else ref._replace(acc=(math.nan, 0.0))

    controller = load_controller("pd-mbt", robot)
    q0, dq0 = start_state(robot.arm, paper, "on-trajectory")
    with pytest.raises(SimulationError, match=r"t = 0\.5000 s \(cycle 500\)") as stopped:
        simulate(robot, controller, BrokenAfterHalfSecond(), q0, dq0, 1.0, 0.001, 2)
    assert stopped.value.cycle == 500  # a field, so nothing parses the message
    assert pickle.loads(pickle.dumps(stopped.value)).cycle == 500  # as a worker process hands it back
