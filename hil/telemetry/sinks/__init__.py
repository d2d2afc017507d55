"""Telemetry sinks: where the pump (:mod:`hil.telemetry.pump`) puts what the loop produced.

A sink gets every state sample the pump drains, in order, as the loop's :class:`CycleSample`
(it encodes it as it needs: :func:`hil.telemetry.state.encode_cycle` gives the public binary
layout), and every status, stats and event message as the JSON bytes of
:mod:`hil.telemetry.messages`. It is called from the pump's thread only, never from the loop's.

Sinks are found by name in :data:`SINKS` (python-can's ``BACKENDS`` is the model): a new one, a
live Foxglove view say, is a module here with a :class:`TelemetrySink` and one line in the
table; the loop and the pump do not change (docs/architecture.md, "Where to add a telemetry
sink").
"""

from __future__ import annotations

import importlib
from abc import ABC, abstractmethod
from enum import StrEnum
from typing import Any

from hil.telemetry.state import CycleSample


class Topic(StrEnum):
    """The messages besides the state samples, by the last chunk of their key expression
    (``hil/<rig>/<topic>``, :class:`hil.telemetry.keys.RigKeys`)."""

    STATUS = "status"
    STATS = "stats"
    EVENTS = "events"


class SinkClosed(Exception):
    """Raised by a sink whose destination is gone for good (its Zenoh session closed): nothing
    more can be published, and the pump's thread ends. A sink that only lost a client (a viewer
    disconnected) does not raise it."""


class TelemetrySink(ABC):
    """One destination of the telemetry."""

    @abstractmethod
    def put_sample(self, sample: CycleSample) -> None:
        """One cycle's state sample. Must not block in realtime (drop instead); may block in
        lockstep, where every sample is to be delivered.

        Raises
        ------
        SinkClosed
            The destination is gone.
        """

    @abstractmethod
    def put_message(self, topic: Topic, payload: bytes) -> None:
        """A status, stats or event message (JSON bytes, :func:`hil.telemetry.messages.dumps`).

        Raises
        ------
        SinkClosed
            The destination is gone.
        """

    def close(self) -> None:
        """The pump stopped: release what the sink holds (the caller still owns the session)."""


#: Sink name → (module, class), imported when first opened.
SINKS: dict[str, tuple[str, str]] = {
    "zenoh": ("hil.telemetry.sinks.zenoh_sink", "ZenohSink"),
}


def open_sink(name: str, **options: Any) -> TelemetrySink:
    """The sink registered as ``name`` in :data:`SINKS`, constructed with ``options``.

    Raises
    ------
    ValueError
        When no sink of that name is registered (the message lists those that are).
    """
    try:
        module_name, class_name = SINKS[name]
    except KeyError:
        raise ValueError(f"no telemetry sink {name!r} (known: {', '.join(sorted(SINKS))})") from None
    sink: TelemetrySink = getattr(importlib.import_module(module_name), class_name)(**options)
    return sink
