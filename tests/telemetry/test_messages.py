"""Event kinds: the enum keeps the strings the events carried before it, in the schema's order."""

from __future__ import annotations

import json

from hil.telemetry import messages
from hil.telemetry.messages import EVENT_KINDS, EventKind


def test_event_kinds_are_the_strings_on_the_wire() -> None:
    assert EVENT_KINDS == (
        "mode",
        "command",
        "fault",
        "run-start",
        "run-end",
        "controller",
        "telemetry",
        "rate-anomaly",
        "zenoh-link",
        "approach",
    )
    assert json.dumps(list(EVENT_KINDS)) == json.dumps([kind.value for kind in EventKind])  # the MCAP schema's enum


def test_an_event_with_an_enum_kind_is_the_bytes_of_one_with_the_string() -> None:
    by_enum = messages.dumps(messages.event(EventKind.RUN_END, "run 3 ended", 1_500_000_000, run=3))
    by_string = messages.dumps(messages.event("run-end", "run 3 ended", 1_500_000_000, run=3))
    assert by_enum == by_string
    assert b'"kind":"run-end"' in by_enum
