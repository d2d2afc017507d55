"""A ``hil`` subcommand run as a process by a test, its stderr read line by line on a thread."""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

from hil.host.parent_watch import child_env

ROOT = Path(__file__).resolve().parents[1]


class HilProcess:
    """``python -m hil ARGS…`` from the repository's root.

    Parameters
    ----------
    args
        The subcommand and its arguments.
    stdout
        Where its stdout goes (``subprocess.PIPE`` to read it after :meth:`stop`).
    """

    def __init__(self, *args: str, stdout: Any = subprocess.DEVNULL) -> None:
        self.process = subprocess.Popen(
            [sys.executable, "-m", "hil", *args],
            cwd=ROOT,
            stdout=stdout,
            stderr=subprocess.PIPE,
            text=True,
            env=child_env(),
        )
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.process.stderr is not None
        for line in self.process.stderr:
            self.lines.append(line.rstrip("\n"))

    def wait_for(self, pattern: str, timeout_s: float = 20.0, since: int = 0) -> str:
        """The first stderr line from line ``since`` on matching the regular expression
        ``pattern``; waits up to ``timeout_s`` [s], or until the process exited and its
        stderr was read to the end."""
        deadline = time.monotonic() + timeout_s
        while True:
            exited = self.process.poll() is not None
            if exited:
                self._reader.join(2.0)
            for line in self.lines[since:]:
                if re.search(pattern, line):
                    return line
            if exited or time.monotonic() > deadline:
                raise AssertionError(f"no line matching {pattern!r}; stderr: {self.lines}")
            time.sleep(0.02)

    def stop(self, timeout_s: float = 20.0) -> int:
        """SIGTERM, then the exit status (a kill after ``timeout_s`` [s], and the timeout raised)."""
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
        try:
            return self.process.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.kill()
            raise
        finally:
            self._reader.join(5.0)

    def kill(self) -> None:
        """SIGKILL if it still runs."""
        if self.process.poll() is None:
            self.process.kill()
            self.process.wait(10.0)
