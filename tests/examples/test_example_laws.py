"""The two example laws of ``examples/laws/`` (written only against ``hil.laws``) through
``hil simulate --compare`` next to the papers' laws, and the CICESE one through ``hil demo`` in
lockstep over the in-process bus with the rig's encoders; their figures against the papers'."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from drivers.transport import socketcan_available
from hil.cli.demo import main as demo_main
from hil.cli.simulate import main as simulate_main

EXAMPLES = Path(__file__).resolve().parents[2] / "examples" / "laws"
CT = EXAMPLES / "computed-torque-cicese.toml"
IMPEDANCE = EXAMPLES / "impedance-scara.toml"


def simulate_compare(capsys: pytest.CaptureFixture[str], robot: str, controller: Path) -> dict[str, dict]:
    assert simulate_main(["--robot", robot, "--compare", "--controller", str(controller), "--json"]) == 0
    runs = json.loads(capsys.readouterr().out)["runs"]
    return {run["controller"]: run for run in runs}


def test_computed_torque_beats_the_papers_laws_in_steady_state_on_the_cicese_arm(capsys):
    runs = simulate_compare(capsys, "cicese", CT)
    assert list(runs)[:2] == ["pd-ff", "sfc-ff"] and list(runs)[-1] == "ct-pid"  # the papers' first, the file's last
    ct, pdff, sfc = runs["ct-pid"], runs["pd-ff"], runs["sfc-ff"]
    assert ct["start"] == "hanging" and ct["duration_s"] == 10.0
    for j in (0, 1):
        # t >= 5 s: below both papers' laws on both joints (0.030 / 0.015 deg here)
        assert ct["rms_joint_error_ss_deg"][j] < min(
            pdff["rms_joint_error_ss_deg"][j], sfc["rms_joint_error_ss_deg"][j]
        )
        assert ct["rms_joint_error_ss_deg"][j] < 0.05
        # overall, the 90° start dominates: the same order as the papers' laws (12.7 / 13.9 deg)
        assert ct["rms_joint_error_deg"][j] < 1.2 * max(pdff["rms_joint_error_deg"][j], sfc["rms_joint_error_deg"][j])
    assert ct["peak_torque_nm"] == [150.0, 15.0]  # it saturates on the way up from hanging, as both papers' laws
    assert ct["saturated_fraction"] < 0.05


def test_impedance_tracks_far_better_than_pd_mbt_on_the_scara(capsys):
    runs = simulate_compare(capsys, "scara", IMPEDANCE)
    assert list(runs)[-1] == "impedance"
    imp, mbt, pd = runs["impedance"], runs["pd-mbt"], runs["pd"]
    assert imp["max_error_m"] < 1e-4 < mbt["max_error_m"]  # 1.9e-5 m; paper 000: 6.0e-3 m for PD+MBT
    assert imp["rms_error_m"] < mbt["rms_error_m"] / 100
    assert max(imp["peak_torque_nm"]) < max(pd["peak_torque_nm"])  # ≈ 21 N·m, no more than the model needs
    assert imp["saturated_fraction"] == 0.0


@pytest.mark.skipif(socketcan_available("vcan0"), reason="this host has vcan0: the demo runs two processes")
def test_computed_torque_over_the_bus_with_the_rigs_encoders(capsys):
    """``hil demo`` in lockstep: what survives the quantised, differentiated encoders."""
    results = {}
    for controller in (str(CT), "sfc-ff"):
        assert demo_main(["--rig", "cicese", "--controller", controller, "--in-process", "--no-record", "--json"]) == 0
        result = json.loads(capsys.readouterr().out)
        assert result["stop_reason"] is None and result["cycles"] == 4000
        results[result["controller"]] = result
    ct, sfc = results["ct-pid"], results["sfc-ff"]
    assert ct["emulator"]["syncs"] == 4001  # one sample more: the user law's check on the start state
    for j in (0, 1):
        assert ct["rms_joint_error_ss_deg"][j] < sfc["rms_joint_error_ss_deg"][j]  # 0.11 / 0.03 vs 0.12 / 0.13 deg
    assert ct["rms_joint_error_ss_deg"][0] < 0.2 and ct["rms_joint_error_ss_deg"][1] < 0.1


@pytest.mark.skipif(socketcan_available("vcan0"), reason="this host has vcan0: the demo runs two processes")
def test_a_recorded_run_of_a_user_law_names_it_and_reports_the_controllers_figures(capsys, tmp_path):
    from hil.recording.reader import read_recording
    from hil.report.build import build_report

    assert (
        demo_main(
            [
                "--rig",
                "scara",
                "--controller",
                str(IMPEDANCE),
                "--in-process",
                "--duration",
                "1.0",
                "--out",
                str(tmp_path),
                "--json",
            ]
        )
        == 0
    )
    result = json.loads(capsys.readouterr().out.splitlines()[-1])
    (run,) = read_recording(result["recording"]).runs
    assert run.start is not None
    assert (run.start["controller"], run.start["law"]) == ("impedance", "impedance:impedance")
    assert run.start["law_origin"] == str(EXAMPLES / "impedance.py")
    assert run.start["params"] == {"stiffness_n_per_m": 10000.0, "damping_ns_per_m": 200.0, "mass_kg": 1.0}
    (report,) = build_report([result["recording"]]).runs
    assert report.controller == "impedance" and report.complete and not report.differences
    assert report.result is not None and report.result["max_error_m"] == result["max_error_m"] < 1e-4
