"""User laws on the loop: in lockstep over the in-process bus a user law runs as a built-in does
(the user ``pd`` gives the built-in ``pd``'s figures), and one that raises, returns the wrong
shape or NaN, or overruns its time budget stops the run safely (zero current, drives disabled)
with the law, the error and the cycle in the reason; one that fails on the start state is
refused before the drives are enabled. On the service: ``set-controller`` to and from a user
law is bumpless, and a start is refused with the reason."""

from __future__ import annotations

import importlib.util
import json
import re
from dataclasses import replace
from pathlib import Path

import pytest

from drivers.interface import DriveError
from hil.cli.demo import main as demo_main
from hil.control import load_controller
from hil.loop.session import cohosted_bus, plan_run, resolve_rig, run_in_process, run_plan

HERE = Path(__file__).resolve().parent
DURATION_S = 0.3


@pytest.fixture(autouse=True)
def samples_on_path(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.syspath_prepend(str(HERE))


def controller_file(directory: Path, law: str, params: str, name: str = "mine") -> Path:
    path = directory / f"{name}.toml"
    path.write_text(f'name = "{name}"\nlaw = "{law}"\nrobot = "scara"\n\n[params]\nkp_n_per_m = 20000.0\n{params}\n')
    return path


def machine_free(result: dict) -> dict:
    return {
        k: v
        for k, v in result.items()
        if k not in ("wall_s", "compute_us_median", "rss_mb_start", "rss_mb_end", "emulator", "controller")
        and "_us_" not in k
        and not k.startswith("deadline")
    }


def test_the_user_pd_in_lockstep_gives_the_built_in_pds_figures(tmp_path):
    user, _, emulator = run_in_process(
        plan_run(resolve_rig("scara"), str(controller_file(tmp_path, "user_law_samples:pd", "")), None, DURATION_S)
    )
    built_in, _, _ = run_in_process(plan_run(resolve_rig("scara"), "pd", None, DURATION_S))
    assert user["stop_reason"] is None and user["controller"] == "mine"
    assert emulator["syncs"] == user["cycles"] + 1  # the one sample of the start check
    assert machine_free(user) == machine_free(built_in)  # the arm at rest on the SCARA's horizontal plane


@pytest.mark.parametrize(
    "how, kind, reason",
    [
        (
            1,
            "law-error",
            r"control law stopped at t = 0\.1000 s \(cycle 100\): law 'user_law_samples:misbehaving' of "
            r"controller 'mine' raised ZeroDivisionError: gain schedule divided by zero",
        ),
        (
            2,
            "law-error",
            r"\(cycle 100\): law 'user_law_samples:misbehaving' of controller 'mine' returned tau of 3 values",
        ),
        (3, "non-finite-torque", r"control law returned torque \(nan, .*\) at t = 0\.1000 s \(cycle 100\)"),
        (
            4,
            "law-overrun",
            r"control law 'mine' over its time budget at t = 0\.1020 s \(cycle 102\): \d+ µs > 500 µs, "
            r"3 evaluations in a row",
        ),
    ],
)
def test_a_misbehaving_user_law_stops_the_run_safely_with_the_reason(tmp_path, how, kind, reason):
    # the law's memory counts the run's evaluations (each run, and the start check, from the initial 0)
    path = controller_file(tmp_path, "user_law_samples:misbehaving", f"fail_at_cycle = 100\nhow = {how}")
    result, outcome, emulator = run_in_process(plan_run(resolve_rig("scara"), str(path), None, DURATION_S))
    assert outcome.ended == "safe-stop" and outcome.stop_kind == kind
    assert re.search(reason, result["stop_reason"]), result["stop_reason"]
    stopped_at = outcome.stop_cycle  # the stop's cycle is a field: the reason names the same one
    assert stopped_at is not None and f"(cycle {stopped_at})" in result["stop_reason"]
    assert result["cycles"] == stopped_at  # nothing of the offending cycle was sent or recorded
    assert [d["state"] for d in emulator["drives"]] == ["disabled", "disabled"]
    assert [d["current_a"] for d in emulator["drives"]] == [0.0, 0.0]
    assert outcome.time_to_safe is not None and outcome.time_to_safe["zeroed_ns"] is not None


def test_a_law_that_fails_on_the_start_state_never_enables_the_drives(tmp_path):
    path = controller_file(tmp_path, "user_law_samples:misbehaving", "how = 5")
    plan = plan_run(resolve_rig("scara"), str(path), None, DURATION_S)
    rig, bus, emulator_bus = cohosted_bus(plan.rig, plan.robot, plan.trajectory, plan.start)
    try:
        with pytest.raises(
            DriveError,
            match=r"start refused: controller 'mine' on the start state q = \(.*\) rad: law "
            r"'user_law_samples:misbehaving' of controller 'mine' raised RuntimeError: "
            r"no good at rest",
        ):
            run_plan(replace(plan, rig=rig), bus)
        summary = bus.emulator.summary()
    finally:
        bus.shutdown()
        emulator_bus.shutdown()
    assert summary["syncs"] == 1 and [d["state"] for d in summary["drives"]] == ["disabled", "disabled"]


def test_hil_demo_prints_the_safe_stop_of_a_user_law(tmp_path, capsys):
    path = controller_file(tmp_path, "user_law_samples:misbehaving", "fail_at_cycle = 50\nhow = 1")
    assert (
        demo_main(
            ["--rig", "scara", "--in-process", "--no-record", "--json", "--duration", "0.2", "--controller", str(path)]
        )
        == 1
    )
    captured = capsys.readouterr()
    result = json.loads(captured.out)
    assert result["cycles"] == 50 and result["controller"] == "mine"
    assert captured.err.splitlines()[-1] == (
        "hil demo: safe stop: control law stopped at t = 0.0500 s (cycle 50): law 'user_law_samples:misbehaving' of "
        "controller 'mine' raised ZeroDivisionError: gain schedule divided by zero"
    )


# -- the service ---------------------------------------------------------------------------------------


def _service_helpers():
    """:class:`Service` and :func:`check_bumpless` of ``tests/service/test_service_zenoh.py``."""
    path = HERE.parent / "service" / "test_service_zenoh.py"
    spec = importlib.util.spec_from_file_location("_service_zenoh_helpers", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_set_controller_to_and_from_a_user_law_is_bumpless(tmp_path, hub_session, client_session):
    helpers = _service_helpers()
    svc = helpers.Service(hub_session, client_session, "scara", helpers.LONG_S, ideal_sensors=True)
    try:
        svc.wait("the first status", lambda: svc.status)
        user_path = controller_file(tmp_path, "user_law_samples:pd", "kd_ns_per_m = 150.0", name="user-pd")
        first, user = svc.service.controller, load_controller(user_path, svc.robot)
        svc.start_and_wait_running()
        svc.wait("cycle 150", lambda: svc.state and svc.state[-1]["cycle"] >= 150)
        reply = svc.cmd("set-controller", json.dumps({"controller": str(user_path)}))
        assert reply["ok"] and reply["mode"] == "running" and reply["gains"] == {}, reply
        switched = helpers.check_bumpless(svc, first, user, reply)
        start = svc.events_of("run-start")[0]["data"]
        assert "law" not in start  # the rig's built-in law
        config = svc.config()
        assert (config["controller"], config["law"]) == ("user-pd", "user_law_samples:pd")
        assert config["params"] == {"kp_n_per_m": 20000.0, "kd_ns_per_m": 150.0}
        back = load_controller("pd-mbt", svc.robot)
        svc.wait("the user law's cycles", lambda: svc.state[-1]["cycle"] >= switched["switch_cycle"] + 200)
        reply = svc.cmd("set-controller", b'{"controller": "pd-mbt"}')
        assert reply["ok"], reply
        helpers.check_bumpless(svc, user, back, reply)
        assert "law" not in svc.config()
    finally:
        svc.close()


def test_the_service_refuses_a_start_whose_law_fails_on_the_start_state(tmp_path, hub_session, client_session):
    helpers = _service_helpers()
    svc = helpers.Service(hub_session, client_session, "scara", 1.0)
    try:
        svc.wait("the first status", lambda: svc.status)
        path = controller_file(tmp_path, "user_law_samples:misbehaving", "how = 5")
        reply = svc.cmd("start", json.dumps({"controller": str(path)}))
        assert not reply["ok"] and reply["mode"] == "idle", reply
        assert reply["reason"].startswith("cannot start: start refused: controller 'mine' on the start state")
        assert reply["reason"].endswith("raised RuntimeError: no good at rest")
        assert helpers.drive_states(svc.wait_drives("disabled")) == ["disabled", "disabled"]
    finally:
        svc.close()
