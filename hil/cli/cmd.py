"""``hil cmd``: send one mode command to a rig's controller service and print its reply.

    hil cmd start circle duration_s=20
    hil cmd set-gains kp_per_s=12 kd=[2,3]
    hil cmd estop "operator pressed the button"
    hil cmd set-controller pd-mbt --rig cicese --json

The command is a Zenoh query on ``hil/<rig>/cmd/<verb>`` whose payload is a JSON object built
from ``key=value`` arguments (a value is taken as JSON when it parses as JSON: numbers,
``true``/``false``/``null``, lists such as ``[1,2]``, quoted strings; otherwise as a string),
on top of ``--json-payload``. One bare argument is the verb's main key: ``controller`` for
set-controller, ``trajectory`` for start and set-trajectory, ``reason`` for estop.

Before querying it waits (up to ``--wait``) for the controller's liveliness token
``hil/<rig>/alive/controller``: a client in peer mode reaches the hub a moment after it opens.
The reply is awaited up to ``--timeout`` (default 12 s). The timeout goes with the query (its
attachment, ``{"timeout_s": T}``): the service withdraws a command it has not carried out
within 80 % of it and says so, so a command this client gave up on is never carried out
later. A service with a full command queue answers ``refused: busy: …`` at once; an estop is
never queued behind other commands, nor refused.
Without ``--rig`` the rig is the one whose controller is alive (``scara`` when none is).

Prints ``ok: <message>`` or ``refused: <reason>`` (``--json``: the reply object, one line).

Exit status: 0 accepted; 1 refused; 2 bad input (an unknown verb without ``--raw``, a malformed
argument or payload, several rigs alive and no ``--rig``); 3 no controller alive or answering,
or no reply within ``--timeout`` (the service withdraws a command not carried out within 80 % of
it; one already under way, e.g. a start enabling the drives, goes on). A query that a router's
access control refuses gets no reply at all, as if no controller were there: exit 3, and the
router logs the denial (``hil router``).
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import time
from dataclasses import dataclass
from typing import Any

import zenoh

from hil.cli.common import ArgumentParser, UsageError, add_debug_flag, add_rig_argument, duration, run
from hil.monitor.discovery import RigDiscoveryError, controller_alive, discover_rig
from hil.telemetry.keys import VERBS, RigKeys, check_rig_name
from hil.telemetry.messages import JSON_ENCODING
from hil.telemetry.zenoh_session import (
    CONNECT,
    ZenohSetupError,
    add_zenoh_arguments,
    config_from_args,
    open_session,
)

PROG = "hil cmd"

#: The key a single bare argument stands for, per verb.
MAIN_KEY = {"start": "trajectory", "set-trajectory": "trajectory", "set-controller": "controller", "estop": "reason"}

#: Longest ``--timeout`` [s]: the longest deadline a service takes (:data:`hil.service.endpoint.MAX_TIMEOUT_S`).
MAX_TIMEOUT_S = 600.0
#: Longest ``--wait`` for the controller's liveliness token [s].
MAX_WAIT_S = 60.0

#: Exit statuses.
EXIT_OK, EXIT_REFUSED, EXIT_USAGE, EXIT_NO_ANSWER = 0, 1, 2, 3

#: What a verb sent with ``--raw`` may be: one key-expression chunk, no wildcards.
_VERB_CHUNK = re.compile(r"^[A-Za-z0-9_.\-]+$")

#: zenoh's payload of the error reply a query gets when nobody answered in time.
_TIMEOUT_PAYLOAD = "Timeout"


def build_parser() -> argparse.ArgumentParser:
    """Arguments of ``hil cmd``."""
    parser = ArgumentParser(prog=PROG, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("verb", metavar="VERB", help=f"one of {', '.join(VERBS)}")
    parser.add_argument(
        "args", nargs="*", metavar="ARG", help="key=value pairs of the payload, or the verb's main value"
    )
    add_rig_argument(parser, default=None, help="rig name (default: the rig whose controller is alive, else scara)")
    parser.add_argument("--json-payload", metavar="JSON", help="a JSON object the key=value pairs are added to")
    parser.add_argument(
        "--timeout",
        type=duration(MAX_TIMEOUT_S),
        default=12.0,
        metavar="S",
        help=f"longest wait for the reply, (0, {MAX_TIMEOUT_S:g}] s (default 12)",
    )
    parser.add_argument(
        "--wait",
        type=duration(MAX_WAIT_S),
        default=3.0,
        metavar="S",
        help=f"longest wait for the controller's liveliness token, (0, {MAX_WAIT_S:g}] s (default 3)",
    )
    parser.add_argument("--raw", action="store_true", help="send a verb that is not in the list (the service decides)")
    parser.add_argument("--json", action="store_true", help="print the reply as one JSON object")
    add_zenoh_arguments(parser)
    add_debug_flag(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``hil cmd``; returns the exit status."""
    args = build_parser().parse_args(argv)
    return run(_cmd, args, PROG, (ZenohSetupError, RigDiscoveryError))


