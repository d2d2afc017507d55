"""No orphans: ``hil demo`` as a process, its process tree read from /proc. SIGTERM and SIGHUP
end it as SIGINT does (the same lines, the same exit status, the children gone, the recording
closed); SIGKILL runs no cleanup, yet its children notice and end too, the recorder closing
its file. The emulator process does the same when its parent is killed, and the parent watch
notices a parent that is gone without the kernel's signal."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from drivers.transport import CREATE_VCAN0, socketcan_available
from hil.host.parent_watch import PARENT_PID_ENV, child_env, parent_pid_from_env, watch_parent
from hil.recording.reader import read_recording

pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads the process tree from /proc")

IN_PROCESS = (
    f"hil demo: no vcan0 on this host ({CREATE_VCAN0} would create one): "
    "emulator and controller run in this process over python-can's virtual bus"
)
#: How long the children may take to end after the demo was signalled or killed [s].
GONE_WITHIN_S = 5.0


def parent_and_state(pid: int) -> tuple[int, str] | None:
    """(ppid, state letter) of ``pid`` from /proc, or None when it is gone."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = stat.rsplit(")", 1)[1].split()
    return int(fields[1]), fields[0]


def descendants(pid: int) -> list[int]:
    """Every living process below ``pid`` (children, their children, …), zombies left out."""
    tree: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit() and (info := parent_and_state(int(entry))) is not None and info[1] != "Z":
            tree.setdefault(info[0], []).append(int(entry))
    found, todo = [], [pid]
    while todo:
        for child in tree.get(todo.pop(), []):
            found.append(child)
            todo.append(child)
    return found


def alive(pids: list[int]) -> list[int]:
    return [pid for pid in pids if (info := parent_and_state(pid)) is not None and info[1] != "Z"]


def wait_gone(pids: list[int], timeout_s: float) -> float:
    """Seconds until none of ``pids`` lives; fails after ``timeout_s``."""
    begun = time.monotonic()
    while alive(pids):
        if time.monotonic() - begun > timeout_s:
            pytest.fail(f"still running {timeout_s:g} s later: {alive(pids)}")
        time.sleep(0.01)
    return time.monotonic() - begun


def kill_all(pids: list[int]) -> None:
    for pid in alive(pids):
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


def start_demo(out: Path) -> tuple[subprocess.Popen[str], list[int]]:
    """``hil demo`` running a 30-s realtime run, once its recorder writes state samples;
    the demo and its children."""
    demo = subprocess.Popen(
        [sys.executable, "-m", "hil", "demo", "--realtime", "--duration", "30", "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 120.0
    recording = out / "run.mcap"
    try:
        while True:
            assert demo.poll() is None, demo.communicate()
            assert time.monotonic() < deadline, "the demo's run did not start"
            if recording.exists() and recording.stat().st_size > 20_000 and len(read_recording(recording).state):
                break
            time.sleep(0.2)
        children = descendants(demo.pid)
        assert children, "the demo has no child processes"
    except BaseException:
        kill_all(descendants(demo.pid))
        demo.kill()
        demo.wait(10)
        raise
    return demo, children


def closed_per_mcap(path: Path) -> bool:
    """Whether the mcap library itself finds the summary and footer a closed file has."""
    with open(path, "rb") as fh:
        return make_reader(fh).get_summary() is not None


def expected_lines(out: Path) -> list[str]:
    note = (
        IN_PROCESS
        if not socketcan_available("vcan0")
        else "hil demo: emulator and controller as two processes over socketcan:vcan0"
    )
    return [note, f"hil demo: the recording up to the interruption: {out / 'run.mcap'}", "hil demo: interrupted"]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP], ids=lambda s: s.name)
def test_a_stop_signal_ends_the_children_and_closes_the_recording_as_sigint_does(tmp_path, sig):
    out = tmp_path / "run"
    demo, children = start_demo(out)
    try:
        signalled = time.monotonic()
        demo.send_signal(sig)
        stdout, stderr = demo.communicate(timeout=60)
        exited_s = time.monotonic() - signalled
        gone_s = wait_gone(children, GONE_WITHIN_S)
    finally:
        kill_all(children)
        if demo.poll() is None:
            demo.kill()
            demo.wait(10)
    print(f"{sig.name}: demo exited {exited_s:.3f} s after the signal, children gone {gone_s:.3f} s later")
    assert demo.returncode == 130  # SIGINT's: 128 + 2
    assert stdout == ""
    assert stderr.splitlines() == expected_lines(out)
    assert closed_per_mcap(out / "run.mcap")
    recording = read_recording(out / "run.mcap")
    assert recording.closed and not recording.truncated
    assert recording.metadata["recording-end"]["stopped_by"] == "SIGTERM"  # the demo's stop of its recorder
    (run,) = recording.runs
    cycles = list(run.state["cycle"])
    assert len(cycles) > 100 and cycles == list(range(len(cycles)))


