"""``hil bench estop``: how long an estop takes to put zero current on the bus, over Zenoh.

One realtime SCARA rig at 1 kHz, co-hosted (:class:`hil.faults.stand.ScenarioStand`: the emulator
turned by the controller's reads, as ``hil serve --in-process`` runs realtime), its service on
a Zenoh session listening on loopback and a client session connected to it, in this process,
so both sides read the same monotonic clock. Per try the client sends ``estop`` and takes
the time just before; the service's reply gives the monotonic time at which the zero current
went out (``zeroed_ns``: the loop's first frames of the stop, or between runs the main
thread's); the latency is the difference. The reply's own arrival is timed too.

Situations, ``tries`` each:

- ``idle``: drives disabled, nothing queued;
- ``running``: the paper's task running, the estop at a random moment 50–300 ms in;
- ``holding``: a 0.1-s trajectory ended, the loop holding its last point;
- ``flood``: running, and :data:`FLOOD` commands sent at once just before the estop (starts,
  gain changes, trajectory changes: the command thread checks them one at a time, and what
  does not fit its queue is answered ``busy``); every one of them must get a reply.

The loopback round trip of a query (a queryable answering at once, as the command path's
callback does) is measured in the same run: the target is p99 ≤ two periods plus it.
"""

from __future__ import annotations

import json
import math
import os
import random
import statistics
import time
from dataclasses import replace
from typing import Any

import zenoh

from drivers.rig import load_rig
from hil.control.gains import gains_of
from hil.faults.stand import ScenarioStand
from hil.supervisor import Mode
from hil.telemetry.keys import RigKeys

#: Commands sent at once in the ``flood`` situation.
FLOOD = 200
SITUATIONS = ("idle", "running", "holding", "flood")
#: Length of the runs an estop interrupts [s] (the paper's task).
RUN_S = 20.0
#: Longest wait for any reply [s].
REPLY_TIMEOUT_S = 10.0


def _percentiles(values: list[float]) -> dict[str, float]:
    ordered = sorted(values)
    rank = max(0, math.ceil(0.99 * len(ordered)) - 1)  # nearest rank: of 100, the 99th
    return {"p50": statistics.median(ordered), "p99": ordered[rank], "max": ordered[-1], "n": len(ordered)}


def _query(session: zenoh.Session, key: str, payload: dict[str, Any] | None = None) -> Any:
    # as hil cmd sends it (BLOCK, an estop at REAL_TIME); no consolidation: a reply is
    # delivered as it comes, not when every queryable is done
    priority = zenoh.Priority.REAL_TIME if key.endswith("/estop") else zenoh.Priority.INTERACTIVE_HIGH
    return session.get(
        key,
        payload=json.dumps(payload or {}),
        timeout=REPLY_TIMEOUT_S,
        attachment=json.dumps({"timeout_s": REPLY_TIMEOUT_S}),
        consolidation=zenoh.ConsolidationMode.NONE,
        congestion_control=zenoh.CongestionControl.BLOCK,
        priority=priority,
    )


def _command(session: zenoh.Session, key: str, payload: dict[str, Any] | None = None) -> dict[str, Any] | None:
    """A command's reply, sent again while the service answers ``busy`` (as a client would)."""
    deadline = time.monotonic() + REPLY_TIMEOUT_S
    while True:
        reply = _reply_of(_query(session, key, payload))
        if not (reply and reply.get("busy")) or time.monotonic() > deadline:
            return reply
        time.sleep(0.01)


def _reply_of(handler: Any) -> dict[str, Any] | None:
    """The one reply of a query (ok or refused), or None when none came."""
    for reply in handler:
        sample = reply.ok if reply.ok is not None else reply.err
        try:
            body = json.loads(sample.payload.to_bytes())
        except ValueError:
            continue  # zenoh's own "Timeout"
        if isinstance(body, dict):
            return body
    return None


