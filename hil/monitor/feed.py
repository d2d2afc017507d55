"""The Zenoh side of the monitor: subscribers on one rig's keys, drained by the caller.

No Python callback runs at the state rate: every subscriber has a channel handler and the
caller drains it with ``try_recv`` when it is ready (once per refresh, or every few ms).

- ``hil/<rig>/state``: a RingChannel in the live view (it keeps the newest samples if the
  view ever falls behind; size it well above the samples per refresh) or a FifoChannel when
  nothing may be lost (``--json``; a full FIFO holds zenoh's receive side back instead of
  dropping).
- ``hil/<rig>/status``, ``stats``, ``events``: small channels of the same kind.
- ``hil/<rig>/alive/*``: liveliness changes with ``history=True``, so tokens declared before
  the monitor started are reported too (PUT: alive, DELETE: gone).
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import zenoh

from hil.monitor.discovery import process_of
from hil.monitor.model import MonitorState
from hil.telemetry.keys import RigKeys
from hil.telemetry.state import StateDecodeError, decode_payload

#: Capacity of the message channels (status, stats, events, liveliness).
MESSAGE_CAPACITY = 256


@dataclass(frozen=True)
class Received:
    """One thing that arrived.

    Attributes
    ----------
    key
        Its key expression, e.g. ``hil/scara/state``.
    value
        The decoded state sample or JSON message; None when it could not be decoded.
    error
        Why it could not be decoded, else None.
    """

    key: str
    value: dict[str, Any] | None
    error: str | None = None


class RigFeed:
    """Subscribers on one rig's state, status, stats, events and liveliness tokens.

    Parameters
    ----------
    session
        An open session; the feed's subscribers end when it is closed or at :meth:`close`.
    rig
        The rig's name.
    state_capacity
        Samples the state channel holds between two drains.
    lossless
        FifoChannels (nothing dropped, zenoh waits when full) instead of RingChannels
        (the oldest dropped when full).
    """

    def __init__(self, session: zenoh.Session, rig: str, state_capacity: int = 4096, lossless: bool = False) -> None:
        self.keys = RigKeys(rig)

        def channel(capacity: int) -> Any:
            return zenoh.handlers.FifoChannel(capacity) if lossless else zenoh.handlers.RingChannel(capacity)

        self._state = session.declare_subscriber(self.keys.state, channel(state_capacity))
        self._messages = [
            session.declare_subscriber(key, channel(MESSAGE_CAPACITY))
            for key in (self.keys.status, self.keys.stats, self.keys.events)
        ]
        self._alive = session.liveliness().declare_subscriber(
            self.keys.alive, zenoh.handlers.FifoChannel(MESSAGE_CAPACITY), history=True
        )

    def state(self) -> Iterator[Received]:
        """The state samples queued now, oldest first (stops when the channel is empty)."""
        while (sample := self._state.try_recv()) is not None:
            key = str(sample.key_expr)
            try:
                yield Received(key, decode_payload(sample.payload.to_bytes(), str(sample.encoding)))
            except StateDecodeError as error:
                yield Received(key, None, str(error))

    def messages(self) -> Iterator[Received]:
        """The status, stats and event messages queued now, each channel oldest first."""
        for subscriber in self._messages:
            while (sample := subscriber.try_recv()) is not None:
                key = str(sample.key_expr)
                try:
                    message = json.loads(sample.payload.to_bytes())
                except (ValueError, UnicodeDecodeError) as error:
                    yield Received(key, None, f"not JSON: {error}")
                    continue
                if isinstance(message, dict):
                    yield Received(key, message)
                else:
                    yield Received(key, None, f"expected a JSON object, got {type(message).__name__}")

    def liveliness(self) -> Iterator[tuple[str, bool]]:
        """(token key expression, alive) for each liveliness change queued now, in order."""
        while (sample := self._alive.try_recv()) is not None:
            yield str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT

    def drain_into(self, model: MonitorState, now_s: float) -> None:
        """Move everything queued into ``model`` (arrival time ``now_s`` [s]); the state
        samples go to a new window."""
        model.begin_window(now_s)
        for received in self.state():
            if received.value is None:
                model.undecodable += 1
            else:
                model.add_sample(received.value, now_s)
        for received in self.messages():
            if received.value is None:
                model.undecodable += 1
            elif received.key == self.keys.status:
                model.set_status(received.value, now_s)
            elif received.key == self.keys.stats:
                model.set_stats(received.value, now_s)
            else:
                model.add_event(received.value)
        for key, alive in self.liveliness():
            model.set_alive(process_of(key), alive)

    def close(self) -> None:
        """Undeclare the subscribers (closing the session does it too)."""
        for subscriber in (self._state, *self._messages, self._alive):
            try:
                subscriber.undeclare()  # type: ignore[no-untyped-call]  # unannotated in zenoh 1.10's stub
            except zenoh.ZError:  # the session is already closed
                pass
