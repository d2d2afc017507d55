"""Mode commands from outside, checked at the boundary before the service sees them.

A command is a verb (the last chunk of ``hil/<rig>/cmd/<verb>``) and a payload: a UTF-8 JSON
object, or nothing (taken as ``{}``). Each verb accepts only its own keys, with their types:

============== ==============================================================================
verb           payload keys
============== ==============================================================================
start          ``trajectory`` (str), ``controller`` (str), ``duration_s`` (0 < number ≤ 600): all optional
stop           none
estop          ``reason`` (str, optional); never refused: any payload is an estop
               (:func:`estop_reason`)
clear-fault    none
set-controller ``controller`` (str)
set-gains      gain name → number, or [number, number] for per-joint gains (checked against
               the running law by :func:`hil.control.gains.with_gains`)
set-trajectory ``trajectory`` (str), ``duration_s`` (0 < number ≤ 600, optional)
============== ==============================================================================

Pure: json only.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

from hil.telemetry.keys import VERBS, Verb

#: Longest payload accepted [bytes] (an estop's is never refused: :func:`estop_reason`).
MAX_PAYLOAD = 4096

#: Longest text of a client's that is echoed back in a reply or an event [characters].
MAX_ECHO = 200

#: Longest run a command may ask for [s]: 10 minutes at 1 kHz is 62 MB of per-cycle records.
MAX_DURATION_S = 600.0

#: verb → key → (type name, required)
_SCHEMAS: dict[Verb, dict[str, tuple[str, bool]]] = {
    Verb.START: {"trajectory": ("str", False), "controller": ("str", False), "duration_s": ("duration", False)},
    Verb.STOP: {},
    Verb.ESTOP: {"reason": ("str", False)},
    Verb.CLEAR_FAULT: {},
    Verb.SET_CONTROLLER: {"controller": ("str", True)},
    Verb.SET_TRAJECTORY: {"trajectory": ("str", True), "duration_s": ("duration", False)},
}


class CommandError(ValueError):
    """A command that is refused before it reaches the service; says why."""


@dataclass(frozen=True)
class Command:
    """A checked command.

    Attributes
    ----------
    verb
        The command (:class:`hil.telemetry.keys.Verb`: its value is the key chunk).
    args
        The payload's keys, checked for this verb.
    """

    verb: Verb
    args: dict[str, Any]


def parse_command(verb: str, payload: bytes) -> Command:
    """Check a verb and its payload.

    Raises
    ------
    CommandError
        For an unknown verb, a payload that is not a JSON object, an unknown key, a missing
        key, or a value of the wrong type (NaN and ±inf included).
    """
    if verb not in VERBS:
        raise CommandError(f"unknown command {verb!r}; commands are {', '.join(VERBS)}")
    if len(payload) > MAX_PAYLOAD:
        raise CommandError(f"{verb}: payload of {len(payload)} bytes, at most {MAX_PAYLOAD}")
    if payload.strip():
        try:
            args = json.loads(payload)
        except (ValueError, RecursionError) as error:  # not UTF-8, not JSON, or nested too deep
            raise CommandError(f"{verb}: payload is not JSON: {error}") from None
    else:
        args = {}
    if not isinstance(args, dict):
        raise CommandError(f"{verb}: payload must be a JSON object, got {type(args).__name__}")
    checked = Verb(verb)
    if checked == Verb.SET_GAINS:
        if not args:
            raise CommandError('set-gains: give at least one gain, e.g. {"kp_per_s": 10}')
        return Command(checked, args)  # the law's own gains decide (hil.control.gains)
    schema = _SCHEMAS[checked]
    for key in args:
        if key not in schema:
            known = ", ".join(schema) or "none"
            raise CommandError(f"{verb}: unknown key {key!r} (keys: {known})")
    for key, (kind, required) in schema.items():
        if key not in args:
            if required:
                raise CommandError(f"{verb}: missing key {key!r}")
            continue
        _check(verb, key, kind, args[key])
    return Command(checked, args)


def estop_reason(payload: bytes) -> str:
    """The reason of an estop, whatever its payload: an estop is never refused.

    The ``reason`` of a JSON object payload, else ``requested`` for an empty payload, else a
    note on what was unreadable; in every case made printable and cut to :data:`MAX_ECHO`
    characters (:func:`printable`). Never raises.
    """
    if not payload.strip():
        return "requested"
    if len(payload) > 64 * MAX_PAYLOAD:  # not worth parsing: the estop still happens
        return f"requested (payload of {len(payload)} bytes not read)"
    try:
        args = json.loads(payload)
    except (ValueError, RecursionError):
        return "requested (payload not JSON: " + printable(payload.decode(errors="replace")) + ")"
    reason = args.get("reason") if isinstance(args, dict) else None
    if isinstance(reason, str) and reason.strip():
        return printable(reason)
    return "requested"


def printable(text: str, limit: int = MAX_ECHO) -> str:
    """``text`` safe to echo into a reply, an event or a terminal: control characters
    (newlines, terminal escapes) written as escapes (``\\n``, ``\\x1b``), at most ``limit``
    characters (then ``…``)."""
    out = "".join(ch if ch.isprintable() else ch.encode("unicode_escape").decode("ascii") for ch in text[: limit + 1])
    return out if len(out) <= limit else out[:limit] + "…"


def _check(verb: str, key: str, kind: str, value: Any) -> None:
    if kind == "str":
        if not isinstance(value, str) or not value.strip():
            raise CommandError(f"{verb}: {key} must be a non-empty string, got {value!r}")
        return
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not _finite(value) or value <= 0:
        raise CommandError(f"{verb}: {key} must be a positive number of seconds, got {value!r}")
    if value > MAX_DURATION_S:
        raise CommandError(
            f"{verb}: {key} is at most {MAX_DURATION_S:g} s (a run's per-cycle records are allocated "
            f"before its first cycle), got {value!r}"
        )


def _finite(value: int | float) -> bool:
    try:
        return math.isfinite(value)
    except OverflowError:  # a JSON integer beyond the float range
        return False