def loopback_rtt_us(session: zenoh.Session, client: zenoh.Session, tries: int) -> dict[str, float]:
    """Round trip of a query to a queryable that answers at once from zenoh's callback
    thread (the command path's first hop) [µs]."""
    key = "hil/bench-rtt/echo"

    def echo(query: zenoh.Query) -> None:
        with query:
            query.reply(query.key_expr, b"{}")

    queryable: Any = session.declare_queryable(key, zenoh.handlers.Callback(echo, indirect=True))
    try:
        time.sleep(0.3)  # the declaration reaches the client
        rtts = []
        for _ in range(tries):
            sent = time.monotonic_ns()
            list(client.get(key, timeout=REPLY_TIMEOUT_S))
            rtts.append((time.monotonic_ns() - sent) / 1e3)
        return _percentiles(rtts)
    finally:
        queryable.undeclare()


def _flood_payloads(stand: ScenarioStand, count: int, rng: random.Random) -> list[tuple[str, dict[str, Any]]]:
    gains = gains_of(stand.service.controller)
    choices: list[tuple[str, dict[str, Any]]] = [
        ("start", {"duration_s": 600}),  # refused (running), after its trajectory is checked
        ("set-gains", gains),  # a bumpless switch to the same gains
        ("set-trajectory", {"trajectory": stand.trajectory.name}),  # refused while running
        ("set-controller", {"controller": stand.service.controller.name}),
    ]
    return [rng.choice(choices) for _ in range(count)]


class _NotInSituation(Exception):
    """The run stopped safely before the estop (a host stall tripped the watchdog or a limit):
    the try does not measure its situation; its reason is kept."""


def _reset(stand: ScenarioStand, keys: RigKeys) -> None:
    """Put the arm back at the task's start by hand (it coasted), as an operator would, and
    clear the fault or estop."""
    stand.place_arm_at_start()
    cleared = _command(stand.client, keys.command("clear-fault"))
    if not cleared or not cleared["ok"]:
        raise RuntimeError(f"clear-fault refused: {cleared}")


def _one_try(stand: ScenarioStand, situation: str, rng: random.Random, keys: RigKeys) -> dict[str, Any]:
    service, client = stand.service, stand.client
    if situation != "idle":
        # the duration every time: a start without one runs the previous start's trajectory
        payload = {"duration_s": 0.1 if situation == "holding" else RUN_S}
        reply = _command(client, keys.command("start"), payload)
        if not reply or not reply["ok"]:
            raise RuntimeError(f"start refused: {reply}")
        if situation == "holding":
            stand.wait("holding", lambda: service.holding or service.mode == Mode.FAULT)
        time.sleep(rng.uniform(0.05, 0.3))
        if not (service.holding if situation == "holding" else service.mode == Mode.RUNNING):
            reason = service.stop_reason
            stand.wait(
                f"the safe stop (mode {service.mode}, holding {service.holding})",
                lambda: stand.drives_safe() and service.mode in (Mode.FAULT, Mode.IDLE),
            )
            _reset(stand, keys)
            raise _NotInSituation(str(reason))
    flood: list[Any] = []
    if situation == "flood":
        flood = [_query(client, keys.command(verb), payload) for verb, payload in _flood_payloads(stand, FLOOD, rng)]
    sent_ns = time.monotonic_ns()
    reply = _reply_of(_query(client, keys.command("estop"), {"reason": f"bench {situation}"}))
    replied_ns = time.monotonic_ns()
    if reply is None or not reply["ok"] or reply.get("zeroed_ns") is None:
        raise RuntimeError(f"estop ({situation}): no zero current in its reply: {reply}")
    replies = [_reply_of(handler) for handler in flood]
    outcome = {
        "zero_us": (reply["zeroed_ns"] - sent_ns) / 1e3,
        "received_us": (reply["received_ns"] - sent_ns) / 1e3,
        "reply_us": (replied_ns - sent_ns) / 1e3,
        "flood_unanswered": sum(r is None for r in replies),
        "flood_busy": sum(bool(r and r.get("busy")) for r in replies),
        "flood_ok": sum(bool(r and r["ok"]) for r in replies),
    }
    stand.wait("estop", lambda: service.mode == Mode.ESTOP and stand.drives_safe())
    _reset(stand, keys)
    return outcome


