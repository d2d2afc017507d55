"""The controller service's telemetry publisher: the pump (:mod:`hil.telemetry.pump`) with the
Zenoh sink (:mod:`hil.telemetry.sinks.zenoh_sink`), and any further sinks beside it.

What the loop hands over, how it is paced, dropped and counted is the pump's; what goes on the
wire is the sink's (docs/zenoh.md, "The public interface").
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Callable

import zenoh

from hil.telemetry.keys import RigKeys
from hil.telemetry.pump import LOCKSTEP_BACKLOG, TelemetryPump
from hil.telemetry.sinks import TelemetrySink, open_sink

__all__ = ["LOCKSTEP_BACKLOG", "TelemetryPublisher"]


class TelemetryPublisher(TelemetryPump):
    """Publishes state, status, stats and events of one rig on Zenoh from its own thread.

    Parameters
    ----------
    session
        An open Zenoh session (the caller closes it).
    keys
        The rig's key expressions.
    forward_kinematics
        q [rad] → x [m] of the arm, for the samples' ``x_m``.
    period_s
        Control period [s], for deadline misses.
    lossless
        Lockstep: wait instead of dropping (:mod:`hil.telemetry.pump`).
    status
        Returns the current status message (called from the pump's thread at 1 Hz and when
        :meth:`status_changed` was called).
    bus_counters
        Returns (frames, data bytes) the controller put on and took off the bus so far.
    bitrate_bit_s
        The bus bit rate [bit/s], for the load.
    json_state
        Publish state samples in their JSON form instead of the binary layout.
    sinks
        Further sinks, after Zenoh's (:func:`hil.telemetry.sinks.open_sink`).
    """

    def __init__(
        self,
        session: zenoh.Session,
        keys: RigKeys,
        forward_kinematics: Callable[[tuple[float, float]], tuple[float, float]],
        period_s: float,
        lossless: bool,
        status: Callable[[], dict[str, Any]],
        bus_counters: Callable[[], tuple[int, int]],
        bitrate_bit_s: int,
        json_state: bool = False,
        sinks: Sequence[TelemetrySink] = (),
    ) -> None:
        self.keys = keys
        zenoh_sink = open_sink(
            "zenoh",
            session=session,
            keys=keys,
            forward_kinematics=forward_kinematics,
            lossless=lossless,
            json_state=json_state,
        )
        super().__init__((zenoh_sink, *sinks), period_s, lossless, status, bus_counters, bitrate_bit_s)