def parse_value(text: str) -> Any:
    """A ``key=value`` value: JSON when it parses as finite JSON, else the text itself.

    ``12`` → 12, ``[1,2]`` → [1, 2], ``true`` → True, ``"x"`` → "x", ``circle`` → "circle".
    ``NaN`` and ``Infinity`` stay strings: JSON has neither.
    """
    try:
        return json.loads(text, parse_constant=_reject_constant)
    except ValueError:
        return text


def _reject_constant(name: str) -> Any:
    raise ValueError(f"{name} is not JSON")


def build_payload(verb: str, args: list[str], json_payload: str | None = None) -> dict[str, Any]:
    """The JSON object of a command from its arguments.

    Parameters
    ----------
    verb
        The command, e.g. ``set-gains``.
    args
        ``key=value`` items, and at most one bare value for the verb's :data:`MAIN_KEY`.
    json_payload
        A JSON object the items are added to (an item overrides its key).

    Raises
    ------
    UsageError
        For a payload that is not a JSON object, a key given twice, an empty key, a bare value
        for a verb without a main key, or more than one bare value.
    """
    payload: dict[str, Any] = {}
    if json_payload is not None:
        try:
            base = json.loads(json_payload, parse_constant=_reject_constant)
        except ValueError as error:
            raise UsageError(f"--json-payload is not JSON: {error}") from None
        if not isinstance(base, dict):
            raise UsageError(f"--json-payload must be a JSON object, got {type(base).__name__}")
        payload.update(base)
    given: set[str] = set()
    bare: list[str] = []
    for item in args:
        key, sep, value = item.partition("=")
        if not sep:
            bare.append(item)
            continue
        if not key:
            raise UsageError(f"argument {item!r} has no key before '='")
        if key in given:
            raise UsageError(f"key {key!r} given twice")
        given.add(key)
        payload[key] = parse_value(value)
    if bare:
        main_key = MAIN_KEY.get(verb)
        if main_key is None:
            raise UsageError(f"{verb} takes key=value arguments only, got {bare[0]!r}")
        if len(bare) > 1:
            raise UsageError(f"{verb} takes one bare value ({main_key}), got {len(bare)}: {' '.join(bare)!r}")
        if main_key in given:
            raise UsageError(f"{main_key} given twice (bare and as {main_key}=...)")
        payload[main_key] = bare[0]
    return payload


def check_verb(verb: str, raw: bool) -> str:
    """``verb`` if it can be sent, else UsageError listing :data:`VERBS`.

    With ``raw`` any single key chunk is sent (the service is the authority on verbs).
    """
    if verb in VERBS:
        return verb
    if raw and _VERB_CHUNK.match(verb):
        return verb
    if raw:
        raise UsageError(f"verb {verb!r} cannot be a Zenoh key chunk (letters, digits, '_', '-', '.' only)")
    raise UsageError(f"unknown verb {verb!r}: one of {', '.join(VERBS)} (or --raw to send it anyway)")


@dataclass(frozen=True)
class Outcome:
    """What came back for a command.

    Attributes
    ----------
    status
        The exit status (:data:`EXIT_OK`, :data:`EXIT_REFUSED` or :data:`EXIT_NO_ANSWER`).
    line
        One line for a human.
    reply
        The reply object (None when nobody replied).
    """

    status: int
    line: str
    reply: dict[str, Any] | None


