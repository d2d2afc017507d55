"""``hil run`` and ``hil serve`` in realtime take SCHED_FIFO 50 and locked memory by default
where the process may, say so in one line, say how to allow it where it may not, and give it
to the loop's thread alone; ``--rt-priority 0`` opts out, lockstep never takes it."""

from __future__ import annotations

import os
import time

import pytest
from hil_process import HilProcess

from hil.cli import run as run_cli
from hil.cli.run import main
from hil.loop.realtime import DEFAULT_PRIORITY, RealtimeLimits, query_limits
from hil_common import CONFIG_DIR

FIFO_PERMITTED = query_limits().max_priority >= DEFAULT_PRIORITY
#: An ordinary user's limits: no capability, RLIMIT_RTPRIO 0, 8 MB of lockable memory.
USER = RealtimeLimits(cap_sys_nice=False, cap_ipc_lock=False, rtprio_limit=0, memlock_limit_bytes=8 << 20, fifo_max=99)


@pytest.fixture
def no_drives_rig(tmp_path):
    """The SCARA rig with a 0.2-s start-up timeout: a run on an empty bus ends at once."""
    text = (CONFIG_DIR / "rigs" / "scara.toml").read_text()
    path = tmp_path / "rig.toml"
    path.write_text(text.replace("startup_timeout_s = 2.0", "startup_timeout_s = 0.2"))
    return str(path)


def stderr_lines(capsys: pytest.CaptureFixture[str]) -> list[str]:
    captured = capsys.readouterr()
    assert captured.out == "" and "Traceback" not in captured.err
    return captured.err.splitlines()


def run_on_empty_bus(rig: str, *args: str) -> int:
    return main(["--rig", rig, "--can", "virtual:hil-realtime-test-nobody", "--duration", "0.2", *args])


def test_where_not_permitted_one_line_says_how_to_allow_it(monkeypatch, capsys, no_drives_rig):
    monkeypatch.setattr(run_cli, "query_limits", lambda: USER)  # the OS query, as for an ordinary user
    assert run_on_empty_bus(no_drives_rig, "--realtime") == 1
    line, cannot_start = stderr_lines(capsys)
    assert line.startswith(
        "hil run: realtime: normal priority, memory not locked (SCHED_FIFO needs root, "
        "CAP_SYS_NICE or RLIMIT_RTPRIO ≥ 1"
    )
    assert "setcap cap_sys_nice,cap_ipc_lock+ep" in line and "/etc/security/limits.conf" in line
    assert line.endswith("--rt-priority 0 to run at normal priority on purpose")
    assert cannot_start.startswith("hil run: cannot start: no STATUS")


def test_rt_priority_0_opts_out(capsys, no_drives_rig):
    assert run_on_empty_bus(no_drives_rig, "--realtime", "--rt-priority", "0") == 1
    line, _ = stderr_lines(capsys)
    assert line == "hil run: realtime: normal priority, memory not locked (--rt-priority 0)"


def test_lockstep_takes_nothing_and_says_nothing(capsys, no_drives_rig):
    assert run_on_empty_bus(no_drives_rig, "--lockstep") == 1
    assert [line.split(":")[1] for line in stderr_lines(capsys)] == [" cannot start"]


def test_a_priority_for_a_lockstep_run_exits_2(capsys, no_drives_rig):
    assert run_on_empty_bus(no_drives_rig, "--lockstep", "--rt-priority", "50") == 2
    assert stderr_lines(capsys) == [
        "hil run: error: --rt-priority 50 is for realtime runs (this one is lockstep: give --realtime)"
    ]


@pytest.mark.skipif(not FIFO_PERMITTED, reason="this process may not take SCHED_FIFO 50")
def test_where_permitted_it_is_taken_for_the_run_and_given_back(capsys, no_drives_rig):
    assert run_on_empty_bus(no_drives_rig, "--realtime") == 1
    line, _ = stderr_lines(capsys)
    assert line == "hil run: realtime: SCHED_FIFO 50 on the loop's thread, memory locked"
    assert os.sched_getscheduler(0) == os.SCHED_OTHER


@pytest.mark.skipif(not FIFO_PERMITTED, reason="this process may not take SCHED_FIFO 50")
def test_serve_gives_the_priority_to_the_loop_thread_alone(zenoh_endpoint):
    served = HilProcess(
        "serve", "--in-process", "--realtime", "--start", "--duration", "3", "--zenoh-endpoint", zenoh_endpoint
    )
    try:
        served.wait_for(r"^hil serve: ready", timeout_s=60.0)
        assert served.lines[0] == "hil serve: realtime: SCHED_FIFO 50 on the loop's thread, memory locked"
        time.sleep(1.0)  # the run is under way: Zenoh's, the publisher's and the command threads are up
        pid = served.process.pid
        policies = {}
        for tid in map(int, os.listdir(f"/proc/{pid}/task")):
            try:
                policies[tid] = os.sched_getscheduler(tid) & ~os.SCHED_RESET_ON_FORK
            except ProcessLookupError:  # a thread that just ended
                pass
        assert policies.pop(pid) == os.SCHED_FIFO  # the main thread runs the loop
        assert len(policies) >= 3 and set(policies.values()) == {os.SCHED_OTHER}, policies
        assert served.stop() == 0
    finally:
        served.kill()
