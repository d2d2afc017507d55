"""The estop's own path and the command path's promises, on a whole rig over real Zenoh
sessions on loopback (:class:`hil.faults.stand.ScenarioStand`, co-hosted realtime SCARA: the loop
paced at 1 kHz, the emulator turned by its reads, the service on Zenoh, a client session).

- an estop reaches the loop and is answered whatever else the command path is doing: a start
  whose trajectory is being checked, a controller file being loaded, 200 concurrent commands;
- every query gets exactly one reply (ok, refused, or ``busy`` when the queue is full);
- a command its sender gave up on is never carried out later: a late start never enables the
  drives;
- an estop is never refused, whatever its payload, and what it echoes is printable.

Latency bounds here are generous (a shared 2-core host); the figures are ``hil bench estop``'s.
"""

from __future__ import annotations

import json
import threading
import time
from dataclasses import replace
from typing import Any, Iterator

import pytest
import zenoh

import hil.service.controller_service as controller_service
import hil.service.dispatch as dispatch
from drivers.rig import load_rig
from hil.faults.stand import ScenarioStand
from hil.loop.requests import StopRequest
from hil.service.endpoint import COMMAND_QUEUE, DEADLINE_SHARE, MAX_TIMEOUT_S, deadline_of
from hil.telemetry.keys import RigKeys

#: An estop's reply and its effect come within this long even on a loaded host [s].
ESTOP_BOUND_S = 0.5


@pytest.fixture
def bench() -> Iterator[ScenarioStand]:
    rig = replace(load_rig("scara"), timing="realtime")
    with ScenarioStand(rig, duration_s=20.0, record=False, tap=False, cohosted=True) as made:
        yield made


def send(
    bench: ScenarioStand, verb: str, payload: Any = None, timeout_s: float = 15.0, raw: bytes | None = None
) -> Any:
    """A query as ``hil cmd`` sends it (timeout in the attachment); returns zenoh's handler."""
    body = raw if raw is not None else json.dumps(payload or {}).encode()
    priority = zenoh.Priority.REAL_TIME if verb == "estop" else zenoh.Priority.INTERACTIVE_HIGH
    return bench.client.get(
        RigKeys(bench.rig.name).command(verb),
        payload=body,
        timeout=timeout_s,
        attachment=json.dumps({"timeout_s": timeout_s}),
        consolidation=zenoh.ConsolidationMode.NONE,
        congestion_control=zenoh.CongestionControl.BLOCK,
        priority=priority,
    )


def replies(handler: Any) -> list[dict[str, Any]]:
    """Every reply of a query, decoded (zenoh's own ``Timeout`` error left out)."""
    out = []
    for reply in handler:
        sample = reply.ok if reply.ok is not None else reply.err
        try:
            out.append(json.loads(sample.payload.to_bytes()))
        except ValueError:
            assert sample.payload.to_string() == "Timeout"
    return out


def estop(bench: ScenarioStand, reason: str = "test") -> tuple[dict[str, Any], float]:
    """Send an estop; its one reply and the seconds it took."""
    sent = time.monotonic()
    got = replies(send(bench, "estop", {"reason": reason}))
    took = time.monotonic() - sent
    assert len(got) == 1, got
    return got[0], took


def start_running(bench: ScenarioStand, payload: Any = None) -> None:
    reply = replies(send(bench, "start", payload))
    assert len(reply) == 1 and reply[0]["ok"], reply
    bench.wait_mode(["running"])


def never_enabled_after(bench: ScenarioStand, since: int) -> bool:
    """No run started after run ``since`` (the drives were not enabled for one)."""
    return bench.service.run_number == since and all(s == "disabled/none" for s in bench.drive_states())


# -- the estop is never held up --------------------------------------------------------------


def test_estop_while_a_start_is_being_checked_is_answered_at_once_and_the_start_is_refused(bench, monkeypatch):
    checking, checked = threading.Event(), threading.Event()
    real_check = dispatch.check_reachable

    def spied_check(*args: Any) -> None:  # the real check, with its start and end seen
        checking.set()
        try:
            real_check(*args)
        finally:
            checked.set()

    monkeypatch.setattr(dispatch, "check_reachable", spied_check)
    runs = bench.service.run_number
    start = send(bench, "start", {"duration_s": 120})  # 120 000 reference points to check
    assert checking.wait(10.0)
    reply, took = estop(bench, "while checking")
    assert not checked.is_set(), "the check ended before the estop was answered: the test proves nothing"
    assert reply["ok"] and reply["mode"] == "estop" and took < ESTOP_BOUND_S, (reply, took)
    assert reply["zeroed_ns"] is not None  # the main thread sent zero current and DISABLE
    started = replies(start)
    assert len(started) == 1 and not started[0]["ok"]
    assert "estop while the start was being checked" in started[0]["reason"]
    assert never_enabled_after(bench, runs)


