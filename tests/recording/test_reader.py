"""Reading recordings back: closed files through their summary, cut files by streaming up to the
last complete chunk, foreign and empty files as one clear error, and what each run lacks."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from hil.recording.reader import RecordingError, read_recording
from hil.recording.synthetic import stats_message, status_message, synthetic_sample
from hil.recording.writer import RecordingWriter
from hil.telemetry import messages, state
from hil.telemetry.keys import RigKeys

KEYS = RigKeys("rigr")
N = 3000


def _event(kind: str, **data: object) -> bytes:
    return messages.dumps(messages.event(kind, kind, 1_000, **data))


def write_recording(
    path: Path,
    cycles: range | list[int] = range(N),
    run: int = 1,
    start: bool = True,
    end: bool = True,
    hold: int = 0,
    recording_meta: bool = True,
) -> Path:
    cycles = list(cycles)
    with RecordingWriter(path) as writer:
        if recording_meta:
            writer.add_metadata(
                "recording", {"rig": "rigr", "config": "absent: no answer on hil/rigr/config within 1 s"}
            )
        if start:
            writer.write_zenoh(
                KEYS.events,
                _event(
                    "run-start",
                    run=run,
                    robot="scara",
                    controller="pd",
                    space="operational",
                    trajectory="t",
                    period_s=0.001,
                    timing="realtime",
                ),
                "application/json",
                1,
            )
        for i, k in enumerate(cycles):
            writer.write_zenoh(KEYS.state, synthetic_sample(run, k, 0.001, 10 + k), state.BINARY_ENCODING, 10 + i)
            if i % 1000 == 0:
                writer.write_zenoh(KEYS.status, status_message("rigr", run, k, 5), "application/json", 10 + i)
                writer.write_zenoh(KEYS.stats, stats_message(1000, 5), "application/json", 10 + i)
        if end:
            writer.write_zenoh(
                KEYS.events,
                _event("run-end", run=run, result={"cycles": len(cycles), "max_error_m": 1.0}),
                "application/json",
                10 + len(cycles),
            )
        last = cycles[-1] if cycles else -1
        for h in range(hold):
            payload = state.encode(
                run,
                last + 1 + h,
                state.PHASE_HOLD,
                0.0,
                0,
                0,
                0,
                0,
                (0, 0),
                (0, 0),
                (math.nan,) * 2,
                (0, 0),
                (0, 0),
                (0, 0),
                (0, 0),
                (0, 0),
                (False, False),
            )
            writer.write_zenoh(KEYS.state, payload, state.BINARY_ENCODING, 20 + len(cycles) + h)
        writer.add_metadata("recording-end", {"state_samples": len(cycles) + hold})
    return path


@pytest.fixture(scope="module")
def full(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_recording(tmp_path_factory.mktemp("reader") / "full.mcap", hold=20)


def test_a_closed_recording_reads_through_its_summary_with_arrays_per_run(full):
    recording = read_recording(full)
    assert recording.closed and not recording.truncated and recording.problem is None
    assert recording.library is not None and recording.library.startswith("hil-record")
    assert recording.message_counts[KEYS.state] == N + 20
    (run,) = recording.runs
    assert run.run == 1 and run.complete and run.missing == []
    assert len(run.state) == N + 20 and len(run.state.trajectory) == N
    assert run.state["cycle"].dtype == np.int64 and run.state["cycle"].tolist() == list(range(N + 20))
    assert run.state["q_rad"].shape == (N + 20, 2) and run.state["saturated"].dtype == bool
    assert np.isnan(run.state["q_d_rad"]).all() and not np.isnan(run.state["x_d_m"]).any()
    decoded = state.decode(synthetic_sample(1, 5, 0.001, 15))
    assert run.state["x_m"][5].tolist() == list(decoded["x_m"]) and run.state["t_s"][5] == decoded["t_s"]
    assert run.state["stamp_ns"][5] == 15 and run.state.log_time_ns[5] == 15
    assert run.start is not None and run.start["controller"] == "pd"
    assert run.result == {"cycles": N, "max_error_m": 1.0} and run.expected_trajectory_samples == N
    assert run.continuity is not None and run.continuity.hold_samples == 20
    assert len(recording.status) == 3 and len(recording.stats) == 3 and recording.stats[0].message["cycles"] == 1000
    assert [e.message["kind"] for e in recording.events] == ["run-start", "run-end"]
    assert (
        recording.metadata["run-1"]["period_s"] == 0.001
        and recording.metadata["recording-end"]["state_samples"] == N + 20
    )
    assert recording.missing == ["the controller's config answer is absent: no answer on hil/rigr/config within 1 s"]


@pytest.mark.parametrize("fraction", [0.999, 0.9, 0.5, 0.1])
def test_a_cut_recording_reads_up_to_its_last_complete_chunk_and_says_so(full, tmp_path, fraction):
    blob = full.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(blob[: int(len(blob) * fraction)])
    recording = read_recording(cut)
    assert recording.truncated and not recording.closed
    assert "not closed properly" in recording.missing[0]
    n = len(recording.state)
    assert 0 < n <= N + 20
    assert recording.state["cycle"].tolist() == list(range(n))  # a prefix: whole chunks only
    if fraction < 0.9:
        assert n < N
        (run,) = recording.runs
        assert run.start is not None  # the run-<N> metadata is outside the chunks
        assert not run.complete and any("no run-end event (the file was cut" in m for m in run.missing)
        assert any("recording-end" in m for m in recording.missing)


def test_a_file_with_only_the_magic_is_an_empty_partial_recording(full, tmp_path):
    path = tmp_path / "magic.mcap"
    path.write_bytes(full.read_bytes()[:8])
    recording = read_recording(path)
    assert recording.truncated and recording.runs == [] and "no state samples" in recording.missing


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b"", "empty file"),
        (b"\x89PNG\r\n\x1a\n" + b"\0" * 100, "not an MCAP file"),
        (b"t,q1,q2\n0,0,0\n", "not an MCAP file"),
    ],
)
def test_foreign_and_empty_files_are_one_clear_error(tmp_path, content, message):
    path = tmp_path / "x.mcap"
    path.write_bytes(content)
    with pytest.raises(RecordingError) as caught:
        read_recording(path)
    assert str(caught.value).startswith(f"{path}: {message}") and "\n" not in str(caught.value)


def test_a_missing_file_or_a_directory_is_an_error(tmp_path):
    with pytest.raises(RecordingError, match="no such file"):
        read_recording(tmp_path / "nope.mcap")
    with pytest.raises(RecordingError, match="not a file"):
        read_recording(tmp_path)


def test_gaps_in_the_cycle_index_make_the_run_incomplete(tmp_path):
    cycles = [k for k in range(1000) if not 100 <= k < 110 and k != 500]
    recording = read_recording(write_recording(tmp_path / "gaps.mcap", cycles))
    (run,) = recording.runs
    assert run.continuity is not None and run.continuity.gaps == 2 and run.continuity.missing == 11
    assert not run.complete
    assert "11 cycles missing in 2 gaps" in run.missing
    assert f"trajectory phase: {len(cycles)} samples of the {len(cycles)} cycles the controller ran" not in run.missing


def test_a_recording_begun_during_a_run_says_which_cycles_it_lacks(tmp_path):
    recording = read_recording(write_recording(tmp_path / "late.mcap", range(250, 1000), start=False))
    (run,) = recording.runs
    assert "the recording begins at cycle 250: cycles 0–249 are not in it" in run.missing
    assert any(m.startswith("no run-start event") for m in run.missing)
    assert "trajectory phase: 750 samples of the 750 cycles the controller ran" not in run.missing


def test_without_run_events_or_recorder_metadata_each_absence_is_named(tmp_path):
    recording = read_recording(
        write_recording(tmp_path / "bare.mcap", range(100), start=False, end=False, recording_meta=False)
    )
    (run,) = recording.runs
    assert run.start is None and run.end is None and run.result is None and run.expected_trajectory_samples is None
    assert any("no run-end event (the run had not ended" in m for m in run.missing)
    assert "no 'recording' metadata: not written by hil record" in recording.missing
    assert recording.config is None


def test_runs_are_separated_by_run_number(tmp_path):
    path = tmp_path / "two.mcap"
    with RecordingWriter(path) as writer:
        for run in (1, 2):
            for k in range(50):
                writer.write_zenoh(
                    KEYS.state, synthetic_sample(run, k, 0.001, k), state.BINARY_ENCODING, run * 1000 + k
                )
    recording = read_recording(path)
    assert [r.run for r in recording.runs] == [1, 2]
    assert all(len(r.state) == 50 and r.state["cycle"].tolist() == list(range(50)) for r in recording.runs)
    assert recording.run(2).run == 2
    with pytest.raises(KeyError):
        recording.run(3)