def benchmark_estop(tries: int = 100, seed: int = 1, rt_priority: int = 50) -> dict[str, Any]:
    """Estop → zero current in each situation of :data:`SITUATIONS`, ``tries`` times each,
    the service's loop at SCHED_FIFO ``rt_priority`` (as ``hil serve`` takes it by default in
    realtime where permitted; 0: normal priority).

    Returns
    -------
    dict
        ``period_us``, ``rtt_us`` (p50/p99/max of the loopback query round trip),
        ``target_us`` (two periods plus the rtt's p99), and in ``situations`` per situation ``zero_us`` and
        ``reply_us`` (p50/p99/max/n), with the flood's replies counted (``ok``, ``busy``,
        ``unanswered``: must be 0); ``not_in_situation``: the tries repeated because the run had
        stopped safely before the estop, with why.
    """
    rig = replace(load_rig("scara"), timing="realtime")
    rng = random.Random(seed)
    results: dict[str, Any] = {
        "rig": rig.name,
        "period_us": rig.period_s * 1e6,
        "tries": tries,
        "flood": FLOOD,
        "load_1min_before": os.getloadavg()[0],
    }
    with ScenarioStand(rig, duration_s=20.0, record=False, tap=False, cohosted=True, rt_priority=rt_priority) as stand:
        keys = RigKeys(rig.name)
        results["service_realtime"] = stand.service_realtime_line
        results["rtt_us"] = loopback_rtt_us(stand.hub, stand.client, max(tries, 100))
        results["target_us"] = 2 * results["period_us"] + results["rtt_us"]["p99"]
        results["situations"] = {}
        results["not_in_situation"] = []
        for situation in SITUATIONS:
            outcomes: list[dict[str, Any]] = []
            for _ in range(3 * tries):
                try:
                    outcomes.append(_one_try(stand, situation, rng, keys))
                except _NotInSituation as stopped:
                    results["not_in_situation"].append(f"{situation}: {stopped}")
                if len(outcomes) == tries:
                    break
            entry: dict[str, Any] = {
                key: _percentiles([o[key] for o in outcomes]) for key in ("zero_us", "received_us", "reply_us")
            }
            if situation == "flood":
                entry["flood_replies"] = {
                    key: sum(o[f"flood_{key}"] for o in outcomes) for key in ("ok", "busy", "unanswered")
                }
            results["situations"][situation] = entry
        results["busy_replies"] = stand.endpoint.busy_replies
    results["load_1min_after"] = os.getloadavg()[0]
    return results


def format_estop(results: dict[str, Any]) -> str:
    """The results as a Markdown table."""
    rtt = results["rtt_us"]
    lines = [
        f"Load average (1 min) {results['load_1min_before']:.2f} before, {results['load_1min_after']:.2f} after.",
        f"Loopback query round trip: p50 {rtt['p50']:.0f} µs, p99 {rtt['p99']:.0f} µs, max {rtt['max']:.0f} µs; "
        f"target p99 ≤ 2 periods + rtt p99 = {results['target_us']:.0f} µs.",
        "",
        "| situation | tries | estop → zero current p50 / p99 / max [µs] | of which to the service's estop p50 / p99 [µs] "
        "| reply p50 / p99 / max [µs] | p99 within target |",
        "|---|---:|---|---|---|---|",
    ]
    for situation in SITUATIONS:
        zero, received, reply = (
            results["situations"][situation][key] for key in ("zero_us", "received_us", "reply_us")
        )
        lines.append(
            f"| {situation} | {zero['n']} | {zero['p50']:.0f} / {zero['p99']:.0f} / {zero['max']:.0f} | "
            f"{received['p50']:.0f} / {received['p99']:.0f} | "
            f"{reply['p50']:.0f} / {reply['p99']:.0f} / {reply['max']:.0f} | "
            f"{'yes' if zero['p99'] <= results['target_us'] else 'no'} |"
        )
    replies = results["situations"]["flood"]["flood_replies"]
    lines += [
        "",
        f"Flood: {FLOOD} commands sent at once before each estop; replies: ok {replies['ok']}, "
        f"refused busy {replies['busy']}, none {replies['unanswered']}.",
    ]
    repeated = results["not_in_situation"]
    lines += [
        "",
        f"Tries repeated because the run had stopped safely before the estop: {len(repeated)}"
        + (" (" + "; ".join(repeated) + ")" if repeated else "")
        + ".",
    ]
    return "\n".join(lines)
