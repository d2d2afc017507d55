"""What a realtime loop asks of the operating system, each step optional and reported.

A realtime run takes SCHED_FIFO for the loop's thread and locks the process's memory by
default, where the process may (root, CAP_SYS_NICE or RLIMIT_RTPRIO for the priority;
CAP_IPC_LOCK or an unlimited RLIMIT_MEMLOCK for the memory): :func:`choose_realtime` decides
from the limits :func:`query_limits` reads, :func:`realtime_thread` applies the choice and
says in one line what it took, or why not and how to allow it. Where either is refused the
loop still runs. The priority is the calling thread's alone (``sched_setscheduler(0, …)`` on
Linux sets the calling thread), taken with SCHED_RESET_ON_FORK so that every thread or
process it starts afterwards (Zenoh's, the telemetry publisher, a recorder) begins at normal
priority. A co-hosted emulator has no thread of its own: it runs inside the loop thread's bus
calls, at its priority.

The garbage collector is frozen for the run: collections would otherwise stop the loop for
milliseconds at random.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import os
import resource
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass
from errno import EINVAL
from typing import Iterator

#: mlockall flags (Linux <sys/mman.h>)
MCL_CURRENT = 1
MCL_FUTURE = 2
MCL_ONFAULT = 4

#: Capability bits (Linux <linux/capability.h>)
CAP_IPC_LOCK = 14
CAP_SYS_NICE = 23

#: The SCHED_FIFO priority a realtime run takes unless told otherwise (``--rt-priority``).
DEFAULT_PRIORITY = 50

#: At normal priority the last stretch before a deadline is spun rather than slept [ns]: a
#: normal thread's sleep ends up to its timer slack (50 µs) late, on top of the wake-up. At
#: SCHED_FIFO nothing is spun (the kernel gives a realtime thread no timer slack, and a spinning
#: realtime thread would keep everything else at normal priority off its core).
SPIN_NS = 100_000

#: Policies under which :func:`sleep_until` sleeps all the way to the deadline.
_REALTIME_POLICIES = frozenset(
    p for p in (getattr(os, "SCHED_FIFO", None), getattr(os, "SCHED_RR", None)) if p is not None
)
_RESET_ON_FORK = getattr(os, "SCHED_RESET_ON_FORK", 0)


@dataclass(frozen=True)
class RealtimeLimits:
    """What this process may ask of the scheduler and of memory (:func:`query_limits`).

    Attributes
    ----------
    cap_sys_nice, cap_ipc_lock
        Whether the effective capabilities hold CAP_SYS_NICE (any SCHED_FIFO priority) and
        CAP_IPC_LOCK (lock any amount of memory); root holds both unless they were dropped.
    rtprio_limit
        RLIMIT_RTPRIO's soft limit: the highest SCHED_FIFO priority without CAP_SYS_NICE.
    memlock_limit_bytes
        RLIMIT_MEMLOCK's soft limit [bytes]; None when unlimited.
    fifo_max
        ``sched_get_priority_max(SCHED_FIFO)``; 0 where the OS has no SCHED_FIFO.
    """

    cap_sys_nice: bool
    cap_ipc_lock: bool
    rtprio_limit: int
    memlock_limit_bytes: int | None
    fifo_max: int

    @property
    def max_priority(self) -> int:
        """The highest SCHED_FIFO priority this process may take; 0: none."""
        if self.fifo_max <= 0:
            return 0
        return self.fifo_max if self.cap_sys_nice else min(self.rtprio_limit, self.fifo_max)

    @property
    def may_lock_memory(self) -> bool:
        """Whether mlockall of the whole process, now and to come, is allowed. With a finite
        RLIMIT_MEMLOCK it is not: MCL_FUTURE would make allocations (a thread's stack) fail
        once the limit is reached, so a finite limit counts as a refusal."""
        return self.cap_ipc_lock or self.memlock_limit_bytes is None


def query_limits() -> RealtimeLimits:
    """The OS query behind :func:`choose_realtime`: capabilities, rlimits, SCHED_FIFO's range."""
    caps = _effective_capabilities()
    if caps is None:  # no /proc: root is taken to hold every capability
        nice = lock = os.geteuid() == 0
    else:
        nice, lock = bool(caps >> CAP_SYS_NICE & 1), bool(caps >> CAP_IPC_LOCK & 1)
    rtprio = resource.getrlimit(resource.RLIMIT_RTPRIO)[0] if hasattr(resource, "RLIMIT_RTPRIO") else 0
    memlock = resource.getrlimit(resource.RLIMIT_MEMLOCK)[0]
    try:
        fifo_max = os.sched_get_priority_max(os.SCHED_FIFO)
    except (AttributeError, OSError):
        fifo_max = 0
    return RealtimeLimits(
        cap_sys_nice=nice,
        cap_ipc_lock=lock,
        rtprio_limit=99 if rtprio == resource.RLIM_INFINITY else int(rtprio),
        memlock_limit_bytes=None if memlock == resource.RLIM_INFINITY else int(memlock),
        fifo_max=fifo_max,
    )


def _effective_capabilities() -> int | None:
    try:
        with open("/proc/self/status", encoding="ascii") as status:
            for line in status:
                if line.startswith("CapEff:"):
                    return int(line.split()[1], 16)
    except OSError:
        pass
    return None


@dataclass(frozen=True)
class RealtimeChoice:
    """What a run will ask for: :func:`choose_realtime`'s answer.

    Attributes
    ----------
    priority
        The SCHED_FIFO priority to take for the loop's thread; 0: stay at normal priority.
    lock_memory
        Whether to mlockall the process.
    remarks
        Why less was chosen than a realtime run takes by default, one phrase each.
    how_to
        How to allow what was refused ("" when nothing was).
    realtime
        Whether the run is paced by the wall clock (a lockstep run takes no priority).
    """

    priority: int
    lock_memory: bool
    remarks: tuple[str, ...] = ()
    how_to: str = ""
    realtime: bool = True


def choose_realtime(
    realtime: bool, priority: int | None, lock_memory: bool | None, limits: RealtimeLimits, python: str | None = None
) -> RealtimeChoice:
    """Decide the loop's priority and memory locking: a pure function of the request and limits.

    Parameters
    ----------
    realtime
        The run is paced by the wall clock; lockstep runs never take a priority.
    priority
        ``--rt-priority``: None for the default (:data:`DEFAULT_PRIORITY` where permitted, lowered
        to RLIMIT_RTPRIO where that is lower), 0 to opt out, 1..99 for that priority.
    lock_memory
        ``--lock-memory`` (True), ``--no-lock-memory`` (False), or None: lock along with a
        priority that is taken.
    limits
        What the process may do (:func:`query_limits`).
    python
        The interpreter to name in the ``setcap`` hint (default: this one).

    Raises
    ------
    ValueError
        For a priority outside 0..99, or one given for a lockstep run.
    """
    if priority is not None and not 0 <= priority <= 99:
        raise ValueError("--rt-priority must be 0..99 (0: normal priority)")
    if not realtime and priority:
        raise ValueError(f"--rt-priority {priority} is for realtime runs (this one is lockstep: give --realtime)")
    notes: list[str] = []  # why less than the default, asked for
    refusals: list[str] = []  # why less than asked for, refused
    taken = 0
    if not realtime:
        pass  # lockstep runs back to back: a realtime priority would only keep others off the core
    elif priority == 0:
        notes.append("--rt-priority 0")
    else:
        asked = DEFAULT_PRIORITY if priority is None else priority
        allowed = limits.max_priority
        if asked <= allowed:
            taken = asked
        elif priority is None and allowed > 0:
            taken = allowed
            notes.append(f"{DEFAULT_PRIORITY} lowered to RLIMIT_RTPRIO {allowed}")
        else:
            refusals.append(_fifo_refusal(asked, limits))
    wants_lock = lock_memory if lock_memory is not None else taken > 0
    lock = wants_lock and limits.may_lock_memory
    if wants_lock and not lock:
        refusals.append(_memlock_refusal(limits))
    return RealtimeChoice(taken, lock, tuple(notes + refusals), _how_to(python) if refusals else "", realtime)


def _fifo_refusal(priority: int, limits: RealtimeLimits) -> str:
    if limits.fifo_max <= 0:
        return "SCHED_FIFO not available on this OS"
    if limits.rtprio_limit > 0:
        return f"SCHED_FIFO {priority} is above RLIMIT_RTPRIO {limits.rtprio_limit} and there is no CAP_SYS_NICE"
    return "SCHED_FIFO needs root, CAP_SYS_NICE or RLIMIT_RTPRIO ≥ 1 (here RLIMIT_RTPRIO 0, no CAP_SYS_NICE)"


def _memlock_refusal(limits: RealtimeLimits) -> str:
    mb = (limits.memlock_limit_bytes or 0) / 2**20
    return f"mlockall needs CAP_IPC_LOCK or an unlimited RLIMIT_MEMLOCK (here {mb:g} MB)"


def _how_to(python: str | None = None) -> str:
    python = python or os.path.realpath(sys.executable)
    return (
        f"to allow it: sudo setcap cap_sys_nice,cap_ipc_lock+ep {python}, or `rtprio 50` and `memlock unlimited` "
        "for the user in /etc/security/limits.conf (then `ulimit -r` says 50, `ulimit -l` unlimited)"
    )


@dataclass(frozen=True)
class RealtimeTaken:
    """What :func:`realtime_thread` got from the OS, and the one line that says so."""

    priority: int
    memory_locked: bool
    line: str


def describe_realtime(choice: RealtimeChoice, priority: int, memory_locked: bool, errors: tuple[str, ...] = ()) -> str:
    """The one line on what a run took: ``realtime: SCHED_FIFO 50 on the loop's thread, memory
    locked``, or what it runs without, why, and how to allow it; "" for a lockstep run that
    asked for nothing."""
    if not choice.realtime and not choice.remarks and not memory_locked and not errors:
        return ""
    what = f"SCHED_FIFO {priority} on the loop's thread" if priority else "normal priority"
    what += ", memory locked" if memory_locked else ", memory not locked"
    why = list(choice.remarks) + list(errors)
    line = f"{'realtime' if choice.realtime else 'lockstep'}: {what}"
    if why:
        line += f" ({'; '.join(why)})"
    how_to = choice.how_to or (_how_to() if errors else "")
    if how_to:
        line += f"; {how_to}; --rt-priority 0 to run at normal priority on purpose"
    return line


@contextmanager
def realtime_thread(choice: RealtimeChoice) -> Iterator[RealtimeTaken]:
    """Take ``choice`` for the calling thread (priority) and the process (memory); yields what
    was taken and its line, and puts the thread's scheduling back and unlocks memory after.

    The kernel may still refuse what the limits allow (a container's cgroup without a realtime
    budget refuses SCHED_FIFO even to root): the line says so and the run goes on without it.
    """
    errors: list[str] = []
    previous = _current_policy()
    priority = 0
    if choice.priority:
        error = _take_fifo(choice.priority)
        if error:
            errors.append(
                f"SCHED_FIFO {choice.priority} refused: {error} (in a container, its cgroup needs a "
                "realtime budget, e.g. docker run --cpu-rt-runtime)"
            )
        else:
            priority = choice.priority
    locked = False
    if choice.lock_memory:
        error = _mlockall()
        if error:
            errors.append(f"memory locking refused: {error}")
        else:
            locked = True
    try:
        yield RealtimeTaken(priority, locked, describe_realtime(choice, priority, locked, tuple(errors)))
    finally:
        if locked:
            _munlockall()
        if priority and previous is not None:
            _restore_policy(*previous)


def _current_policy() -> tuple[int, int] | None:
    try:
        return os.sched_getscheduler(0), os.sched_getparam(0).sched_priority
    except (AttributeError, OSError):
        return None


def _take_fifo(priority: int) -> str | None:
    """SCHED_FIFO at ``priority`` for the calling thread, reset for every thread or process it
    starts from now on; None, or why the kernel refused."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO | _RESET_ON_FORK, os.sched_param(priority))
    except (AttributeError, OSError) as error:
        return str(error)
    return None


def _restore_policy(policy: int, priority: int) -> None:
    try:
        os.sched_setscheduler(0, policy, os.sched_param(priority))
    except PermissionError:  # without CAP_SYS_NICE the reset-on-fork flag cannot be cleared
        os.sched_setscheduler(0, policy | _RESET_ON_FORK, os.sched_param(priority))


def _libc() -> ctypes.CDLL | None:
    name = ctypes.util.find_library("c")
    return None if name is None else ctypes.CDLL(name, use_errno=True)


def _mlockall() -> str | None:
    """mlockall(MCL_CURRENT | MCL_FUTURE | MCL_ONFAULT): every page the process has touched or
    will touch stays resident, and none is made resident before it is touched. Without
    MCL_ONFAULT (Linux < 4.4 refuses it: EINVAL, and then it is left out) every mapping is
    populated at once: ``hil serve --in-process`` went from 62 to 240 MB resident, its
    threads' stacks and libraries' unused pages, for nothing the loop touches (the loop's
    per-cycle arrays are written before its first cycle)."""
    libc = _libc()
    if libc is None:
        return "no libc found"
    if libc.mlockall(MCL_CURRENT | MCL_FUTURE | MCL_ONFAULT) == 0:
        return None
    errno = ctypes.get_errno()
    if errno == EINVAL and libc.mlockall(MCL_CURRENT | MCL_FUTURE) == 0:
        return None
    return os.strerror(ctypes.get_errno() if errno == EINVAL else errno)


def _munlockall() -> None:
    libc = _libc()
    if libc is not None:
        libc.munlockall()


def set_rt_priority(priority: int) -> str:
    """Ask for SCHED_FIFO at ``priority`` (1..99) for the calling thread, for good (threads and
    processes it starts afterwards begin at normal priority); returns a one-line note."""
    error = _take_fifo(priority)
    if error:
        return f"SCHED_FIFO {priority} refused ({error}); running at normal priority"
    return f"SCHED_FIFO priority {priority}"


def lock_memory() -> str:
    """Lock the process's memory for good (:func:`_mlockall`): no page faults in the loop;
    returns a note."""
    error = _mlockall()
    if error == "no libc found":
        return "memory locking unavailable (no libc found)"
    return f"memory locking refused ({error})" if error else "memory locked"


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


def spin_window_ns(policy: int | None) -> int:
    """How much of a wait :func:`sleep_until` spins under scheduling ``policy`` [ns]: none under
    SCHED_FIFO or SCHED_RR, :data:`SPIN_NS` otherwise (or where the policy is unknown)."""
    return 0 if policy is not None and policy & ~_RESET_ON_FORK in _REALTIME_POLICIES else SPIN_NS


_sched_getscheduler = getattr(os, "sched_getscheduler", None)


def sleep_until(deadline_ns: int, spin_ns: int | None = None) -> int:
    """Wait until the monotonic clock reaches ``deadline_ns``; returns the time [ns] at wake-up
    (never before the deadline).

    Sleeps (CPython 3.11's ``time.sleep`` is ``clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)``),
    then spins the last ``spin_ns``; by default that is :func:`spin_window_ns` of the calling
    thread's policy (one syscall, under 1 µs): a thread at SCHED_FIFO sleeps all the way and
    never spins.
    """
    if spin_ns is None:
        spin_ns = spin_window_ns(_sched_getscheduler(0) if _sched_getscheduler is not None else None)
    clock = time.monotonic_ns
    remaining = deadline_ns - clock()
    if remaining > spin_ns:
        time.sleep((remaining - spin_ns) / 1e9)
    now = clock()
    while now < deadline_ns:  # at SCHED_FIFO only if the sleep ended a hair early (it does not)
        if not spin_ns:
            time.sleep((deadline_ns - now) / 1e9)
        now = clock()
    return now