def test_estop_while_a_controller_file_is_being_loaded_stops_the_run_at_once(bench, monkeypatch):
    start_running(bench)
    loading = threading.Event()
    real_load = dispatch.load_controller

    def slow_load(*args: Any, **kwargs: Any) -> Any:  # stand-in for a slow disk: the real load, 2 s late
        loading.set()
        time.sleep(2.0)
        return real_load(*args, **kwargs)

    monkeypatch.setattr(dispatch, "load_controller", slow_load)
    switch = send(bench, "set-controller", {"controller": "pd-mbt"})
    assert loading.wait(10.0)
    sent_ns = time.monotonic_ns()
    reply, took = estop(bench, "while loading")
    assert reply["ok"] and reply["mode"] == "estop" and took < ESTOP_BOUND_S, (reply, took)
    assert reply["message"] == "drives zeroed and disabled"
    assert 0 < reply["zeroed_ns"] - sent_ns < ESTOP_BOUND_S * 1e9
    assert bench.service.last_outcome is not None and bench.service.last_outcome.ended == "estop"
    assert bench.drives_safe()
    switched = replies(switch)  # the run it was for ended: not applied
    assert len(switched) == 1 and not switched[0]["ok"] and "run ended" in switched[0]["reason"], switched
    assert bench.service.controller.name == "pd-fm-lowcost"


def test_every_one_of_200_concurrent_commands_gets_one_reply_and_the_estop_reaches_the_loop(bench):
    start_running(bench)
    kinds = [
        ("set-gains", {"kp_per_s": 100.0}),
        ("start", None),
        ("set-trajectory", {"trajectory": "bertol-wave"}),
        ("set-controller", {"controller": "pd-fm-lowcost"}),
    ]
    flood = [send(bench, *kinds[i % len(kinds)]) for i in range(200)]
    sent_ns = time.monotonic_ns()
    reply, took = estop(bench, "flood")
    assert reply["ok"] and reply["mode"] == "estop" and took < ESTOP_BOUND_S, (reply, took)
    assert 0 < reply["zeroed_ns"] - sent_ns < ESTOP_BOUND_S * 1e9
    answered = [replies(handler) for handler in flood]
    assert [len(r) for r in answered] == [1] * 200  # never silence, never twice
    busy = sum(bool(r[0].get("busy")) for r in answered)
    assert busy == bench.endpoint.busy_replies
    assert all(r[0]["ok"] or r[0]["reason"] for r in answered)
    assert bench.service.mode == "estop" and bench.drives_safe()


def test_estop_when_idle_is_answered_with_the_zero_current_and_latches(bench):
    sent_ns = time.monotonic_ns()
    reply, took = estop(bench)
    assert reply["ok"] and reply["mode"] == "estop" and reply["message"] == "drives zeroed and disabled"
    assert 0 < reply["zeroed_ns"] - sent_ns < ESTOP_BOUND_S * 1e9 and took < ESTOP_BOUND_S
    refused = replies(send(bench, "start"))
    assert not refused[0]["ok"] and "clear-fault first" in refused[0]["reason"]


# -- deadlines -------------------------------------------------------------------------------


def test_a_start_whose_sender_gave_up_is_never_carried_out(bench):
    runs = bench.service.run_number
    got = replies(send(bench, "start", {"duration_s": 120}, timeout_s=0.3))  # the check takes longer
    assert got == []  # the client gave up
    refusal = bench.wait(
        "the service's refusal",
        lambda: [e for e in bench.events_of("command") if e["data"]["verb"] == "start"],
        timeout_s=60.0,
    )
    assert not refusal[0]["data"]["ok"]
    assert "deadline passed while the trajectory was being checked" in refusal[0]["data"]["reason"]
    time.sleep(0.2)
    assert bench.service.mode == "idle" and never_enabled_after(bench, runs)


