"""Candidate evaluation: a candidate equals its own controller file through ``hil simulate``'s
path; refused candidates and stopped runs become results that say why."""

from __future__ import annotations

import numpy as np
import pytest

from hil.control import load_controller
from hil.run.record import summarise
from hil.run.start import start_state
from hil.sim.simulate import simulate
from hil.trajectories import load_trajectory
from hil.tune.evaluate import EvalSpec, evaluate_chunk, torque_figures
from hil.tune.executors import InProcess, chunks
from hil.tune.space import read_space
from hil_common import CONFIG_DIR
from hil_common.config import Table, load_toml
from hil_common.robots import load_robot

DURATION_S = 0.5


def _spec(controller: str, parameters: dict[str, list[float]], scalar: bool = False) -> EvalSpec:
    path = CONFIG_DIR / "controllers" / f"{controller}.toml"
    document = load_toml(path).data
    space = read_space(Table({"parameters": parameters}, "space.toml"), document, str(path))
    robot = load_robot("cicese")
    return EvalSpec(
        robot="cicese",
        controller_document=document,
        controller_path=str(path),
        space=space,
        trajectory=str(robot.trajectory),
        duration_s=DURATION_S,
        period_s=robot.control_period_s,
        substeps=robot.integrator_substeps,
        start="hanging",
        scalar_figures=scalar,
        vectorise=not scalar,
    )


@pytest.mark.parametrize("scalar", [False, True], ids=["batch", "scalar"])
def test_a_candidate_is_its_controller_file_simulated(tmp_path, scalar):
    parameters = {"gains.kp_nm_per_rad[0]": [10, 300], "gains.kv_nms_per_rad[1]": [0.1, 20]}
    [result, other] = evaluate_chunk(_spec("pd-ff", parameters, scalar), [[120.0, 2.5], [30.0, 1.0]])
    # the same candidate written as a file and run the way hil simulate runs it
    text = (CONFIG_DIR / "controllers" / "pd-ff.toml").read_text()
    text = text.replace("[70.7137, 41.7283]", "[120.0, 41.7283]").replace("[11.1162, 4.377]", "[11.1162, 2.5]")
    (tmp_path / "c.toml").write_text(text)
    robot = load_robot("cicese")
    controller = load_controller(tmp_path / "c.toml", robot)
    trajectory = load_trajectory(robot.trajectory, DURATION_S)
    q0, dq0 = start_state(robot.arm, trajectory, "hanging")
    run = simulate(
        robot, controller, trajectory, q0, dq0, DURATION_S, robot.control_period_s, robot.integrator_substeps
    )
    expected = summarise(robot, controller, run, robot.control_period_s)
    # the scalar path is simulate itself; the batch path agrees to 1e-9 (hil.sim.batch's promise)
    tolerance = 0.0 if scalar else 1e-9
    for key in ("rms_joint_error_deg", "peak_torque_nm", "saturated_fraction"):
        assert result[key] == pytest.approx(expected[key], rel=tolerance, abs=0.0), key
    assert result["torque_variation_nm"] == pytest.approx(np.abs(np.diff(run.torque_nm, axis=0)).sum(axis=0), rel=1e-9)
    assert other["rms_joint_error_deg"] != result["rms_joint_error_deg"]  # a member is its own candidate
    if scalar:  # max |q~| of a joint-space run: only the scalar run gives it (objective max_error)
        assert result["max_joint_error_deg"] == pytest.approx(
            np.degrees(np.abs(run.reference - run.position)).max(axis=0), rel=1e-12
        )
    else:
        assert "max_joint_error_deg" not in result


def test_a_refused_candidate_says_why_and_the_others_run():
    # P_{1,1} above the file's P_{1,2} = 53.77: the support points no longer increase
    spec = _spec("sfc-ff", {"sfc.joint1.error_support_deg[1]": [0.5, 80.0]})
    good, bad, third = evaluate_chunk(spec, [[6.5], [60.0], [7.0]])
    assert "error" not in third
    assert "error" not in good and good["rms_joint_error_deg"][0] > 0
    assert bad["error"].startswith("candidate refused:") and "sfc.joint1.error_support_deg" in bad["error"]


def test_torque_variation_is_the_sum_of_absolute_steps():
    torque = np.array([[0.0, 1.0], [2.0, 1.0], [1.0, -1.0]])
    assert torque_figures(torque) == {"torque_variation_nm": [3.0, 2.0]}


def test_chunks_keep_order_and_cover_the_population():
    population = [[float(i)] for i in range(7)]
    parts = chunks(population, 3)
    assert [len(p) for p in parts] == [3, 3, 1]
    assert [x for p in parts for x in p] == population
    assert chunks(population, 10) == [[x] for x in population]
    assert chunks([], 2) == []


def test_in_process_executor_equals_the_chunk_function():
    spec = _spec("pd-ff", {"gains.kp_nm_per_rad[1]": [1, 150]})
    candidates = [[30.0], [60.0]]

    def timeless(results):
        return [{k: v for k, v in r.items() if k != "compute_us_median"} for r in results]

    assert timeless(InProcess().evaluate(spec, candidates)) == timeless(evaluate_chunk(spec, candidates))
