"""User laws (:mod:`hil.laws`, :mod:`hil.control.user_laws`): found by ``module:factory`` or an
entry point, their parameters read and checked from the controller file, their failures turned
into one-line errors, and every CLI that takes ``--controller`` refusing a bad one with exit 2."""

from __future__ import annotations

import math
import textwrap
from pathlib import Path

import numpy as np
import pytest

from hil.control import load_controller
from hil.control.base import Controller, NonFiniteInputError
from hil.control.operational import PdParams, pd_law
from hil.control.user_laws import UserController, budget_ns, law_summary
from hil.laws import LawError, Parameter, Params, RobotModel
from hil.run.record import summarise
from hil.run.start import start_state
from hil.sim.simulate import simulate
from hil.trajectories import Reference, load_trajectory
from hil_common.config import ConfigError
from hil_common.robots import load_robot

HERE = Path(__file__).resolve().parent


@pytest.fixture(autouse=True)
def samples_on_path(monkeypatch: pytest.MonkeyPatch) -> None:
    """``user_law_samples`` importable, as an installed module would be."""
    monkeypatch.syspath_prepend(str(HERE))


def controller_file(
    directory: Path,
    law: str,
    params: str = "kp_n_per_m = 20000.0",
    robot: str = "scara",
    extra: str = "",
    name: str = "mine",
) -> Path:
    path = directory / f"{name}.toml"
    path.write_text(f'name = "{name}"\nlaw = "{law}"\nrobot = "{robot}"\n{extra}\n[params]\n{params}\n')
    return path


# -- loading ---------------------------------------------------------------------------------------


def test_a_decorated_law_binds_like_a_built_in_and_gives_its_torques_to_the_bit(tmp_path, scara):
    controller = load_controller(controller_file(tmp_path, "user_law_samples:pd"), scara)
    assert isinstance(controller, UserController) and isinstance(controller, Controller)
    assert (controller.name, controller.space, controller.robot) == ("mine", "operational", "scara")
    assert controller.params.kp_n_per_m == 20000.0 and controller.params.kd_ns_per_m == 200.0  # the default
    assert controller.params.names == ("kp_n_per_m", "kd_ns_per_m")
    assert isinstance(controller.params.robot, RobotModel) and controller.params.robot.name == "scara"
    assert controller.law_ref == "user_law_samples:pd" and controller.origin.endswith("user_law_samples.py")
    built_in = PdParams(arm=scara.arm, kp_n_per_m=20000.0, kd_ns_per_m=200.0)
    trajectory = load_trajectory(scara.trajectory)
    for t in (0.0, 3.3, 12.7):
        ref = trajectory.sample(t)
        q = scara.arm.inverse_kinematics(ref.pos)
        q, dq = (q[0] + 0.01, q[1] - 0.02), (0.3, -0.2)
        tau, memory = controller.torque(q, dq, ref, controller.initial_memory())
        assert tau == pd_law(q, dq, ref, built_in, None)[0] and memory == 1


def test_params_are_read_only_and_say_which_name_is_unknown(tmp_path, scara):
    params = load_controller(controller_file(tmp_path, "user_law_samples:pd"), scara).params
    with pytest.raises(AttributeError, match="read-only"):
        params.kp_n_per_m = 1.0
    with pytest.raises(AttributeError, match="no parameter 'ki'"):
        params.ki  # noqa: B018
    assert params.as_dict() == {"kp_n_per_m": 20000.0, "kd_ns_per_m": 200.0}


def test_a_factory_gets_the_robot_model(tmp_path, cicese):
    path = controller_file(tmp_path, "user_law_samples:factory", "scale = 0.25", robot="cicese")
    controller = load_controller(path, cicese)
    assert controller.params.scale == 0.25 and controller.params.offset_nm == 0.0
    assert controller.definition is not None
    assert controller.definition.parameters[1].highs == (15.0,)  # the robot's joint-2 limit
    bad = controller_file(tmp_path, "user_law_samples:factory", "offset_nm = 16.0", robot="cicese")
    with pytest.raises(ConfigError, match=r"params\.offset_nm: must be in \[-15, 15\] N·m, got 16\.0"):
        load_controller(bad, cicese)


