"""The report of a recording: the papers' figures computed from the recorded samples equal the
controller's own result for real loop runs (operational SCARA, joint-space CICESE); a sample
that differs is flagged; cut files give a partial report; plots are written."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hil.loop.controller_loop import LoopOutcome
from hil.loop.session import RunPlan, plan_run, resolve_rig, run_in_process
from hil.recording.reader import read_recording
from hil.recording.synthetic import run_end_event, run_samples, run_start_event, write_run
from hil.recording.writer import RecordingWriter
from hil.report.build import build_report, render_text, report_json
from hil.report.runs import COMPARED_KEYS, same
from hil.telemetry import state
from hil.telemetry.keys import RigKeys

HOLD = 300


@dataclass(frozen=True)
class RealRun:
    plan: RunPlan
    result: dict[str, Any]
    outcome: LoopOutcome


def _real_run(rig: str, duration_s: float) -> RealRun:
    plan = plan_run(resolve_rig(rig), duration_s=duration_s)
    result, outcome, _ = run_in_process(plan)
    assert outcome.stop_reason is None
    return RealRun(plan, json.loads(json.dumps(result)), outcome)


@pytest.fixture(scope="module")
def scara() -> RealRun:
    return _real_run("scara", 2.0)


@pytest.fixture(scope="module")
def cicese() -> RealRun:
    return _real_run("cicese", 6.0)  # past t = 5 s: paper 001's steady state has samples


def _record(path: Path, real: RealRun, **kwargs: Any) -> Path:
    with RecordingWriter(path) as writer:
        write_run(writer, real.plan, real.result, real.outcome, hold_cycles=HOLD, **kwargs)
    return path


def test_scara_figures_equal_the_controllers_result(tmp_path, scara):
    report = build_report([_record(tmp_path / "scara.mcap", scara)])
    (run,) = report.runs
    assert run.space == "operational" and run.controller == scara.plan.controller.name
    assert run.complete and not run.differences and not report.mismatches
    assert run.result is not None
    for key in ("max_error_m", "rms_error_m", "var_error_m2"):
        assert scara.result[key] is not None
        assert run.result[key] == pytest.approx(scara.result[key], rel=1e-12, abs=0)
    # everything the samples can give is compared, and the hold phase is not in it
    assert set(run.equal) == {k for k in COMPARED_KEYS if k in scara.result}
    assert {"lateness_us_p99", "compute_us_p50", "latency_us_max", "deadline_misses", "cycles"} <= set(run.equal)
    assert run.result["cycles"] == len(scara.outcome.run.time_s) and run.continuity["hold_samples"] == HOLD
    text = render_text(report)
    assert "paper 000" in text and f"= controller ({len(run.equal)} figures)" in text
    assert f"{scara.result['max_error_m']:.4e}" in text


def test_cicese_joint_space_figures_equal_the_controllers_result(tmp_path, cicese):
    report = build_report([_record(tmp_path / "cicese.mcap", cicese)])
    (run,) = report.runs
    assert run.space == "joint" and run.complete and not run.differences
    assert run.result is not None
    for key in ("rms_joint_error_deg", "rms_joint_error_ss_deg"):
        assert cicese.result[key] is not None
        assert run.result[key] == pytest.approx(cicese.result[key], rel=1e-12, abs=0)
    assert run.result["max_error_m"] is None
    assert "paper 001" in render_text(report) and "paper 000" not in render_text(report)


def test_a_sample_that_is_not_what_the_controller_saw_is_flagged(tmp_path, scara):
    """One cycle's position moved by 1 mm: the errors no longer agree, and the report says which."""
    path = tmp_path / "tampered.mcap"
    keys = RigKeys(scara.plan.rig.name)
    with RecordingWriter(path) as writer:
        writer.write_zenoh(keys.events, run_start_event(scara.plan, 1, 0), "application/json", 0)
        for k, payload in enumerate(run_samples(scara.plan, scara.outcome)):
            if k == 1000:
                sample = state.decode(payload)
                x = sample["x_m"]
                sample["x_m"] = (x[0] + 1e-3, x[1])
                payload = state.STATE_STRUCT.pack(*_flat(sample))
            writer.write_zenoh(keys.state, payload, state.BINARY_ENCODING, k)
        writer.write_zenoh(keys.events, run_end_event(scara.result, 1, 0), "application/json", 3000)
    report = build_report([path])
    (run,) = report.runs
    assert run.complete and run.mismatch and report.mismatches == [run]
    assert "rms_error_m" in {d.key for d in run.differences}
    assert "DIFFERS" in render_text(report)


def _flat(sample: dict[str, Any]) -> list[Any]:
    values: list[Any] = []
    for f in state.FIELDS:
        value = sample[f.name]
        values += [state.PAIR, *value] if f.kind.startswith("2×") else [value]
    return values


