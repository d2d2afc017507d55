"""The Zenoh sink: the rig's public interface (docs/zenoh.md, "The public interface").

State samples go to ``hil/<rig>/state`` in the binary layout of :mod:`hil.telemetry.state` (or
its JSON form), at priority DATA_HIGH, with congestion control DROP in realtime (a congested
link costs samples, never the loop's period) and BLOCK in lockstep (nothing is lost). Status,
stats and events go to their keys as JSON, always with BLOCK.
"""

from __future__ import annotations

from typing import Callable

import zenoh

from hil.telemetry import messages, state
from hil.telemetry.keys import RigKeys
from hil.telemetry.sinks import SinkClosed, TelemetrySink, Topic
from hil.telemetry.state import CycleSample


class ZenohSink(TelemetrySink):
    """Puts the telemetry of one rig on a Zenoh session.

    Parameters
    ----------
    session
        An open Zenoh session (the caller closes it).
    keys
        The rig's key expressions.
    forward_kinematics
        q [rad] → x [m] of the arm, for the samples' ``x_m``.
    lossless
        Lockstep: state samples with congestion control BLOCK instead of DROP.
    json_state
        Publish state samples in their JSON form instead of the binary layout.
    """

    def __init__(
        self,
        session: zenoh.Session,
        keys: RigKeys,
        forward_kinematics: Callable[[tuple[float, float]], tuple[float, float]],
        lossless: bool,
        json_state: bool = False,
    ) -> None:
        self.forward_kinematics = forward_kinematics
        self.json_state = json_state
        block, drop = zenoh.CongestionControl.BLOCK, zenoh.CongestionControl.DROP
        self._state_pub = session.declare_publisher(
            keys.state,
            congestion_control=block if lossless else drop,
            priority=zenoh.Priority.DATA_HIGH,
            encoding=zenoh.Encoding(state.JSON_ENCODING if json_state else state.BINARY_ENCODING),
        )
        self._pubs = {
            topic: session.declare_publisher(
                key, congestion_control=block, encoding=zenoh.Encoding(messages.JSON_ENCODING)
            )
            for topic, key in ((Topic.STATUS, keys.status), (Topic.STATS, keys.stats), (Topic.EVENTS, keys.events))
        }

    def put_sample(self, sample: CycleSample) -> None:
        """Encode and put one state sample."""
        payload = state.encode_cycle(sample, self.forward_kinematics)
        if self.json_state:
            payload = state.encode_json(state.decode(payload))
        try:
            self._state_pub.put(payload)
        except zenoh.ZError as error:
            raise SinkClosed(f"zenoh: {error}") from error

    def put_message(self, topic: Topic, payload: bytes) -> None:
        """Put a status, stats or event message on its key."""
        try:
            self._pubs[topic].put(payload)
        except zenoh.ZError as error:
            raise SinkClosed(f"zenoh: {error}") from error
