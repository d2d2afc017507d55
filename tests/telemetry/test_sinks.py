"""The telemetry pump and its sinks. The Zenoh sink puts exactly the bytes, on exactly the keys
and with exactly the publisher options, that the publisher put before it was split into a pump
and sinks: ``golden/zenoh_publisher.json`` was captured from that publisher (the same inputs,
the same sequence of calls, a recording session) and is checked here through a recording
session and through a real one over loopback. Also: the pump's wake-ups, further sinks beside
Zenoh, a sink whose session closed, and the registry of sinks by name."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest

from hil.telemetry import pump
from hil.telemetry.keys import RigKeys
from hil.telemetry.publisher import TelemetryPublisher
from hil.telemetry.sinks import SINKS, SinkClosed, TelemetrySink, Topic, open_sink
from hil.telemetry.sinks.zenoh_sink import ZenohSink
from hil.telemetry.state import CycleSample
from hil_common.robots import load_robot

#: Inputs and outputs of the publisher before the split (NaN and ±inf in Python's json form).
GOLDEN = json.loads((Path(__file__).parent / "golden" / "zenoh_publisher.json").read_text())
SAMPLES = [CycleSample(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}) for d in GOLDEN["inputs"]]
VARIANTS = [(lossless, json_state) for lossless in (False, True) for json_state in (False, True)]
KEYS = RigKeys("scara")
FORWARD_KINEMATICS = load_robot("scara").arm.forward_kinematics


def golden(lossless: bool, json_state: bool) -> list[list[Any]]:
    return GOLDEN["outputs"][f"lossless={lossless},json_state={json_state}"]


class RecordingSession:
    """Stands in for a Zenoh session: logs each publisher declared (key, options) and each put."""

    def __init__(self) -> None:
        self.log: list[list[Any]] = []

    def declare_publisher(self, key: str, **options: Any) -> Any:
        self.log.append(["declare", key, {k: str(v) for k, v in sorted(options.items())}])
        return SimpleNamespace(put=lambda payload: self.log.append(["put", key, bytes(payload).hex()]))


def fake_clock(monkeypatch: pytest.MonkeyPatch) -> None:
    """The events' stamps as at the capture: 7 s, then 1 µs more per reading."""
    ticks = iter(range(7_000_000_000, 8_000_000_000, 1_000))
    monkeypatch.setattr(pump, "time", SimpleNamespace(monotonic_ns=lambda: next(ticks)))


def publisher(session: Any, lossless: bool, json_state: bool, bus: list[tuple[int, int]]) -> TelemetryPublisher:
    statuses = iter(range(100))
    return TelemetryPublisher(
        session,
        KEYS,
        FORWARD_KINEMATICS,
        0.001,
        lossless,
        status=lambda: {"mode": "idle", "n": next(statuses), "x": math.nan, "l": [1.5, math.inf]},
        bus_counters=lambda: bus[0],
        bitrate_bit_s=1_000_000,
        json_state=json_state,
    )


def drive(pub: TelemetryPublisher, bus: list[tuple[int, int]]) -> None:
    """The capture's calls, without the thread: samples (a gap of two cycles, a new run, a
    clamped compute time, NaN and ±inf), events, drains with their status, and stats over two
    windows and an empty one."""
    for sample in SAMPLES[:4]:
        pub.samples.append(sample)
    pub.event("mode", "service up", mode="idle")
    pub.stop()
    pub._stats_at_ns, pub._bus_at_stats = 1_000, (10, 50)
    bus[0] = (1010, 6050)
    pub._put_stats(1_001_000_000)
    for sample in SAMPLES[4:]:
        pub.samples.append(sample)
    pub.event("run-end", "run 1 ended", "warning", run=1, result={"cycles": 3, "e": math.nan, "v": [1.5, -math.inf]})
    pub.event("fault", "x", "error")
    pub.stop()
    bus[0] = (1510, 7050)
    pub._put_stats(1_501_000_000)
    pub._put_stats(2_001_000_000)


@pytest.mark.parametrize("lossless, json_state", VARIANTS)
def test_the_zenoh_sink_declares_and_puts_what_the_publisher_did_before_the_split(monkeypatch, lossless, json_state):
    fake_clock(monkeypatch)
    session, bus = RecordingSession(), [(10, 50)]
    pub = publisher(session, lossless, json_state, bus)
    drive(pub, bus)
    assert session.log + [["counters", pub.published, pub.dropped]] == golden(lossless, json_state)


@pytest.mark.parametrize("lossless, json_state", [(False, False), (True, True)])
def test_over_loopback_a_subscriber_receives_the_golden_bytes_on_the_golden_keys(
    monkeypatch, hub_session, client_session, lossless, json_state
):
    received: list[tuple[str, str, str]] = []
    subscriber = client_session.declare_subscriber(
        KEYS.all,
        lambda s: received.append((str(s.key_expr), str(s.encoding), s.payload.to_bytes().hex())),
    )
    probe = f"{KEYS.prefix}/probe"
    deadline = time.monotonic() + 5.0
    while not received:  # until the subscription has reached the hub
        assert time.monotonic() < deadline, "the subscription never reached the hub"
        hub_session.put(probe, b"")
        time.sleep(0.02)
    fake_clock(monkeypatch)
    bus = [(10, 50)]
    drive(publisher(hub_session, lossless, json_state, bus), bus)
    log = golden(lossless, json_state)
    encodings = {entry[1]: entry[2]["encoding"] for entry in log if entry[0] == "declare"}
    expected = [(key, encodings[key], payload) for kind, key, payload in (e for e in log if e[0] == "put")]
    deadline = time.monotonic() + 5.0
    while len([r for r in received if r[0] != probe]) < len(expected):
        assert time.monotonic() < deadline, f"{len(received)} received, {len(expected)} expected"
        time.sleep(0.02)
    subscriber.undeclare()
    got = [r for r in received if r[0] != probe]
    for key in encodings:  # in order per key (state goes at a higher priority than the rest)
        assert [r for r in got if r[0] == key] == [e for e in expected if e[0] == key], key
    assert len(got) == len(expected)


