"""The JSON messages of ``hil/<rig>/status``, ``stats``, ``events`` and of command replies.

All are UTF-8 JSON objects (Zenoh encoding ``application/json``). Their fields are listed in
docs/zenoh.md's "The public interface"; the builders here are the one place they are made, and the
schemas here are what the recorder registers so that Foxglove can plot them.

Events carry the fields of Foxglove's ``foxglove.Log`` (``timestamp``, ``level``, ``message``,
``name``, ``file``, ``line``) and two more: ``kind`` (what happened) and ``data`` (details), so
a recording shows them as log messages without conversion.

This module is pure: json only, no Zenoh.
"""

from __future__ import annotations

import json
import math
from enum import StrEnum
from typing import Any

from hil.supervisor import MODES as SUPERVISOR_MODES

#: Modes of the controller service (``status.mode``).
MODES = SUPERVISOR_MODES

#: foxglove.Log levels.
LEVELS = {"debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}


class EventKind(StrEnum):
    """What an event on ``hil/<rig>/events`` is about: its ``kind`` field, these strings on the wire."""

    MODE = "mode"  # the service's mode changed
    COMMAND = "command"  # a command was applied
    FAULT = "fault"  # the supervisor or a drive faulted
    RUN_START = "run-start"
    RUN_END = "run-end"
    CONTROLLER = "controller"  # the control law was switched
    TELEMETRY = "telemetry"  # the publisher's own health (samples dropped)
    RATE_ANOMALY = "rate-anomaly"  # the loop ran off its rate
    ZENOH_LINK = "zenoh-link"  # the router was lost or found again
    APPROACH = "approach"  # the move to the trajectory's first point


#: Event kinds, as the schema lists them.
EVENT_KINDS = tuple(EventKind)

JSON_ENCODING = "application/json"


def dumps(message: dict[str, Any]) -> bytes:
    """A message as compact JSON bytes; NaN and ±inf become null (JSON has neither)."""
    return json.dumps(_finite(message), separators=(",", ":")).encode()


def _finite(value: Any) -> Any:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    return value


def event(
    kind: str, message: str, stamp_ns: int, level: str = "info", source: str = "hil.controller", **data: Any
) -> dict[str, Any]:
    """An event: foxglove.Log fields plus ``kind`` and ``data``.

    Parameters
    ----------
    kind
        One of :data:`EVENT_KINDS`.
    message
        One human-readable line.
    stamp_ns
        When it happened (CLOCK_MONOTONIC of the publishing host) [ns].
    level
        A key of :data:`LEVELS`.
    source
        foxglove.Log ``name``: the process that logged it.
    data
        Details, JSON-serialisable.
    """
    return {
        "timestamp": {"sec": stamp_ns // 1_000_000_000, "nsec": stamp_ns % 1_000_000_000},
        "level": LEVELS[level],
        "message": message,
        "name": source,
        "file": "",
        "line": 0,
        "kind": kind,
        "data": data,
    }


def reply_ok(verb: str, message: str, **details: Any) -> dict[str, Any]:
    """The reply to an accepted command."""
    return {"ok": True, "verb": verb, "message": message, **details}


def reply_refused(verb: str, reason: str, **details: Any) -> dict[str, Any]:
    """The reply to a refused command: ``ok`` false and why."""
    return {"ok": False, "verb": verb, "reason": reason, **details}


def _object(title: str, properties: dict[str, Any], required: list[str]) -> dict[str, Any]:
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "type": "object",
        "properties": properties,
        "required": required,
    }


_NUMBER_OR_NULL = {"type": ["number", "null"]}

#: JSON schema of ``hil/<rig>/events`` (foxglove.Log plus kind and data).
EVENT_SCHEMA = _object(
    "foxglove.Log",
    {
        "timestamp": {
            "type": "object",
            "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0}},
            "required": ["sec", "nsec"],
        },
        "level": {"type": "integer", "enum": sorted(LEVELS.values()) + [0]},
        "message": {"type": "string"},
        "name": {"type": "string"},
        "file": {"type": "string"},
        "line": {"type": "integer", "minimum": 0},
        "kind": {"type": "string", "enum": list(EVENT_KINDS)},
        "data": {"type": "object"},
    },
    ["timestamp", "level", "message", "name", "file", "line"],
)

#: JSON schema of ``hil/<rig>/status``.
STATUS_SCHEMA = _object(
    "hil.Status",
    {
        "rig": {"type": "string"},
        "mode": {"type": "string", "enum": list(MODES)},
        "holding": {"type": "boolean", "description": "idle but holding the last point under control"},
        "controller": {"type": "string"},
        "space": {"type": "string", "enum": ["operational", "joint"]},
        "trajectory": {"type": "string"},
        "run": {"type": "integer"},
        "cycle": {"type": ["integer", "null"]},
        "t_s": _NUMBER_OR_NULL,
        "end_of_run": {"type": "string", "enum": ["hold", "disable"]},
        "timing": {"type": "string", "enum": ["lockstep", "realtime"]},
        "stop_reason": {"type": ["string", "null"]},
        "drives": {
            "type": "array",
            "items": {
                "type": "object",
                "properties": {
                    "node": {"type": "integer"},
                    "joint": {"type": "string"},
                    "state": {"type": "string"},
                    "fault": {"type": "string"},
                    "current_a": _NUMBER_OR_NULL,
                    "seen": {"type": "boolean"},
                },
            },
        },
        "bad_frames": {"type": "object", "additionalProperties": {"type": "integer"}},
        "encoder_misses": {"type": "array", "items": {"type": "integer"}},
        "stamp_ns": {"type": "integer"},
    },
    ["rig", "mode", "controller", "trajectory", "drives", "bad_frames", "stamp_ns"],
)

#: Keys of ``hil/<rig>/stats`` with their units (all numbers; null when there were no cycles).
STATS_KEYS = (
    ("window_s", "s", "length of the window these numbers cover"),
    ("cycles", "", "control cycles in the window"),
    ("lateness_us_p50", "µs", "median wake-up lateness"),
    ("lateness_us_p99", "µs", "99th percentile of the wake-up lateness"),
    ("lateness_us_max", "µs", "largest wake-up lateness"),
    ("compute_us_p50", "µs", "median compute time"),
    ("compute_us_max", "µs", "largest compute time"),
    ("deadline_misses", "", "cycles whose last command went out after their period"),
    ("bus_load_fraction", "", "bits of the frames the controller sent and received / bit rate"),
    ("bus_frames_per_s", "1/s", "those frames per second"),
    ("telemetry_published", "", "state samples published in the window"),
    ("telemetry_dropped", "", "state samples the loop produced but the publisher dropped (queue full)"),
    ("telemetry_dropped_total", "", "the same since the service started"),
    ("stamp_ns", "ns", "CLOCK_MONOTONIC of the controller host"),
)

#: JSON schema of ``hil/<rig>/stats``.
STATS_SCHEMA = _object(
    "hil.Stats",
    {
        name: {"type": ["number", "null"], "description": f"{text}" + (f" [{unit}]" if unit else "")}
        for name, unit, text in STATS_KEYS
    },
    [name for name, _, _ in STATS_KEYS],
)
