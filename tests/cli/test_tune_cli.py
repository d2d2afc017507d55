"""``hil tune`` end to end on tiny searches (pd-ff on the CICESE arm, 0.5-s runs): the written
controller file loads and simulates to the objective the search saw, ``--json`` is one document,
``--resume`` equals an uninterrupted run, local processes and a Dask cluster on loopback give the
in-process result, and bad input is one line with exit 2."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from hil.cli import main
from hil.control import load_controller
from hil.run.record import summarise
from hil.run.start import start_state
from hil.sim.simulate import simulate
from hil.trajectories import load_trajectory
from hil_common import CONFIG_DIR
from hil_common.robots import load_robot

PD_SPACE = str(CONFIG_DIR / "tune" / "pd-ff-cicese.toml")
PNG = b"\x89PNG\r\n\x1a\n"


def _tune(tmp_path: Path, capsys: pytest.CaptureFixture[str], out: str, *extra: str) -> dict:
    argv = [
        "tune",
        "--robot",
        "cicese",
        "--controller",
        "pd-ff",
        "--space",
        PD_SPACE,
        "--duration",
        "0.5",
        "--population",
        "4",
        "--generations",
        "3",
        "--seed",
        "7",
        "--json",
        "--quiet",
        "--out",
        str(tmp_path / out),
        *extra,
    ]
    status = main(argv)
    stdout, stderr = capsys.readouterr()
    assert status == 0, stderr
    return json.loads(stdout)  # one JSON document and nothing else


def _searched(payload: dict) -> tuple:
    """What must agree between two runs of the same search (not wall time or the executor)."""
    return (
        [p["tuned"] for p in payload["parameters"]],
        payload["tuned"]["objectives"],
        payload["front"],
        payload["history"],
    )


def test_the_tuned_file_is_a_controller_that_simulates_to_its_objective(tmp_path, capsys):
    payload = _tune(tmp_path, capsys, "a")
    assert payload["algorithm"] == "GA" and payload["evaluations"] == 12 and len(payload["history"]) == 3
    assert payload["executor"] == "in-process"
    tuned = Path(payload["files"]["controller"])
    assert tuned.name == "pd-ff-tuned.toml" and tuned.read_text().startswith("# Tuned by hil tune from pd-ff")
    robot = load_robot("cicese")
    controller = load_controller(tuned, robot)  # what --controller does
    assert controller.name == "pd-ff-tuned"
    assert list(controller.params.kp_nm_per_rad) == [
        payload["parameters"][0]["tuned"],
        payload["parameters"][1]["tuned"],
    ]
    trajectory = load_trajectory(robot.trajectory, 0.5)
    q0, dq0 = start_state(robot.arm, trajectory, "hanging")
    run = simulate(robot, controller, trajectory, q0, dq0, 0.5, robot.control_period_s, robot.integrator_substeps)
    rms = summarise(robot, controller, run, robot.control_period_s)["rms_joint_error_deg"]
    assert ((rms[0] ** 2 + rms[1] ** 2) / 2) ** 0.5 == pytest.approx(payload["tuned"]["objectives"][0], rel=1e-12)
    assert payload["tuned"]["objectives"][0] <= min(g["best"][0] for g in payload["history"])
    for name in ("convergence",):
        assert Path(payload["files"][name]).read_bytes()[:8] == PNG
    assert json.loads(Path(payload["files"]["result"]).read_text())["front"] == payload["front"]


def test_a_resumed_run_equals_an_uninterrupted_one(tmp_path, capsys):
    whole = _tune(tmp_path, capsys, "whole")
    _tune(tmp_path, capsys, "part", "--generations", "1")
    resumed = _tune(tmp_path, capsys, "part", "--resume", str(tmp_path / "part" / "checkpoint.pkl"))
    assert resumed["resumed_from_generation"] == 1
    assert _searched(resumed) == _searched(whole)


def test_local_processes_give_the_in_process_result(tmp_path, capsys):
    local = _tune(tmp_path, capsys, "one")
    pooled = _tune(tmp_path, capsys, "two", "--workers", "2")
    assert pooled["executor"] == "processes:2"
    assert _searched(pooled) == _searched(local)


def test_a_dask_cluster_on_loopback_gives_the_local_result(tmp_path, capsys):
    distributed = pytest.importorskip("distributed")
    local = _tune(tmp_path, capsys, "local")
    with distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        scheduler_port=0,
        dashboard_address=None,
        protocol="tcp",
    ) as cluster:
        address = cluster.scheduler_address
        assert address.startswith("tcp://127.0.0.1:")
        remote = _tune(tmp_path, capsys, "dask", "--dask", address)
    assert remote["executor"] == f"dask:{address} (2 workers)"
    assert _searched(remote) == _searched(local)


def test_a_large_population_is_evaluated_vectorised_and_its_file_agrees(tmp_path, capsys):
    from hil.tune.evaluate import VECTORISE_FROM

    payload = _tune(
        tmp_path, capsys, "big", "--population", str(VECTORISE_FROM), "--generations", "1", "--duration", "0.1"
    )
    assert payload["evaluations"] == VECTORISE_FROM
    # searched vectorised, the written file re-simulated by the scalar simulate: 1e-9 (hil.sim.batch)
    assert payload["tuned"]["rerun_objectives"][0] == pytest.approx(payload["tuned"]["objectives"][0], rel=1e-9)


def test_two_objectives_give_a_front_and_its_figure(tmp_path, capsys):
    payload = _tune(tmp_path, capsys, "front", "--objective", "rms_error", "--objective", "torque_variation")
    assert payload["algorithm"] == "NSGA-II" and len(payload["front"]) >= 1
    assert [o["name"] for o in payload["objectives"]] == ["rms_error", "torque_variation"]
    assert [o["unit"] for o in payload["objectives"]] == ["deg", "N·m"]
    assert Path(payload["files"]["pareto"]).read_bytes()[:8] == PNG


def test_the_text_output_names_the_files(tmp_path, capsys):
    status = main(
        [
            "tune",
            "--robot",
            "cicese",
            "--controller",
            "pd-ff",
            "--space",
            PD_SPACE,
            "--duration",
            "0.25",
            "--population",
            "2",
            "--generations",
            "1",
            "--out",
            str(tmp_path),
        ]
    )
    out, err = capsys.readouterr()
    assert status == 0, err
    assert "gains.kp_nm_per_rad[0]" in out and f"controller: {tmp_path / 'pd-ff-tuned.toml'}" in out
    assert "hil tune" in err and "1/1" in err  # the progress bar, on stderr


def _space(tmp_path: Path, text: str) -> str:
    path = tmp_path / "space.toml"
    path.write_text(text)
    return str(path)


BASE = ["tune", "--robot", "cicese", "--controller", "pd-ff", "--duration", "0.5", "--quiet"]


@pytest.mark.parametrize(
    ("extra", "space", "words"),
    [
        (["--objective", "speed"], None, ("--objective", "unknown objective 'speed'", "rms_error")),
        (
            [],
            '[parameters]\n"gains.kp_nm_per_rad[0]" = [50.0, 10.0]\n',
            ("space.toml: parameters.gains.kp_nm_per_rad[0]", "min 50 > max 10"),
        ),
        (
            [],
            '[parameters]\n"gains.kp_nm_per_rad[5]" = [1.0, 10.0]\n',
            ("gains.kp_nm_per_rad[5] is not in the controller file",),
        ),
        ([], '[parameters]\n"gains.ki" = [1.0, 10.0]\n', ("gains.ki is not in the controller file", "pd-ff.toml")),
        (["--population", "0"], None, ("--population", "2..10000", "'0'")),
        (["--generations", "0"], None, ("--generations", "1..10000", "'0'")),
        ([], "[parameters\n", ("space.toml", "invalid TOML")),
        (
            [],
            'objectives = ["ss_rms_error"]\n[parameters]\n"gains.kp_nm_per_rad[0]" = [1.0, 10.0]\n',
            ("space.toml: objectives", "longer than 5 s"),
        ),
        (["--objective", "peak_torque", "--objective", "peak_torque"], None, ("--objective", "named twice")),
        (["--dask", "127.0.0.1:8786"], None, ("--dask", "tcp://HOST:PORT")),
        (["--dask", "tcp://127.0.0.1:8786", "--workers", "2"], None, ("--dask and --workers",)),
        (["--trajectory", "bertol-wave"], None, ("joint space", "operational space")),
        (["--resume", "{tmp}/space.toml"], None, ("--resume", "not a hil tune checkpoint")),
    ],
)
def test_bad_input_is_one_line_with_exit_2(tmp_path, capsys, extra, space, words):
    space_file = _space(
        tmp_path, space if space is not None else '[parameters]\n"gains.kp_nm_per_rad[0]" = [1.0, 10.0]\n'
    )
    argv = [
        *BASE,
        "--space",
        space_file,
        "--out",
        str(tmp_path / "out"),
        *[e.replace("{tmp}", str(tmp_path)) for e in extra],
    ]
    status = main(argv)
    out, err = capsys.readouterr()
    assert status == 2, err
    assert out == "" and len(err.splitlines()) == 1 and err.startswith("hil tune"), err
    for word in words:
        assert word in err, err


def test_an_unreadable_space_file_is_one_line_with_exit_2(tmp_path, capsys):
    space = tmp_path / "locked.toml"
    space.write_bytes(b"\xff\xfe not utf-8")
    status = main([*BASE, "--space", str(space)])
    _, err = capsys.readouterr()
    assert status == 2 and "locked.toml" in err and "not UTF-8" in err and len(err.splitlines()) == 1, err
    status = main([*BASE, "--space", str(tmp_path / "none.toml")])
    _, err = capsys.readouterr()
    assert status == 2 and "--space" in err and "no such file" in err, err


def test_a_dask_address_where_no_scheduler_listens_is_refused(tmp_path, capsys, monkeypatch):
    from hil.host.ports import free_tcp_port
    from hil.tune import executors

    monkeypatch.setattr(executors, "DASK_CONNECT_TIMEOUT_S", 2.0)
    port = free_tcp_port()
    status = main([*BASE, "--space", PD_SPACE, "--out", str(tmp_path), "--dask", f"tcp://127.0.0.1:{port}"])
    _, err = capsys.readouterr()
    assert status == 2 and f"--dask tcp://127.0.0.1:{port}: no Dask scheduler answers" in err, err
    assert len(err.splitlines()) == 1, err
