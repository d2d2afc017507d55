"""Child processes that end with the process that started them.

``hil demo`` runs the recorder (and, over vcan0, the emulator) as processes of their own. A
demo killed outright (SIGKILL, as ``timeout`` does after its grace) runs no cleanup, and an
orphaned ``hil record --until-run-end`` would wait for ever, taking CPU from the next
realtime run. So the parent puts its pid into the child's environment (:func:`child_env`)
and the child, once it has its stop handler (:func:`watch_parent`):

- asks the Linux kernel to send it SIGTERM when its parent dies (``prctl(PR_SET_PDEATHSIG)``,
  armed by the child itself rather than in a ``preexec_fn``, which is unsafe in a parent
  that has threads, as the demo's Zenoh session does), then checks that the parent is still
  there, which covers a parent that died while the child was still importing;
- and, on any OS, looks every :data:`WATCH_PERIOD_S` whether its parent is still the process
  that started it.

Either way the child stops as it does on SIGTERM: the recorder closes its file so that it
reads back, the emulator prints its summary.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import signal
import sys
import threading
import time
from typing import Callable, Mapping

#: The environment variable that names the parent a child must not outlive (a pid).
PARENT_PID_ENV = "HIL_PARENT_PID"
#: How often the child looks whether its parent is still there [s].
WATCH_PERIOD_S = 0.5
#: ``prctl`` option: the signal the kernel sends this process when its parent thread exits.
PR_SET_PDEATHSIG = 1


def child_env(env: Mapping[str, str] | None = None) -> dict[str, str]:
    """The environment for a child that should end with this process: ``env`` (default this
    process's) with :data:`PARENT_PID_ENV` set to this process's pid."""
    environment = dict(os.environ if env is None else env)
    environment[PARENT_PID_ENV] = str(os.getpid())
    return environment


def parent_pid_from_env() -> int | None:
    """The pid of :data:`PARENT_PID_ENV`, taken out of the environment (so that this process's
    own children do not inherit it: their parent is this process); None when it is absent or
    not a positive number."""
    text = os.environ.pop(PARENT_PID_ENV, None)
    try:
        pid = int(text) if text is not None else 0
    except ValueError:
        return None
    return pid if pid > 0 else None


def set_parent_death_signal(signum: int = signal.SIGTERM) -> bool:
    """Ask the kernel to send ``signum`` to this process when its parent dies (Linux only);
    whether it was armed."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        return bool(libc.prctl(PR_SET_PDEATHSIG, ctypes.c_ulong(signum), 0, 0, 0) == 0)
    except (OSError, AttributeError):
        return False


def watch_parent(
    stop: Callable[[str], None],
    parent_pid: int | None = None,
    period_s: float = WATCH_PERIOD_S,
    getppid: Callable[[], int] = os.getppid,
    death_signal: bool = True,
) -> threading.Thread | None:
    """Call ``stop("parent exited")`` once the process that started this one is gone.

    Parameters
    ----------
    stop
        What a stop signal would call (it must be safe from another thread: set a flag).
    parent_pid
        The parent to outlive no longer; default :func:`parent_pid_from_env`. None there too:
        nothing is watched (a process started by hand or by a test).
    period_s
        How often the parent is looked for [s].
    getppid
        This process's parent pid (a test's stand-in).
    death_signal
        Also arm SIGTERM on the parent's death (:func:`set_parent_death_signal`).

    Returns
    -------
    The watching thread (a daemon), or None when nothing is watched or the parent was
    already gone (``stop`` has then been called).
    """
    parent = parent_pid if parent_pid is not None else parent_pid_from_env()
    if parent is None:
        return None
    if death_signal:
        set_parent_death_signal()
    if getppid() != parent:  # gone before the signal was armed: re-parented already
        stop("parent exited")
        return None

    def watch() -> None:
        while getppid() == parent:
            time.sleep(period_s)
        stop("parent exited")

    thread = threading.Thread(target=watch, name="hil-parent-watch", daemon=True)
    thread.start()
    return thread
