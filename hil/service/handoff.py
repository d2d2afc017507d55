"""The hand-off of requests between the command threads, the main thread and the loop thread.

A request (:mod:`hil.loop.requests`) goes to the running loop's inbox, taken at its next cycle
boundary, or, when no loop runs, to the main thread's queue. Which of the two is decided under
the service's small state lock (:attr:`Handoff.lock`) that the loop, the main thread and the estop take only
for a few assignments, so that a slow command never stalls a cycle or an estop. Whoever queued
a request waits for its answer until its deadline; past it, the request is withdrawn (never
carried out later) unless it is already under way.
"""

from __future__ import annotations

import queue
import threading
import time
from collections import deque

from hil.loop.requests import EstopRequest, LoopRequest

#: How much longer a committed request (under way when its deadline passed) is waited for [s].
COMMITTED_WAIT_S = 10.0


class Handoff:
    """The loop's inbox, the main thread's queue, and which of them takes a request now."""

    def __init__(self, lock: threading.Lock) -> None:
        #: The service's state lock, held for a few assignments only: by the loop, the main
        #: thread, the estop and the commands.
        self.lock = lock
        #: Requests for the running loop's next cycle boundary.
        self.inbox: deque[LoopRequest] = deque()
        #: Requests for the main thread between runs.
        self.main: queue.Queue[LoopRequest] = queue.Queue()
        #: A loop is running (enabling included) and takes requests from :attr:`inbox`.
        self._loop_active = False

    def to_loop_or_main(self, request: LoopRequest, first: bool = False) -> None:
        """Queue ``request`` for the running loop's next cycle boundary (``first``: before
        anything queued there), or for the main thread when no loop runs."""
        with self.lock:
            if self._loop_active:
                self.inbox.appendleft(request) if first else self.inbox.append(request)
                return
        self.main.put(request)

    def to_main(self, request: LoopRequest) -> None:
        """Queue ``request`` for the main thread (it starts a run, or clears a fault)."""
        self.main.put(request)

    def stop_first(self, request: LoopRequest) -> None:
        """Put ``request`` before anything in the loop's inbox, whether a loop runs or not
        (a start taken just now meets it at its first cycle boundary)."""
        self.inbox.appendleft(request)

    def loop_started(self) -> None:
        """From now on the loop takes the requests."""
        with self.lock:
            self._loop_active = True

    def loop_ended(self, ended: str) -> None:
        """No loop takes requests from now on: what is left in its inbox goes to the main
        thread (an estop: it zeroes and disables again, and answers) or is refused, naming
        how the run ``ended``."""
        with self.lock:
            self._loop_active = False
            left = list(self.inbox)
            self.inbox.clear()
        for request in left:
            if isinstance(request, EstopRequest):
                self.main.put(request)
            else:
                request.answer(False, f"run ended ({ended}) before it was applied")

    @staticmethod
    def wait(request: LoopRequest, deadline_ns: int) -> bool:
        """Wait for the answer to ``request`` until ``deadline_ns`` [monotonic ns]; past it,
        withdraw it unless it is committed, and then wait :data:`COMMITTED_WAIT_S` more.
        True when it was answered."""
        answered = request.done.wait(max(0.0, (deadline_ns - time.monotonic_ns()) / 1e9))
        if not answered and not request.withdraw():  # under way: it will be answered
            answered = request.done.wait(COMMITTED_WAIT_S)
        return answered
