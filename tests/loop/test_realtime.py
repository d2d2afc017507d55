"""Realtime set-up: the choice of priority and memory locking as a table over the limits, the
one line that says what was taken, the thread it applies to, and a loop at SCHED_FIFO that
sleeps rather than spins."""

import os
import subprocess
import sys
import threading
import time

import pytest

from hil.loop import realtime
from hil.loop.realtime import (
    DEFAULT_PRIORITY,
    SPIN_NS,
    RealtimeChoice,
    RealtimeLimits,
    choose_realtime,
    describe_realtime,
    query_limits,
    realtime_thread,
    sleep_until,
    spin_window_ns,
)

ROOT = RealtimeLimits(cap_sys_nice=True, cap_ipc_lock=True, rtprio_limit=0, memlock_limit_bytes=8 << 20, fifo_max=99)
USER = RealtimeLimits(cap_sys_nice=False, cap_ipc_lock=False, rtprio_limit=0, memlock_limit_bytes=8 << 20, fifo_max=99)
LIMITS_CONF = RealtimeLimits(
    cap_sys_nice=False, cap_ipc_lock=False, rtprio_limit=95, memlock_limit_bytes=None, fifo_max=99
)
LOW_RTPRIO = RealtimeLimits(
    cap_sys_nice=False, cap_ipc_lock=False, rtprio_limit=20, memlock_limit_bytes=8 << 20, fifo_max=99
)
NO_FIFO = RealtimeLimits(cap_sys_nice=True, cap_ipc_lock=True, rtprio_limit=0, memlock_limit_bytes=None, fifo_max=0)

FIFO_PERMITTED = query_limits().max_priority >= DEFAULT_PRIORITY


@pytest.mark.parametrize(
    ("realtime_run", "priority", "lock", "limits", "taken", "locked", "refused"),
    [
        (True, None, None, ROOT, DEFAULT_PRIORITY, True, False),  # the default where permitted
        (True, None, None, LIMITS_CONF, DEFAULT_PRIORITY, True, False),  # rtprio 95, memlock unlimited
        (True, None, None, USER, 0, False, True),  # an ordinary user: nothing, and how to allow it
        (True, None, None, LOW_RTPRIO, 20, False, True),  # lowered to the rlimit; 8 MB memlock refused
        (True, None, False, LOW_RTPRIO, 20, False, False),  # --no-lock-memory: nothing refused
        (True, None, None, NO_FIFO, 0, False, True),
        (True, 0, None, ROOT, 0, False, False),  # --rt-priority 0 opts out, memory too
        (True, 0, True, ROOT, 0, True, False),  # ... unless --lock-memory
        (True, 80, None, ROOT, 80, True, False),
        (True, 80, None, LOW_RTPRIO, 0, False, True),  # an explicit priority is not lowered
        (True, 95, False, LIMITS_CONF, 95, False, False),
        (True, None, True, USER, 0, False, True),
        (False, None, None, ROOT, 0, False, False),  # lockstep never takes it
        (False, 0, None, ROOT, 0, False, False),
        (False, None, True, ROOT, 0, True, False),  # memory may be locked on request
        (False, None, True, USER, 0, False, True),
    ],
)
def test_choice(realtime_run, priority, lock, limits, taken, locked, refused):
    choice = choose_realtime(realtime_run, priority, lock, limits, python="/usr/bin/python3.11")
    assert (choice.priority, choice.lock_memory, bool(choice.how_to)) == (taken, locked, refused)
    if refused:
        assert "setcap cap_sys_nice,cap_ipc_lock+ep /usr/bin/python3.11" in choice.how_to
        assert "/etc/security/limits.conf" in choice.how_to


@pytest.mark.parametrize(
    ("realtime_run", "priority", "message"),
    [
        (True, 100, "--rt-priority must be 0..99 (0: normal priority)"),
        (True, -1, "--rt-priority must be 0..99 (0: normal priority)"),
        (False, 50, "--rt-priority 50 is for realtime runs (this one is lockstep: give --realtime)"),
    ],
)
def test_refused_arguments(realtime_run, priority, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)").replace(".", r"\.")):
        choose_realtime(realtime_run, priority, None, ROOT)


@pytest.mark.parametrize(
    ("limits", "priority", "lock", "line"),
    [
        (ROOT, None, None, "realtime: SCHED_FIFO 50 on the loop's thread, memory locked"),
        (ROOT, 0, None, "realtime: normal priority, memory not locked (--rt-priority 0)"),
        (LIMITS_CONF, 70, False, "realtime: SCHED_FIFO 70 on the loop's thread, memory not locked"),
        (
            USER,
            None,
            None,
            "realtime: normal priority, memory not locked (SCHED_FIFO needs root, CAP_SYS_NICE or RLIMIT_RTPRIO ≥ 1 (here "
            "RLIMIT_RTPRIO 0, no CAP_SYS_NICE)); to allow it: sudo setcap cap_sys_nice,cap_ipc_lock+ep /py, or `rtprio 50` "
            "and `memlock unlimited` for the user in /etc/security/limits.conf (then `ulimit -r` says 50, `ulimit -l` "
            "unlimited); --rt-priority 0 to run at normal priority on purpose",
        ),
        (
            LOW_RTPRIO,
            None,
            None,
            "realtime: SCHED_FIFO 20 on the loop's thread, memory not locked (50 lowered to RLIMIT_RTPRIO 20; mlockall needs "
            "CAP_IPC_LOCK or an unlimited RLIMIT_MEMLOCK (here 8 MB)); to allow it: sudo setcap cap_sys_nice,cap_ipc_lock+ep "
            "/py, or `rtprio 50` and `memlock unlimited` for the user in /etc/security/limits.conf (then `ulimit -r` says "
            "50, `ulimit -l` unlimited); --rt-priority 0 to run at normal priority on purpose",
        ),
    ],
)
def test_the_one_line_when_the_os_grants_what_was_chosen(limits, priority, lock, line):
    choice = choose_realtime(True, priority, lock, limits, python="/py")
    assert describe_realtime(choice, choice.priority, choice.lock_memory) == line


