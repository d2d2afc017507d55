"""A passive listener on a CAN bus for the recorder: its own thread, a bounded hand-off queue.

python-can's ``recv`` blocks, so it runs on a daemon thread that only appends
``(receive_ns, message)`` to a deque; the recorder's main thread pops them between Zenoh
samples. Nothing is ever sent on the bus. When the main thread falls so far behind that the
queue holds :data:`QUEUE_FRAMES` frames, further frames are counted as dropped, not kept.
"""

from __future__ import annotations

import base64
import threading
import time
from collections import deque
from typing import Any

import can

#: Frames the hand-off queue holds before new ones are dropped (about 6 s of a busy 1 Mbit/s bus).
QUEUE_FRAMES = 65536
#: How often the thread looks at its stop flag while the bus is silent [s].
POLL_S = 0.1


def frame_json(message: can.Message) -> dict[str, Any]:
    """The recording's JSON form of a CAN frame (schema :data:`hil.recording.writer.CAN_SCHEMA`)."""
    return {
        "timestamp": float(message.timestamp),
        "id": int(message.arbitration_id),
        "extended": bool(message.is_extended_id),
        "dlc": int(message.dlc),
        "data": base64.b64encode(bytes(message.data)).decode(),
        "is_error": bool(message.is_error_frame),
        "is_remote": bool(message.is_remote_frame),
        "is_rx": bool(message.is_rx),
    }


class CanTap:
    """Receive every frame of ``bus`` on a thread of its own.

    Parameters
    ----------
    bus
        An open python-can bus; the tap only receives. It does not shut the bus down.
    queue_frames
        Capacity of the hand-off queue.

    Attributes
    ----------
    queue
        ``(receive_ns, message)`` pairs, oldest first; CLOCK_MONOTONIC [ns].
    dropped
        Frames not queued because the queue was full.
    error
        Why the thread stopped early (the bus failed), or None.
    """

    def __init__(self, bus: can.BusABC, queue_frames: int = QUEUE_FRAMES) -> None:
        self.bus = bus
        self.queue: deque[tuple[int, can.Message]] = deque()
        self.queue_frames = queue_frames
        self.dropped = 0
        self.received = 0
        self.error: str | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._receive, name="hil-record-can", daemon=True)

    def start(self) -> None:
        """Start receiving."""
        self._thread.start()

    def stop(self, timeout_s: float = 1.0) -> None:
        """Ask the thread to end and wait for it (at most ``timeout_s``)."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout_s)

    def _receive(self) -> None:
        clock, queue, bus = time.monotonic_ns, self.queue, self.bus
        while not self._stop.is_set():
            try:
                message = bus.recv(timeout=POLL_S)
            except (can.CanError, OSError, ValueError) as error:
                self.error = f"CAN receive failed: {error}"
                return
            if message is None:
                continue
            self.received += 1
            if len(queue) >= self.queue_frames:
                self.dropped += 1
            else:
                queue.append((clock(), message))
