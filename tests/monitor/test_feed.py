"""The monitor's Zenoh side against real loopback sessions: the hub publishes, the client's
feed drains into a model (in one process, so no subprocess start-up)."""

from __future__ import annotations

import math
import time
from typing import Any

import zenoh

from hil.monitor.feed import RigFeed
from hil.monitor.model import MonitorState
from hil.telemetry import messages, state
from hil.telemetry.keys import RigKeys

RIG = "feedrig"
KEYS = RigKeys(RIG)


def encoded(run: int, cycle: int) -> bytes:
    return state.encode(
        run,
        cycle,
        0,
        cycle * 1e-3,
        0,
        0,
        0,
        0,
        (0.1, 0.2),
        (0.0, 0.0),
        (math.nan, math.nan),
        (0.3, 0.2),
        (0.3, 0.2),
        (0.001, 0.002),
        (1.0, 2.0),
        (0.1, 0.2),
        (False, True),
    )


def drain_until(feed: RigFeed, model: MonitorState, done: Any, timeout_s: float = 3.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not done(model):
        assert time.monotonic() < deadline, "the feed never delivered"
        time.sleep(0.02)
        feed.drain_into(model, time.monotonic())


def test_feed_fills_the_model_with_state_status_stats_events_and_tokens(hub_session, client_session):
    feed = RigFeed(client_session, RIG, state_capacity=64)
    model = MonitorState(RIG)
    token = hub_session.liveliness().declare_token(KEYS.alive_token("emulator"))
    drain_until(feed, model, lambda m: m.alive["emulator"] is True)  # the routes are up
    publisher = hub_session.declare_publisher(KEYS.state, encoding=zenoh.Encoding(state.BINARY_ENCODING))
    for cycle in range(50):
        publisher.put(encoded(1, cycle))
    json_sample = state.decode(encoded(2, 0))
    hub_session.put(KEYS.state, state.encode_json(json_sample), encoding=zenoh.Encoding(state.JSON_ENCODING))
    hub_session.put(KEYS.state, b"short")
    hub_session.put(KEYS.status, messages.dumps({"rig": RIG, "mode": "fault"}))
    hub_session.put(KEYS.stats, messages.dumps({"deadline_misses": 4}))
    hub_session.put(KEYS.events, messages.dumps(messages.event("fault", "elbow", 5)))
    hub_session.put(KEYS.events, b"[1, 2]")
    drain_until(feed, model, lambda m: m.counter.received == 51 and m.events and m.undecodable == 2)
    assert (model.counter.gaps, model.counter.backwards) == (0, 0)
    assert model.latest is not None and model.latest["run"] == 2 and model.latest["saturated"] == (False, True)
    assert model.status == {"rig": RIG, "mode": "fault"} and model.stats == {"deadline_misses": 4}
    assert [e["message"] for e in model.events] == ["elbow"]
    token.undeclare()
    drain_until(feed, model, lambda m: m.alive["emulator"] is False)
    feed.close()


def test_a_ring_keeps_the_newest_samples_when_the_view_falls_behind(hub_session, client_session):
    feed = RigFeed(client_session, RIG, state_capacity=16)
    model = MonitorState(RIG)
    token = hub_session.liveliness().declare_token(KEYS.alive_token("controller"))
    drain_until(feed, model, lambda m: m.alive["controller"] is True)
    publisher = hub_session.declare_publisher(KEYS.state, congestion_control=zenoh.CongestionControl.BLOCK)
    for cycle in range(100):
        publisher.put(encoded(1, cycle))
    time.sleep(0.3)
    feed.drain_into(model, time.monotonic())
    cycles = [s["cycle"] for s in model.window]
    assert 0 < len(cycles) <= 16 and cycles == list(range(100 - len(cycles), 100))  # the oldest were dropped
    token.undeclare()
    feed.close()


def test_lossless_feed_keeps_everything(hub_session, client_session):
    feed = RigFeed(client_session, RIG, state_capacity=4096, lossless=True)
    model = MonitorState(RIG)
    token = hub_session.liveliness().declare_token(KEYS.alive_token("controller"))
    drain_until(feed, model, lambda m: m.alive["controller"] is True)
    publisher = hub_session.declare_publisher(KEYS.state, congestion_control=zenoh.CongestionControl.BLOCK)
    for cycle in range(2000):
        publisher.put(encoded(1, cycle))
    drain_until(feed, model, lambda m: m.counter.received >= 2000)
    assert (model.counter.received, model.counter.gaps) == (2000, 0)
    token.undeclare()
    feed.close()