def test_the_robot_model_is_the_robot_files_arm(scara, cicese):
    for robot in (scara, cicese):
        model = RobotModel.of(robot)
        q, dq = (0.4, -1.1), (0.7, -0.3)
        assert model.name == robot.name and model.torque_limit_nm == robot.torque_limit_nm
        assert model.link_length_m == robot.arm.link_length_m and model.control_period_s == robot.control_period_s
        assert model.inertia(q) == robot.arm.inertia(q) and model.coriolis(q, dq) == robot.arm.coriolis(q, dq)
        assert model.gravity(q) == robot.arm.gravity(q) and model.friction(dq) == robot.arm.friction(dq)
        assert model.jacobian(q) == robot.arm.jacobian(q)
        assert model.forward_kinematics(q) == robot.arm.forward_kinematics(q)
        # the model's own equation of motion holds: M q̈ + C q̇ + f + g = τ
        tau = (3.0, -1.0)
        qdd = model.forward_dynamics(q, dq, tau)
        (m11, m12), (m21, m22) = model.inertia(q)
        (c11, c12), (c21, c22) = model.coriolis(q, dq)
        f, g = model.friction(dq), model.gravity(q)
        assert m11 * qdd[0] + m12 * qdd[1] + c11 * dq[0] + c12 * dq[1] + f[0] + g[0] == pytest.approx(tau[0])
        assert m21 * qdd[0] + m22 * qdd[1] + c21 * dq[0] + c22 * dq[1] + f[1] + g[1] == pytest.approx(tau[1])
    assert RobotModel.of(cicese).gravity((0.5, 0.5)) != (0.0, 0.0) and RobotModel.of(scara).gravity((0.5, 0.5)) == (
        0.0,
        0.0,
    )


def test_a_module_next_to_the_controller_file_is_found_first(tmp_path, cicese):
    (tmp_path / "lab_law_next_to_file.py").write_text(
        textwrap.dedent("""
        from hil.laws import Parameter, law

        @law(space="joint", parameters=[Parameter("k", "N·m", -5, 5)])
        def constant(q, dq, ref, params, memory):
            return (params.k, -params.k), memory
    """)
    )
    path = controller_file(tmp_path, "lab_law_next_to_file:constant", "k = 2.0", robot="cicese")
    controller = load_controller(path, cicese)
    assert controller.torque((0.0, 0.0), (0.0, 0.0), Reference((0, 0), (0, 0), (0, 0)))[0] == (2.0, -2.0)
    assert Path(controller.origin) == tmp_path / "lab_law_next_to_file.py"
    assert str(tmp_path) not in __import__("sys").path  # only while importing
    # another directory's module of the same name is refused, not silently mixed up
    other = tmp_path / "other"
    other.mkdir()
    (other / "lab_law_next_to_file.py").write_text((tmp_path / "lab_law_next_to_file.py").read_text())
    with pytest.raises(ConfigError, match="already imported from"):
        load_controller(controller_file(other, "lab_law_next_to_file:constant", "k = 2.0", robot="cicese"), cicese)


def test_an_entry_point_of_group_hil_laws_names_a_law(tmp_path, monkeypatch, cicese):
    """A tiny installed distribution: a module and a dist-info with an entry_points.txt."""
    site = tmp_path / "site"
    (site / "lab_laws_pkg").mkdir(parents=True)
    (site / "lab_laws_pkg" / "__init__.py").write_text(
        textwrap.dedent("""
        from hil.laws import Parameter, law

        @law(space="joint", parameters=[Parameter("k", "N·m", 0, 5, default=1.0)])
        def push(q, dq, ref, params, memory):
            return (params.k, 0.0), memory
    """)
    )
    info = site / "lab_laws-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: lab-laws\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text("[hil.laws]\nlab-push = lab_laws_pkg:push\n")
    monkeypatch.syspath_prepend(str(site))
    controller = load_controller(controller_file(tmp_path, "lab-push", "k = 3.0", robot="cicese"), cicese)
    assert controller.torque((0.0, 0.0), (0.0, 0.0), Reference((0, 0), (0, 0), (0, 0)))[0] == (3.0, 0.0)
    assert controller.origin == "entry point lab-push = lab_laws_pkg:push"
    with pytest.raises(ConfigError, match="no built-in law and no 'hil.laws' entry point named 'lab-pull'"):
        load_controller(controller_file(tmp_path, "lab-pull", "k = 3.0", robot="cicese"), cicese)