def test_a_command_queued_past_its_deadline_is_refused_unapplied(bench, monkeypatch):
    real_load = dispatch.load_controller

    def slow_load(*args: Any, **kwargs: Any) -> Any:  # stand-in for a slow disk
        time.sleep(1.0)
        return real_load(*args, **kwargs)

    monkeypatch.setattr(dispatch, "load_controller", slow_load)
    first = send(bench, "set-controller", {"controller": "pd-mbt"})
    time.sleep(0.1)
    late = send(bench, "set-trajectory", {"trajectory": "bertol-wave", "duration_s": 5}, timeout_s=0.5)
    assert replies(late) == []  # its sender gave up while the first was loading
    assert replies(first)[0]["ok"]
    refusal = bench.wait(
        "the late command's refusal",
        lambda: [e for e in bench.events_of("command") if e["data"]["verb"] == "set-trajectory"],
    )
    assert "deadline passed while it was queued" in refusal[0]["data"]["reason"]
    assert bench.service.trajectory.duration_s == 20.0  # not applied


def test_a_full_command_queue_answers_busy_at_once(bench, monkeypatch):
    gate = threading.Event()
    real_load = dispatch.load_controller

    def held_load(*args: Any, **kwargs: Any) -> Any:  # holds the command thread until released
        gate.wait(20.0)
        return real_load(*args, **kwargs)

    monkeypatch.setattr(dispatch, "load_controller", held_load)
    handlers = [send(bench, "set-controller", {"controller": "pd"}) for _ in range(COMMAND_QUEUE + 10)]
    bench.wait("busy replies", lambda: bench.endpoint.busy_replies >= 9)
    reply, took = estop(bench, "queue full")  # not queued behind them
    assert reply["ok"] and took < ESTOP_BOUND_S
    gate.set()
    answered = [replies(h) for h in handlers]
    assert [len(r) for r in answered] == [1] * len(handlers)
    busy = [r[0] for r in answered if r[0].get("busy")]
    assert len(busy) == bench.endpoint.busy_replies >= 9
    assert all(not b["ok"] and b["reason"].startswith("busy: ") for b in busy)


# -- what an estop accepts and echoes ---------------------------------------------------------


@pytest.mark.parametrize(
    "raw",
    [
        json.dumps({"reason": "x" * 10_000}).encode(),  # over the 4096-byte limit of other commands
        b"\xff\xfe not json",
        b"[1, 2]",
        json.dumps({"reason": "line one\nline two \x1b[31mred\x1b[0m"}).encode(),
    ],
)
def test_an_estop_is_never_refused_and_echoes_only_printable_text(bench, raw):
    got = replies(send(bench, "estop", raw=raw))
    assert len(got) == 1 and got[0]["ok"] and got[0]["mode"] == "estop"
    reason = bench.service.stop_reason
    assert reason is not None and reason.isprintable() and len(reason) <= 220
    event = bench.wait("the estop's command event", lambda: bench.events_of("command"))[-1]
    assert event["message"].isprintable() and event["data"]["payload"].isprintable()


# -- the pieces ------------------------------------------------------------------------------


def test_a_request_is_withdrawn_until_committed_and_a_start_only_commits_before_enable():
    queued = StopRequest()
    assert queued.withdraw() and not queued.claim()  # withdrawn first: never carried out
    taken = StopRequest()
    assert taken.claim(commit=False) and taken.withdraw()  # taken, not yet enabling: still withdrawable
    assert not taken.claim()
    committed = StopRequest()
    assert committed.claim(commit=False) and committed.claim() and not committed.withdraw()
    assert committed.claim()  # again: still committed


class _Query:
    def __init__(self, attachment: bytes | None) -> None:
        self.attachment = None if attachment is None else zenoh.ZBytes(attachment)


@pytest.mark.parametrize(
    ("attachment", "timeout_s"),
    [
        (b'{"timeout_s": 2}', 2.0),
        (b'{"timeout_s": 0.5}', 0.5),
        (None, controller_service.COMMAND_TIMEOUT_S / DEADLINE_SHARE),
        (b"garbage", controller_service.COMMAND_TIMEOUT_S / DEADLINE_SHARE),
        (b'{"timeout_s": -1}', controller_service.COMMAND_TIMEOUT_S / DEADLINE_SHARE),
        (b'{"timeout_s": 1e308}', controller_service.COMMAND_TIMEOUT_S / DEADLINE_SHARE),
        (f'{{"timeout_s": {MAX_TIMEOUT_S}}}'.encode(), MAX_TIMEOUT_S),
        (b'{"timeout_s": true}', controller_service.COMMAND_TIMEOUT_S / DEADLINE_SHARE),
    ],
)
def test_the_deadline_is_a_share_of_the_senders_timeout(attachment, timeout_s):
    assert deadline_of(_Query(attachment), 1_000) == 1_000 + int(DEADLINE_SHARE * timeout_s * 1e9)  # type: ignore[arg-type]
