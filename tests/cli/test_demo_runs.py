"""``hil demo``'s runs never collide: a run directory of its own (``os.mkdir``, a suffix when
the name is taken: the same second, another process), an ``--out`` that holds a run refused
unless ``--overwrite``, one recording never written by two demos; and an explicit ``--can``
is used or refused, never silently replaced by the in-process bus."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from drivers.transport import socketcan_available
from hil.cli import main as hil_main
from hil.cli.demo import claim_run_dir, main
from hil.recording.reader import read_recording

pytestmark = pytest.mark.skipif(socketcan_available("vcan0"), reason="this host has vcan0: the demo runs two processes")


def one_error_line(capsys: pytest.CaptureFixture[str]) -> str:
    """The only stderr line, an error without a traceback, and nothing on stdout."""
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith("hil demo: error: ") and "Traceback" not in captured.err
    return lines[0]


def test_a_taken_name_gets_the_next_suffix(tmp_path):
    names = [claim_run_dir(tmp_path / "runs", "scara-pd-20260101-120000").name for _ in range(3)]
    assert names == ["scara-pd-20260101-120000", "scara-pd-20260101-120000-2", "scara-pd-20260101-120000-3"]
    assert all((tmp_path / "runs" / name).is_dir() for name in names)


def test_claims_in_the_same_second_from_many_threads_are_all_distinct(tmp_path):
    barrier = threading.Barrier(16)
    claimed: list[Path] = []

    def claim() -> None:
        barrier.wait()
        claimed.append(claim_run_dir(tmp_path, "scara-pd-20260101-120000"))

    threads = [threading.Thread(target=claim) for _ in range(16)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(10)
    assert len(claimed) == len(set(claimed)) == 16


def test_when_every_suffix_is_taken_it_says_so(tmp_path):
    claim_run_dir(tmp_path, "r", max_suffix=2)
    claim_run_dir(tmp_path, "r", max_suffix=2)
    with pytest.raises(ValueError, match="-2 are taken"):
        claim_run_dir(tmp_path, "r", max_suffix=2)


def _demo_process(cwd: Path, *argv: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "hil", "demo", *argv], cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


def _finish(processes: list[subprocess.Popen[str]], timeout_s: float = 240.0) -> list[tuple[int, str, str]]:
    try:
        outputs = [p.communicate(timeout=timeout_s) for p in processes]
        return [(p.returncode, out, err) for p, (out, err) in zip(processes, outputs)]
    finally:
        for process in processes:
            if process.poll() is None:
                process.kill()
                process.wait(10)


def test_two_demos_started_together_get_two_run_directories_and_two_whole_recordings(tmp_path):
    """Two processes started at once (so, mostly, in the same second) from the same
    directory: each its own runs/<rig>-<controller>-<time>[-2], each recording whole."""
    processes = [_demo_process(tmp_path, "--duration", "0.5", "--json") for _ in range(2)]
    outcomes = _finish(processes)
    results = []
    for process, (_, out, err) in zip(processes, outcomes):
        assert process.returncode == 0, err
        results.append(json.loads(out.splitlines()[-1]))
    dirs = sorted(Path(r["report_dir"]).name for r in results)
    assert len(set(dirs)) == 2 and sorted(p.name for p in (tmp_path / "runs").iterdir()) == dirs
    base = dirs[0]
    assert base.startswith("scara-pd-fm-lowcost-")
    if dirs[1].startswith(base):  # the same second: the second demo took the suffix
        assert dirs[1] == f"{base}-2"
    for result in results:
        recording = read_recording(tmp_path / result["recording"])
        assert recording.closed and not recording.truncated
        (run,) = recording.runs
        assert list(run.state.trajectory["cycle"]) == list(range(result["cycles"]))


def test_two_demos_into_one_out_directory_one_runs_the_other_is_refused(tmp_path):
    out = tmp_path / "shared"
    processes = [_demo_process(tmp_path, "--duration", "0.5", "--json", "--out", str(out)) for _ in range(2)]
    outcomes = _finish(processes)
    codes = sorted(p.returncode for p in processes)
    assert codes == [0, 2], outcomes
    (loser,) = [err for p, (_, _, err) in zip(processes, outcomes) if p.returncode == 2]
    last = loser.strip().splitlines()[-1]
    assert last.startswith("hil demo: error: ") and "Traceback" not in loser
    assert "is not empty" in last or "run.mcap exists" in last, last
    (winner,) = [out_ for p, (_, out_, _) in zip(processes, outcomes) if p.returncode == 0]
    result = json.loads(winner.splitlines()[-1])
    recording = read_recording(result["recording"])
    assert recording.closed and len(recording.runs[0].state.trajectory) == result["cycles"]


def test_an_out_directory_that_holds_a_run_is_refused_unless_overwrite(tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    earlier = out / "run.mcap"
    earlier.write_bytes(b"an earlier run")
    assert main(["--duration", "0.3", "--json", "--out", str(out)]) == 2
    assert one_error_line(capsys) == (
        f"hil demo: error: --out {out} is not empty (give --overwrite to replace its recording and plots, "
        "or leave --out out for a new run directory)"
    )
    assert earlier.read_bytes() == b"an earlier run"
    assert main(["--duration", "0.3", "--json", "--out", str(out), "--overwrite"]) == 0
    result = json.loads(capsys.readouterr().out.splitlines()[-1])
    assert result["recording"] == str(earlier)
    recording = read_recording(earlier)
    assert recording.closed and len(recording.runs[0].state.trajectory) == 300


def test_an_out_that_is_a_file_is_refused(tmp_path, capsys):
    out = tmp_path / "file"
    out.write_text("x")
    assert hil_main(["demo", "--duration", "0.3", "--out", str(out)]) == 2  # refused by argparse: SystemExit
    assert one_error_line(capsys) == f"hil demo: error: argument --out: '{out}' is not a directory (see --help)"


def test_a_missing_out_directory_is_made_with_its_parents(tmp_path, capsys):
    out = tmp_path / "a" / "b"
    assert main(["--duration", "0.3", "--json", "--out", str(out)]) == 0
    assert json.loads(capsys.readouterr().out.splitlines()[-1])["recording"] == str(out / "run.mcap")
    assert read_recording(out / "run.mcap").closed


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (
            ["--can", "socketcan:vcan9"],
            "--can socketcan:vcan9: no CAN interface vcan9 on this host (make one: modprobe "
            "vcan; ip link add dev vcan9 type vcan; ip link set up vcan9); or leave --can "
            "out to run in this process",
        ),
        (
            ["--can", "virtual:foo"],
            "--can virtual:foo: python-can's virtual bus does not reach the emulator's process; "
            "leave --can out to run both in this process",
        ),
        (
            ["--can", "udp_multicast:239.0.0.1"],
            "--can udp_multicast:239.0.0.1: hil demo puts its emulator on a "
            "socketcan channel (e.g. socketcan:vcan0); for real drives use hil run",
        ),
        (
            ["--can", "socketcan:vcan0", "--in-process"],
            "--can socketcan:vcan0 with --in-process: the in-process demo "
            "runs over python-can's virtual bus; give one of them",
        ),
        (["--can", "foo:bar"], "unknown CAN interface 'foo' in 'foo:bar'"),
    ],
)
def test_an_explicit_can_that_cannot_be_used_is_refused_before_any_work(tmp_path, capsys, monkeypatch, argv, message):
    monkeypatch.chdir(tmp_path)
    assert main([*argv, "--duration", "0.3"]) == 2
    line = one_error_line(capsys)
    assert line.startswith(f"hil demo: error: {message}"), line
    assert not (tmp_path / "runs").exists()  # nothing was started, nothing written