BAD_FILES = [
    ("no_such_module_xyz:law", "kp_n_per_m = 1.0", "law: no module 'no_such_module_xyz'"),
    ("user_law_samples:nope", "kp_n_per_m = 1.0", "law: module 'user_law_samples' .* has no attribute 'nope'"),
    ("user_law_samples:no_parameters", "", "law: law 'user_law_samples:no_parameters' declares no parameters"),
    ("user_law_samples:not_a_law", "", "law: factory 'user_law_samples:not_a_law' returned a dict, not a hil.laws.Law"),
    ("user_law_samples:NOT_CALLABLE", "", "law: 'user_law_samples:NOT_CALLABLE' is a int, not a hil.laws.Law"),
    ("user law samples", "", "law: no built-in law and no 'hil.laws' entry point"),
    ("user-law:pd", "", "law: expected module:attribute"),
    ("user_law_samples:pd", "kp_n_per_m = -1.0", r"params\.kp_n_per_m: must be in \[0, 1e\+06\] N/m, got -1\.0"),
    ("user_law_samples:pd", "kp_n_per_m = nan", r"params\.kp_n_per_m: expected a finite number"),
    ("user_law_samples:pd", "kp_n_per_m = [1.0, 2.0]", r"params\.kp_n_per_m: expected a number"),
    (
        "user_law_samples:pd",
        "kd_ns_per_m = 1.0",
        r"params\.kp_n_per_m: missing key: law 'user_law_samples:pd' needs "
        r"kp_n_per_m: a number in \[0, 1e\+06\] N/m, required",
    ),
    ("user_law_samples:pd", "kp_n_per_m = 1.0\nki = 2.0", r"params\.ki: unknown key"),
    ("user_law_samples:integrating", "gain = [1.0, 2.0, 3.0]", r"params\.gain: expected 2 numbers, got 3"),
    (
        "user_law_samples:integrating",
        "gain = [1.0, 20.0]",
        r"params\.gain\[1\]: must be in \[0, 10\] N·m/rad, got 20\.0",
    ),
]


@pytest.mark.parametrize("law, params, message", BAD_FILES)
def test_a_bad_law_or_parameter_names_the_file_and_the_key(tmp_path, scara, law, params, message):
    robot = load_robot("cicese") if "integrating" in law else scara
    path = controller_file(tmp_path, law, params, robot=robot.name)
    with pytest.raises(ConfigError, match=message) as caught:
        load_controller(path, robot)
    assert str(caught.value).startswith(f"{path}: ") and "\n" not in str(caught.value)


def test_a_module_that_fails_to_import_is_the_files_error(tmp_path, cicese):
    (tmp_path / "broken_lab_law.py").write_text("import no_such_dependency_xyz\n")
    with pytest.raises(
        ConfigError,
        match="law: importing module 'broken_lab_law' failed: ModuleNotFoundError: "
        "No module named 'no_such_dependency_xyz'",
    ):
        load_controller(controller_file(tmp_path, "broken_lab_law:x", robot="cicese"), cicese)
    (tmp_path / "syntax_lab_law.py").write_text("def (:\n")
    with pytest.raises(ConfigError, match="law: importing module 'syntax_lab_law' failed: SyntaxError"):
        load_controller(controller_file(tmp_path, "syntax_lab_law:x", robot="cicese"), cicese)


def test_a_user_law_for_another_robot_is_a_pairing_error(tmp_path, cicese):
    from hil.control import PairingError

    with pytest.raises(PairingError, match="has gains for robot 'scara', not 'cicese'"):
        load_controller(controller_file(tmp_path, "user_law_samples:pd"), cicese)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(name="robot", unit="", low=0, high=1), "not usable"),
        (dict(name="2k", unit="", low=0, high=1), "not usable"),
        (dict(name="k", unit="", low=1, high=0), "not an interval"),
        (dict(name="k", unit="", low=0, high=1, default=2.0), "outside"),
        (dict(name="k", unit="", low=0, high=1, default=(0.5, 0.5)), "must be a number"),
        (dict(name="k", unit="", low=0, high=1, default=(0.5, 0.5, 0.5), per_joint=True), "expected one number or two"),
    ],
)
def test_a_declaration_that_cannot_be_checked_is_refused_when_made(kwargs, message):
    with pytest.raises(ValueError, match=message):
        Parameter(**kwargs)


# -- the guard and the memory ----------------------------------------------------------------------


@pytest.mark.parametrize(
    "how, message",
    [
        (1, "raised ZeroDivisionError: gain schedule divided by zero"),
        (2, r"returned tau of 3 values \(tuple\); expected \(tau, memory\) with tau two joint torques"),
    ],
)
def test_a_failing_step_is_a_law_error_naming_the_law(tmp_path, scara, how, message):
    path = controller_file(
        tmp_path, "user_law_samples:misbehaving", f"kp_n_per_m = 1.0\nfail_at_cycle = 0\nhow = {how}"
    )
    controller = load_controller(path, scara)
    ref = Reference((0.3, 0.2), (0.0, 0.0), (0.0, 0.0))
    with pytest.raises(LawError, match=f"law 'user_law_samples:misbehaving' of controller 'mine' {message}"):
        controller.torque((1.0, -1.0), (0.0, 0.0), ref, 0)
    with pytest.raises(NonFiniteInputError):  # the inputs are checked as the built-in laws check theirs
        controller.torque((1.0, math.inf), (0.0, 0.0), ref, 0)