def test_a_killed_demo_leaves_no_child_and_a_recording_that_reads_back(tmp_path):
    out = tmp_path / "run"
    demo, children = start_demo(out)
    try:
        killed = time.monotonic()
        demo.kill()
        demo.wait(10)
        gone_s = wait_gone(children, GONE_WITHIN_S)
    finally:
        kill_all(children)
    print(f"SIGKILL: children gone {gone_s:.3f} s after the kill ({time.monotonic() - killed:.3f} s)")
    assert demo.returncode == -signal.SIGKILL
    assert closed_per_mcap(out / "run.mcap")
    recording = read_recording(out / "run.mcap")
    assert recording.closed and not recording.truncated  # the recorder stopped cleanly on its own
    assert recording.metadata["recording-end"]["stopped_by"] in ("SIGTERM", "parent exited")
    (run,) = recording.runs
    assert len(run.state) > 100


PARENT = """
import subprocess, sys
from hil.host.parent_watch import child_env
child = subprocess.Popen(sys.argv[1:], env=child_env(), stdout=subprocess.DEVNULL, stderr=open(sys.argv[0] + ".err", "w"))
print(child.pid, flush=True)
child.wait()
"""


def test_an_emulator_whose_parent_is_killed_ends_with_its_summary(tmp_path):
    """``hil emulate`` started as ``hil demo`` starts it, by a parent that is then SIGKILLed:
    it stops as on SIGTERM, printing its summary."""
    script = tmp_path / "parent.py"
    script.write_text(PARENT)
    command = [
        sys.executable,
        "-m",
        "plant_emulator",
        "--rig",
        "scara",
        "--can",
        "virtual:orphan-test",
        "--no-zenoh",
        "--lockstep",
    ]
    parent = subprocess.Popen([sys.executable, str(script), *command], stdout=subprocess.PIPE, text=True)
    emulator: list[int] = []
    try:
        assert parent.stdout is not None
        emulator.append(int(parent.stdout.readline()))
        err = Path(f"{script}.err")
        deadline = time.monotonic() + 120.0
        while "hil emulate: ready" not in (err.read_text() if err.exists() else ""):
            assert time.monotonic() < deadline and parent.poll() is None, "the emulator was not ready"
            time.sleep(0.05)
        parent.kill()
        parent.wait(10)
        gone_s = wait_gone(emulator, GONE_WITHIN_S)
    finally:
        kill_all(emulator)
        if parent.poll() is None:
            parent.kill()
            parent.wait(10)
    print(f"emulator gone {gone_s:.3f} s after its parent's SIGKILL")
    assert "hil emulate: rig scara, lockstep: " in err.read_text()  # its summary: a clean stop


def test_the_watch_notices_a_parent_gone_without_the_kernels_signal():
    parents = iter([100, 100, 100, 1])
    stopped: list[tuple[str, float]] = []
    begun = time.monotonic()
    thread = watch_parent(
        lambda reason: stopped.append((reason, time.monotonic() - begun)),
        parent_pid=100,
        period_s=0.01,
        getppid=lambda: next(parents, 1),
        death_signal=False,
    )
    assert thread is not None
    thread.join(2.0)
    assert [reason for reason, _ in stopped] == ["parent exited"] and stopped[0][1] < 1.0


def test_a_parent_already_gone_stops_at_once_and_no_variable_watches_nothing(monkeypatch):
    stopped: list[str] = []
    assert watch_parent(stopped.append, parent_pid=os.getppid() + 1, death_signal=False) is None
    assert stopped == ["parent exited"]
    monkeypatch.delenv(PARENT_PID_ENV, raising=False)
    assert watch_parent(stopped.append, death_signal=False) is None and stopped == ["parent exited"]


def test_the_variable_names_this_process_and_its_children_do_not_inherit_it(monkeypatch):
    assert child_env({"A": "1"}) == {"A": "1", PARENT_PID_ENV: str(os.getpid())}
    monkeypatch.setenv(PARENT_PID_ENV, "1234")
    assert parent_pid_from_env() == 1234 and PARENT_PID_ENV not in os.environ
    monkeypatch.setenv(PARENT_PID_ENV, "nonsense")
    assert parent_pid_from_env() is None