@pytest.mark.parametrize(
    "now_ns, pace, sleep_ns",
    [
        (123, None, 1_000_000),  # not paced: every millisecond
        (1_500, (1_500, 1_000), 1_000),  # at a middle: the next one, not this one
        (1_499, (1_500, 1_000), 1),
        (2_400, (1_500, 1_000), 100),
        (0, (1_500, 1_000), 500),  # before the first cycle: a middle one period earlier
        (10**12 + 7, (500_000, 1_000_000), 500_000 - 7),
    ],
)
def test_the_pump_wakes_in_the_middle_of_the_loops_periods(now_ns, pace, sleep_ns):
    assert pump.until_wake_ns(now_ns, pace) == sleep_ns


class MemorySink(TelemetrySink):
    """Keeps what it is given (registered by name in a test below)."""

    def __init__(self, closed_after: int | None = None) -> None:
        self.samples: list[CycleSample] = []
        self.messages: list[tuple[Topic, bytes]] = []
        self.closed_after = closed_after
        self.closed = False

    def put_sample(self, sample: CycleSample) -> None:
        if self.closed_after is not None and len(self.samples) >= self.closed_after:
            raise SinkClosed("gone")
        self.samples.append(sample)

    def put_message(self, topic: Topic, payload: bytes) -> None:
        self.messages.append((topic, payload))

    def close(self) -> None:
        self.closed = True


def test_a_further_sink_gets_every_sample_and_message_zenoh_gets(monkeypatch):
    fake_clock(monkeypatch)
    session, bus, memory = RecordingSession(), [(10, 50)], MemorySink()
    statuses = iter(range(100))
    pub = TelemetryPublisher(
        session,
        KEYS,
        FORWARD_KINEMATICS,
        0.001,
        False,
        status=lambda: {"n": next(statuses)},
        bus_counters=lambda: bus[0],
        bitrate_bit_s=1_000_000,
        sinks=[memory],
    )
    for sample in SAMPLES:
        pub.samples.append(sample)
    pub.event("mode", "up")
    pub.stop()
    assert memory.samples == SAMPLES and memory.closed and (pub.published, pub.dropped) == (len(SAMPLES), 2)
    puts = [(key, bytes.fromhex(payload)) for kind, key, payload in session.log if kind == "put"]
    assert [(f"{KEYS.prefix}/{topic}", payload) for topic, payload in memory.messages] == puts[len(SAMPLES) :]
    assert [m[0] for m in memory.messages] == [Topic.EVENTS, Topic.STATUS]


def test_a_sink_whose_session_closed_ends_the_pumps_thread():
    sink = MemorySink(closed_after=3)
    pumped = pump.TelemetryPump([sink], 0.001, False, lambda: {}, lambda: (0, 0), 1_000_000)
    pumped.start()
    for sample in SAMPLES:
        pumped.samples.append(sample)
    pumped._thread.join(timeout=5.0)
    assert not pumped._thread.is_alive() and sink.samples == SAMPLES[:3] and pumped.published == 3
    pumped._running.clear()


def test_a_closed_zenoh_session_is_a_closed_sink(zenoh_endpoint):
    from hil.telemetry.zenoh_session import LISTEN, default_config, open_session

    session = open_session(default_config(zenoh_endpoint, LISTEN))
    sink = ZenohSink(session, KEYS, FORWARD_KINEMATICS, lossless=False)
    sink.put_sample(SAMPLES[0])
    session.close()
    with pytest.raises(SinkClosed, match="zenoh"):
        sink.put_sample(SAMPLES[1])
    with pytest.raises(SinkClosed, match="zenoh"):
        sink.put_message(Topic.STATUS, b"{}")


def test_sinks_are_found_by_name_and_a_new_one_is_one_registry_line(monkeypatch):
    session = RecordingSession()
    sink = open_sink("zenoh", session=session, keys=KEYS, forward_kinematics=FORWARD_KINEMATICS, lossless=True)
    assert isinstance(sink, ZenohSink) and [e[1] for e in session.log] == [
        KEYS.state,
        KEYS.status,
        KEYS.stats,
        KEYS.events,
    ]
    monkeypatch.setitem(SINKS, "memory", (__name__, "MemorySink"))
    assert isinstance(open_sink("memory", closed_after=1), MemorySink)
    with pytest.raises(ValueError, match=r"no telemetry sink 'foxglove' \(known: memory, zenoh\)"):
        open_sink("foxglove")


def test_the_loop_reads_the_newest_cycle_by_name():
    pumped = pump.TelemetryPump([MemorySink()], 0.001, True, lambda: {}, lambda: (0, 0), 1_000_000)
    assert pumped.last_cycle is None
    pumped.samples.extend(SAMPLES[:3])
    assert pumped.last_cycle == SAMPLES[2].cycle
    pumped._publish_pending()
    assert pumped.last_cycle == SAMPLES[2].cycle and not pumped.samples
