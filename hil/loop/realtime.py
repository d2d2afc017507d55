"""What a realtime loop asks of the operating system, each step optional and reported.

SCHED_FIFO priority and locked memory need privileges (root, or CAP_SYS_NICE / CAP_IPC_LOCK
and rlimits); where they are refused the loop still runs, and says so. The garbage collector
is frozen for the run: collections would otherwise stop the loop for milliseconds at random.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import os
import sys
import time
from contextlib import contextmanager
from typing import Iterator

#: mlockall flags (Linux <sys/mman.h>)
MCL_CURRENT = 1
MCL_FUTURE = 2

#: The last stretch before a deadline is spun rather than slept [ns]: sleeping that close to
#: the deadline risks the scheduler's wake-up slack.
SPIN_NS = 100_000


def set_rt_priority(priority: int) -> str:
    """Ask for SCHED_FIFO at ``priority`` (1..99); returns a one-line note of what happened."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (PermissionError, OSError, AttributeError) as error:
        return f"SCHED_FIFO {priority} refused ({error}); running at normal priority"
    return f"SCHED_FIFO priority {priority}"


def lock_memory() -> str:
    """mlockall(MCL_CURRENT | MCL_FUTURE): no page faults in the loop; returns a note."""
    name = ctypes.util.find_library("c")
    if name is None:
        return "memory locking unavailable (no libc found)"
    libc = ctypes.CDLL(name, use_errno=True)
    if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
        return f"memory locking refused ({os.strerror(ctypes.get_errno())})"
    return "memory locked"


@contextmanager
def frozen_gc() -> Iterator[None]:
    """No garbage collection inside: existing objects are frozen, collection is off."""
    was_enabled = gc.isenabled()
    gc.collect()
    gc.freeze()
    gc.disable()
    try:
        yield
    finally:
        gc.unfreeze()
        if was_enabled:
            gc.enable()


#: The interpreter-lock hand-over interval while a loop is paced [s] (CPython's default is 5 ms).
SWITCH_INTERVAL_S = 0.0005


@contextmanager
def short_switch_interval(interval_s: float = SWITCH_INTERVAL_S) -> Iterator[None]:
    """Hand the interpreter lock over every ``interval_s`` inside.

    A thread that wakes for its cycle must get the lock from whichever thread holds it (the
    telemetry publisher, a command being checked): CPython asks for it back only every switch
    interval, 5 ms by default, which is five periods of a 1 kHz loop. Measured on the SCARA's
    realtime bench (service, Zenoh, co-hosted emulator and fault proxy in one process, 5 s):
    lateness at most 6.7 ms and 18 deadline misses with 5 ms, 0.69 ms and 1 miss with 0.5 ms.
    """
    previous = sys.getswitchinterval()
    sys.setswitchinterval(interval_s)
    try:
        yield
    finally:
        sys.setswitchinterval(previous)


def sleep_until(deadline_ns: int) -> int:
    """Sleep, then spin, until the monotonic clock reaches ``deadline_ns``; returns the time
    [ns] at wake-up (never before the deadline)."""
    clock = time.monotonic_ns
    remaining = deadline_ns - clock()
    if remaining > SPIN_NS:
        time.sleep((remaining - SPIN_NS) / 1e9)
    now = clock()
    while now < deadline_ns:
        now = clock()
    return now