def test_numpy_torques_come_back_as_two_floats(tmp_path, cicese):
    (tmp_path / "numpy_lab_law.py").write_text(
        textwrap.dedent("""
        import numpy as np
        from hil.laws import Parameter, law

        @law(space="joint", parameters=[Parameter("k", "", 0, 5)])
        def arr(q, dq, ref, params, memory):
            return np.array([params.k, 2 * params.k]), memory
    """)
    )
    controller = load_controller(controller_file(tmp_path, "numpy_lab_law:arr", "k = 1.5", robot="cicese"), cicese)
    tau, _ = controller.torque((0.0, 0.0), (0.0, 0.0), Reference((0, 0), (0, 0), (0, 0)))
    assert tau == (1.5, 3.0) and all(type(v) is float for v in tau)


def test_each_run_starts_from_a_fresh_copy_of_the_initial_memory(tmp_path, cicese):
    controller = load_controller(
        controller_file(tmp_path, "user_law_samples:integrating", "gain = [0.5, 1.0]", robot="cicese"), cicese
    )
    trajectory = load_trajectory(cicese.trajectory, 0.5)
    q0, dq0 = start_state(cicese.arm, trajectory, "hanging")
    first = summarise(cicese, controller, simulate(cicese, controller, trajectory, q0, dq0, 0.5, 0.0025, 4), 0.0025)
    second = summarise(cicese, controller, simulate(cicese, controller, trajectory, q0, dq0, 0.5, 0.0025, 4), 0.0025)
    assert controller.memory0 == [0.0, 0.0] and controller.initial_memory() is not controller.memory0
    assert first["rms_joint_error_deg"] == second["rms_joint_error_deg"]
    assert first["peak_torque_nm"][1] > 5.0  # the integral did build up (and so would have leaked)


def test_budget_and_summary_are_for_user_laws_only(tmp_path, scara):
    built_in = load_controller("pd", scara)
    assert type(built_in) is Controller and budget_ns(built_in, 0.001) is None and law_summary(built_in) == {}
    user = load_controller(controller_file(tmp_path, "user_law_samples:pd"), scara)
    assert budget_ns(user, 0.001) == 500_000  # half the period
    timed = load_controller(controller_file(tmp_path, "user_law_samples:pd", extra="budget_s = 0.0002"), scara)
    assert budget_ns(timed, 0.001) == 200_000
    summary = law_summary(user)
    assert summary["law"] == "user_law_samples:pd" and summary["params"] == {
        "kp_n_per_m": 20000.0,
        "kd_ns_per_m": 200.0,
    }
    with pytest.raises(ConfigError, match="budget_s: must be positive"):
        load_controller(controller_file(tmp_path, "user_law_samples:pd", extra="budget_s = 0.0"), scara)


def test_params_repr_and_iteration():
    robot = RobotModel.of(load_robot("scara"))
    params = Params(robot, {"k": 1.0, "v": (1.0, 2.0)})
    assert list(params) == ["k", "v"] and "robot scara" in repr(params)
    assert np.allclose(params.v, (1.0, 2.0))


# -- every CLI that takes --controller refuses a bad one in one line, exit 2 -------------------------


def _main(name: str):
    import importlib

    return importlib.import_module(f"hil.cli.{name}").main


@pytest.mark.parametrize(
    "cli, argv",
    [
        ("simulate", ["--robot", "scara"]),
        ("run", ["--rig", "scara", "--can", "virtual:no-such"]),
        ("demo", ["--rig", "scara", "--in-process", "--no-record"]),
        ("serve", ["--rig", "scara", "--in-process"]),
        ("bench", ["controllers", "--no-write", "--batches", "1", "--cases", "1"]),
    ],
)
@pytest.mark.parametrize(
    "law, params, key",
    [
        ("no_such_module_xyz:law", "kp_n_per_m = 1.0", "law: no module 'no_such_module_xyz'"),
        ("user_law_samples:no_parameters", "", "law: law 'user_law_samples:no_parameters' declares no parameters"),
        ("user_law_samples:pd", "kp_n_per_m = 2e6", "params.kp_n_per_m: must be in [0, 1e+06] N/m"),
    ],
)
def test_every_cli_with_a_controller_refuses_a_bad_user_law_in_one_line(tmp_path, capsys, cli, argv, law, params, key):
    path = controller_file(tmp_path, law, params)
    status = _main(cli)([*argv, "--controller", str(path)])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2, err
    assert err[-1].startswith(f"hil {cli}: error: {path}: ") and key in err[-1], err
    assert "Traceback" not in "\n".join(err)


def test_hil_simulate_names_the_cycle_where_a_user_law_raised(tmp_path, capsys):
    path = controller_file(
        tmp_path, "user_law_samples:misbehaving", "kp_n_per_m = 20000.0\nfail_at_cycle = 100\nhow = 1"
    )
    status = _main("simulate")(["--robot", "scara", "--duration", "0.5", "--controller", str(path)])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 1 and len(err) == 1, err
    assert "(cycle 100)" in err[0] and "raised ZeroDivisionError: gain schedule divided by zero" in err[0], err
