"""The tuned controller files of ``configs/controllers/`` (docs/tuning.md) are what their
provenance says: simulated as ``hil tune`` ran them, they reach the objective their comment states."""

from __future__ import annotations

import math
import re

import pytest

from hil.control import load_controller
from hil.run.record import summarise
from hil.run.start import start_state
from hil.sim.simulate import simulate
from hil.trajectories import load_trajectory
from hil_common import CONFIG_DIR
from hil_common.robots import load_robot


@pytest.mark.parametrize("name", ["sfc-ff-tuned", "pd-ff-tuned"])
def test_a_tuned_file_reaches_the_objective_of_its_provenance(name):
    path = CONFIG_DIR / "controllers" / f"{name}.toml"
    stated = re.search(r"^# Objectives reached: rms_error ([0-9.]+) deg", path.read_text(), re.MULTILINE)
    assert stated, "provenance without the objective"
    robot = load_robot("cicese")
    controller = load_controller(path, robot)
    trajectory = load_trajectory(robot.trajectory)
    q0, dq0 = start_state(robot.arm, trajectory, "hanging")
    run = simulate(
        robot, controller, trajectory, q0, dq0, trajectory.duration_s, robot.control_period_s, robot.integrator_substeps
    )
    rms = summarise(robot, controller, run, robot.control_period_s)["rms_joint_error_deg"]
    assert math.sqrt((rms[0] ** 2 + rms[1] ** 2) / 2) == pytest.approx(float(stated.group(1)), abs=1e-4)