def _cmd(args: argparse.Namespace) -> int:
    verb = check_verb(args.verb, args.raw)
    payload = build_payload(verb, args.args, args.json_payload)
    if args.rig is not None:
        try:
            check_rig_name(args.rig)
        except ValueError as error:
            raise UsageError(str(error)) from None
    session = open_session(config_from_args(args, CONNECT), "hil cmd")
    try:
        start = time.monotonic()
        if args.rig is None:
            rig, alive = discover_rig(session, args.wait)
        else:
            rig, alive = args.rig, controller_alive(session, args.rig, args.wait)
        keys = RigKeys(rig)
        if not alive:
            print(
                f"{PROG}: no controller alive on {keys.alive_token('controller')} "
                f"(waited {time.monotonic() - start:.1f} s)",
                file=sys.stderr,
            )
            return EXIT_NO_ANSWER
        outcomes = send(session, keys.command(verb), verb, payload, args.timeout)
    finally:
        session.close()  # type: ignore[no-untyped-call]  # zenoh 1.10's stub leaves close() unannotated
    for outcome in outcomes:
        if outcome.reply is None:
            print(f"{PROG}: {outcome.line}", file=sys.stderr)
        elif args.json:
            print(json.dumps(outcome.reply), flush=True)
        else:
            print(outcome.line, flush=True)
    return max(outcome.status for outcome in outcomes)


def send(session: zenoh.Session, key_expr: str, verb: str, payload: dict[str, Any], timeout_s: float) -> list[Outcome]:
    """Query ``key_expr`` with ``payload`` and sort out the replies.

    Parameters
    ----------
    session
        An open session.
    key_expr
        ``hil/<rig>/cmd/<verb>``.
    verb
        The verb, for replies that do not say it.
    payload
        The command's JSON object.
    timeout_s
        Longest wait for the replies [s].

    Returns
    -------
    list of Outcome
        One per reply; a single :data:`EXIT_NO_ANSWER` outcome when nobody answered (no
        queryable, or a router's access control dropped the query: zenoh returns at once with no
        reply) or nobody answered in time (zenoh's ``Timeout`` error reply). A ``Timeout`` after
        real replies is dropped.
    """
    # BLOCK: neither the query nor its replies are dropped on a congested link (a link that
    # carries 1-kHz telemetry); an estop goes at the highest priority, ahead of that telemetry
    priority = zenoh.Priority.REAL_TIME if verb == "estop" else zenoh.Priority.INTERACTIVE_HIGH
    replies = list(
        session.get(
            key_expr,
            payload=json.dumps(payload),
            encoding=JSON_ENCODING,
            timeout=timeout_s,
            attachment=json.dumps({"timeout_s": timeout_s}),
            congestion_control=zenoh.CongestionControl.BLOCK,
            priority=priority,
        )
    )
    outcomes: list[Outcome] = []
    timed_out = False
    for reply in replies:
        if reply.ok is not None:
            outcomes.append(_accepted(verb, reply.ok.payload.to_string()))
            continue
        text = reply.err.payload.to_string() if reply.err is not None else ""
        if text == _TIMEOUT_PAYLOAD:
            timed_out = True
            continue
        outcomes.append(_refused(verb, text))
    if outcomes:
        return outcomes
    if timed_out:
        return [Outcome(EXIT_NO_ANSWER, f"no reply from {key_expr} within {timeout_s:g} s", None)]
    return [
        Outcome(
            EXIT_NO_ANSWER,
            f"no controller answering on {key_expr}: the query got no reply at all "
            "(no queryable there, or a router's access control refused it: see the router's log)",
            None,
        )
    ]


def _decode(text: str) -> dict[str, Any] | None:
    try:
        value = json.loads(text)
    except ValueError:
        return None
    return value if isinstance(value, dict) else None


def _accepted(verb: str, text: str) -> Outcome:
    reply = _decode(text)
    if reply is None:  # not the service's JSON: show what came
        reply = {"ok": True, "verb": verb, "message": text}
    if reply.get("ok") is False:  # a refusal sent as an ok reply still is a refusal
        return Outcome(EXIT_REFUSED, f"refused: {reply.get('reason', text)}", reply)
    return Outcome(EXIT_OK, f"ok: {reply.get('message', text)}", reply)


def _refused(verb: str, text: str) -> Outcome:
    reply = _decode(text)
    if reply is None:
        reply = {"ok": False, "verb": verb, "reason": text}
    return Outcome(EXIT_REFUSED, f"refused: {reply.get('reason', text)}", reply)