def test_a_cut_recording_gives_a_partial_report_naming_what_is_missing(tmp_path, scara):
    full = _record(tmp_path / "full.mcap", scara)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(full.read_bytes()[: full.stat().st_size // 2])
    report = build_report([cut], tmp_path / "out")
    (run,) = report.runs
    assert report.partial and not run.complete and not report.mismatches
    assert run.controller_result is None and run.result is not None  # figures of what is there
    assert 0 < run.continuity["samples"] < len(scara.outcome.run.time_s)
    text = render_text(report)
    assert "NOT closed properly" in text and "no run-end event (the file was cut before it)" in text
    assert "no controller result" in text
    assert any(p.suffix == ".png" for p in report.figures)


def test_lost_cycles_make_differences_that_are_not_called_a_mismatch(tmp_path, scara):
    path = tmp_path / "gappy.mcap"
    keys = RigKeys(scara.plan.rig.name)
    with RecordingWriter(path) as writer:
        writer.write_zenoh(keys.events, run_start_event(scara.plan, 1, 0), "application/json", 0)
        for k, payload in enumerate(run_samples(scara.plan, scara.outcome)):
            if not 500 <= k < 520:
                writer.write_zenoh(keys.state, payload, state.BINARY_ENCODING, k)
        writer.write_zenoh(keys.events, run_end_event(scara.result, 1, 0), "application/json", 3000)
    report = build_report([path])
    (run,) = report.runs
    assert not run.complete and run.differences and not run.mismatch
    assert "20 cycles missing in 1 gaps" in run.missing
    assert "differs (incomplete)" in render_text(report)


def test_without_run_events_the_figures_come_from_the_samples_alone(tmp_path, scara):
    path = _record(tmp_path / "bare.mcap", scara, with_start=False, with_end=False)
    report = build_report([path])
    (run,) = report.runs
    assert run.space == "operational"  # inferred: q_d is NaN throughout
    assert run.result is not None and run.controller_result is None
    assert any("inferred" in note for note in run.notes)
    assert any("not loaded" in note for note in run.notes)  # no controller name recorded
    assert run.result["rms_error_m"] == pytest.approx(scara.result["rms_error_m"], rel=1e-12, abs=0)


def test_compare_sets_runs_side_by_side_and_overlays_the_plots(tmp_path, scara, cicese):
    a = _record(tmp_path / "a.mcap", scara)
    b = _record(tmp_path / "b.mcap", scara)
    c = _record(tmp_path / "c.mcap", cicese)
    out = tmp_path / "cmp"
    report = build_report([a, b, c], out, overlay=True)
    assert [r.label for r in report.runs] == ["a.mcap run 1", "b.mcap run 1", "c.mcap run 1"]
    text = render_text(report)
    table = text.split("paper 000")[1].split("\n\n")[0]
    assert "a.mcap run 1" in table and "b.mcap run 1" in table
    names = sorted(p.name for p in report.figures)
    assert names == ["compare-joint.png", "compare-operational.png", "compare-timing.png"]
    for figure in report.figures:
        assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and figure.stat().st_size > 10_000
    saved = json.loads((out / "report.json").read_text())
    assert [r["label"] for r in saved["runs"]] == [r.label for r in report.runs]
    assert (out / "report.txt").read_text().startswith(str(a))


def test_report_json_is_strict_json_with_both_results(tmp_path, scara):
    report = build_report([_record(tmp_path / "j.mcap", scara)])
    data = report_json(report)
    text = json.dumps(data, allow_nan=False)  # no NaN anywhere
    run = json.loads(text)["runs"][0]
    assert run["complete"] and run["differences"] == [] and run["mismatch"] is False
    assert same(run["result"]["var_error_m2"], run["controller_result"]["var_error_m2"])
    assert data["recordings"][0]["closed"] is True


def test_same_compares_numbers_to_rounding_and_lists_item_by_item():
    assert same(1.0, 1.0 + 1e-15) and not same(1.0, 1.0 + 1e-9)
    assert same([1.0, 2.0], [1.0, 2.0]) and not same([1.0, 2.0], [1.0])
    assert same(None, None) and not same(None, 0.0) and same(math.nan, math.nan)
    assert same(0, 0.0) and not same(True, 1)


def test_the_report_of_a_real_run_read_back_has_every_cycle(tmp_path, scara):
    path = _record(tmp_path / "r.mcap", scara)
    recording = read_recording(path)
    (run,) = recording.runs
    traj = run.state.trajectory
    assert len(traj) == len(scara.outcome.run.time_s)
    assert np.array_equal(traj["q_rad"], scara.outcome.run.q_rad)
    assert np.array_equal(traj["tau_nm"], scara.outcome.run.torque_nm)