def test_the_line_when_the_kernel_refuses_what_the_limits_allow():
    line = describe_realtime(
        choose_realtime(True, None, None, ROOT), 0, True, ("SCHED_FIFO 50 refused: [Errno 1] Operation not permitted",)
    )
    assert line.startswith(
        "realtime: normal priority, memory locked (SCHED_FIFO 50 refused: [Errno 1] Operation "
        "not permitted); to allow it: sudo setcap"
    )
    assert "\n" not in line


def test_a_lockstep_run_that_asks_for_nothing_says_nothing():
    assert describe_realtime(choose_realtime(False, None, None, ROOT), 0, False) == ""


def test_query_limits_reads_this_process():
    limits = query_limits()
    assert limits.fifo_max in (0, 99)
    if os.geteuid() == 0:
        assert limits.max_priority == limits.fifo_max  # root holds CAP_SYS_NICE unless it was dropped


def test_a_refused_priority_leaves_the_thread_as_it_was(monkeypatch):
    def refusing_os_query(*args):  # the OS's sched_setscheduler, refusing as for an ordinary user
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(realtime.os, "sched_setscheduler", refusing_os_query)
    with realtime_thread(RealtimeChoice(DEFAULT_PRIORITY, False)) as taken:
        assert taken.priority == 0
        assert taken.line.startswith(
            "realtime: normal priority, memory not locked (SCHED_FIFO 50 refused: "
            "[Errno 1] Operation not permitted (in a container"
        )
    assert os.sched_getscheduler(0) == os.SCHED_OTHER


@pytest.mark.parametrize(
    ("policy", "spin"),
    [
        (os.SCHED_OTHER, SPIN_NS),
        (os.SCHED_FIFO, 0),
        (os.SCHED_FIFO | os.SCHED_RESET_ON_FORK, 0),
        (os.SCHED_RR, 0),
        (os.SCHED_BATCH, SPIN_NS),
        (None, SPIN_NS),
    ],
)
def test_spin_only_at_normal_priority(policy, spin):
    assert spin_window_ns(policy) == spin


@pytest.mark.skipif(not FIFO_PERMITTED, reason="this process may not take SCHED_FIFO 50")
def test_only_the_calling_thread_takes_the_priority_and_threads_it_starts_do_not():
    policies = {}
    waiting = threading.Event()
    earlier = threading.Thread(target=waiting.wait)
    earlier.start()
    try:
        with realtime_thread(choose_realtime(True, None, False, query_limits())) as taken:
            assert taken.priority == DEFAULT_PRIORITY
            later = threading.Thread(target=lambda: policies.update(later=os.sched_getscheduler(0)))
            later.start()
            later.join()
            policies["self"] = os.sched_getscheduler(0) & ~os.SCHED_RESET_ON_FORK
            policies["earlier"] = os.sched_getscheduler(earlier.native_id)
    finally:
        waiting.set()
        earlier.join()
    assert policies == {"self": os.SCHED_FIFO, "earlier": os.SCHED_OTHER, "later": os.SCHED_OTHER}
    assert os.sched_getscheduler(0) == os.SCHED_OTHER  # put back after


_LOCK_CHECK = """
from hil.loop.realtime import choose_realtime, query_limits, realtime_thread
def locked_kb():
    with open("/proc/self/status", encoding="ascii") as status:
        return next(int(line.split()[1]) for line in status if line.startswith("VmLck:"))
before = locked_kb()  # a library may hold a few pages locked of its own
with realtime_thread(choose_realtime(True, None, None, query_limits())) as taken:
    inside = locked_kb()
print(taken.memory_locked, before, inside, locked_kb())
"""


@pytest.mark.skipif(not FIFO_PERMITTED, reason="this process may not take SCHED_FIFO 50")
def test_memory_is_locked_inside_and_unlocked_after():
    # In a fresh interpreter: an earlier test in this process (hil run --lock-memory in-process)
    # may have left the whole process locked, and munlockall here would unlock that too.
    done = subprocess.run([sys.executable, "-c", _LOCK_CHECK], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    locked, before, inside, after = done.stdout.split()
    assert locked == "True" and int(inside) > int(before) + 1024 and int(after) == int(before), done.stdout


@pytest.mark.skipif(not FIFO_PERMITTED, reason="this process may not take SCHED_FIFO 50")
def test_a_paced_thread_at_sched_fifo_sleeps_rather_than_spins():
    # 300 cycles of 1 ms paced by sleep_until at SCHED_FIFO 50. Spinning the last 100 µs would
    # cost the thread ≥ 100 µs minus its wake-up latency (≈ 40 µs on this host) per cycle; a
    # sleep costs a few µs. The bound is between, far from both.
    period_ns, cycles = 1_000_000, 300
    with realtime_thread(choose_realtime(True, None, False, query_limits())):
        start = time.monotonic_ns() + period_ns
        cpu = time.thread_time_ns()
        for k in range(cycles):
            assert sleep_until(start + k * period_ns) >= start + k * period_ns
        cpu_per_cycle_ns = (time.thread_time_ns() - cpu) / cycles
    assert cpu_per_cycle_ns < SPIN_NS / 2
