"""Mode commands checked at the boundary (hil.service.commands.parse_command): every verb with
its keys accepted, every malformed payload refused with a CommandError that says why. The
properties over arbitrary bytes and JSON values are in test_commands_properties.py."""

from __future__ import annotations

import json

import pytest

from hil.service.commands import MAX_PAYLOAD, Command, CommandError, parse_command
from hil.telemetry.keys import VERBS, Verb

# -- accepted ------------------------------------------------------------------------------

ACCEPTED = [
    ("start", b"", {}),
    ("start", b"{}", {}),
    ("start", b"  \n ", {}),  # whitespace only: no payload
    ("start", b'{"trajectory": "bertol-wave"}', {"trajectory": "bertol-wave"}),
    ("start", b'{"controller": "pd-mbt", "duration_s": 2}', {"controller": "pd-mbt", "duration_s": 2}),
    (
        "start",
        b'{"trajectory": "kelly-joint", "controller": "pd-ff", "duration_s": 0.5}',
        {"trajectory": "kelly-joint", "controller": "pd-ff", "duration_s": 0.5},
    ),
    ("stop", b"", {}),
    ("stop", b"{}", {}),
    ("estop", b"", {}),
    ("estop", b'{"reason": "operator"}', {"reason": "operator"}),
    ("clear-fault", b"{}", {}),
    ("set-controller", b'{"controller": "pd"}', {"controller": "pd"}),
    # set-gains: any non-empty object; the running law's gains decide (hil.control.gains)
    ("set-gains", b'{"kp_per_s": 10}', {"kp_per_s": 10}),
    ("set-gains", b'{"kp_nm_per_rad": [100, 50.5]}', {"kp_nm_per_rad": [100, 50.5]}),
    ("set-trajectory", b'{"trajectory": "bertol-wave"}', {"trajectory": "bertol-wave"}),
    (
        "set-trajectory",
        b'{"trajectory": "bertol-wave", "duration_s": 1e-3}',
        {"trajectory": "bertol-wave", "duration_s": 1e-3},
    ),
]


def test_the_verbs_are_the_old_strings():
    """A verb is the last chunk of ``hil/<rig>/cmd/<verb>`` and the reply's ``verb``: the strings
    of before the enum."""
    assert VERBS == ("start", "stop", "estop", "clear-fault", "set-controller", "set-gains", "set-trajectory")
    assert all(isinstance(verb, Verb) and json.dumps(verb) == f'"{verb.value}"' for verb in VERBS)
    assert ", ".join(VERBS) == "start, stop, estop, clear-fault, set-controller, set-gains, set-trajectory"
    command = parse_command("set-gains", b'{"kp_per_s": 1}')
    assert command.verb is Verb.SET_GAINS and json.dumps({"verb": command.verb}) == '{"verb": "set-gains"}'


def test_the_table_covers_every_verb():
    assert {verb for verb, _, _ in ACCEPTED} == set(VERBS)


@pytest.mark.parametrize(("verb", "payload", "args"), ACCEPTED)
def test_every_verb_with_its_keys_is_accepted(verb, payload, args):
    command = parse_command(verb, payload)
    assert command == Command(verb, args)


# -- refused -------------------------------------------------------------------------------

REFUSED = [
    # unknown verbs (verbs are exact: no case folding, no whitespace)
    ("bogus", b"", "unknown command 'bogus'"),
    ("", b"", "unknown command ''"),
    ("START", b"", "unknown command 'START'"),
    ("start ", b"", "unknown command"),
    # not JSON
    ("start", b"{", "start: payload is not JSON"),
    ("start", b"{'trajectory': 'x'}", "payload is not JSON"),
    ("stop", b"\xff\xfe", "stop: payload is not JSON"),
    ("start", b"trajectory=circle", "payload is not JSON"),
    # JSON, not an object
    ("start", b"[]", "payload must be a JSON object, got list"),
    ("stop", b"3", "payload must be a JSON object, got int"),
    ("estop", b'"now"', "payload must be a JSON object, got str"),
    ("clear-fault", b"null", "payload must be a JSON object, got NoneType"),
    ("set-gains", b"[10]", "payload must be a JSON object, got list"),
    # unknown keys
    ("start", b'{"speed": 1}', "start: unknown key 'speed' (keys: trajectory, controller, duration_s)"),
    ("stop", b'{"now": true}', "stop: unknown key 'now' (keys: none)"),
    ("clear-fault", b'{"force": 1}', "unknown key 'force'"),
    ("set-controller", b'{"controller": "pd", "gains": {}}', "unknown key 'gains'"),
    ("set-trajectory", b'{"trajectory": "bertol-wave", "controller": "pd"}', "unknown key 'controller'"),
    # missing keys
    ("set-controller", b"{}", "set-controller: missing key 'controller'"),
    ("set-controller", b"", "missing key 'controller'"),
    ("set-trajectory", b'{"duration_s": 1}', "set-trajectory: missing key 'trajectory'"),
    ("set-gains", b"{}", "set-gains: give at least one gain"),
    ("set-gains", b"", "give at least one gain"),
    # wrong types
    ("set-controller", b'{"controller": 3}', "controller must be a non-empty string, got 3"),
    ("set-controller", b'{"controller": ""}', "controller must be a non-empty string"),
    ("set-controller", b'{"controller": "   "}', "controller must be a non-empty string"),
    ("set-controller", b'{"controller": ["pd"]}', "controller must be a non-empty string"),
    ("start", b'{"trajectory": null}', "trajectory must be a non-empty string, got None"),
    ("estop", b'{"reason": 1}', "reason must be a non-empty string"),
    ("start", b'{"duration_s": "2"}', "duration_s must be a positive number of seconds, got '2'"),
    ("start", b'{"duration_s": true}', "duration_s must be a positive number of seconds, got True"),
    ("start", b'{"duration_s": [1]}', "duration_s must be a positive number"),
    ("start", b'{"duration_s": null}', "duration_s must be a positive number"),
    # durations that are not positive and finite
    ("start", b'{"duration_s": 0}', "duration_s must be a positive number of seconds, got 0"),
    ("start", b'{"duration_s": -1}', "got -1"),
    ("start", b'{"duration_s": -0.0}', "got -0.0"),
    ("start", b'{"duration_s": NaN}', "got nan"),
    ("start", b'{"duration_s": Infinity}', "got inf"),
    ("start", b'{"duration_s": -Infinity}', "got -inf"),
    ("start", b'{"duration_s": 1e400}', "got inf"),  # overflows to inf in json.loads
    ("start", b'{"duration_s": 1' + b"0" * 400 + b"}", "duration_s must be a positive number of seconds, got 1000"),
    ("set-trajectory", b'{"trajectory": "bertol-wave", "duration_s": NaN}', "duration_s must be a positive number"),
    ("set-trajectory", b'{"trajectory": "bertol-wave", "duration_s": -2}', "duration_s must be a positive number"),
]


@pytest.mark.parametrize(("verb", "payload", "reason"), REFUSED)
def test_malformed_commands_are_refused_with_the_reason(verb, payload, reason):
    with pytest.raises(CommandError) as caught:
        parse_command(verb, payload)
    assert reason in str(caught.value)
    assert "\n" not in str(caught.value)  # one line, fit for a reply and an event


def test_an_unknown_verb_lists_the_commands():
    with pytest.raises(CommandError, match="commands are " + ", ".join(VERBS)):
        parse_command("bogus", b"")


def test_the_payload_size_is_bounded():
    padded = b'{"reason": "' + b"x" * (MAX_PAYLOAD - 14) + b'"}'
    assert len(padded) == MAX_PAYLOAD
    assert parse_command("estop", padded).verb == "estop"
    with pytest.raises(CommandError, match=f"payload of {MAX_PAYLOAD + 1} bytes, at most {MAX_PAYLOAD}"):
        parse_command("estop", padded[:-2] + b'x"}')


def test_a_command_error_is_a_value_error():
    assert issubclass(CommandError, ValueError)


def test_a_run_longer_than_ten_minutes_is_refused():
    from hil.service.commands import MAX_DURATION_S

    assert parse_command("start", b'{"duration_s": 600}').args == {"duration_s": 600}
    with pytest.raises(CommandError, match="duration_s is at most 600 s"):
        parse_command("start", json.dumps({"duration_s": MAX_DURATION_S + 0.1}).encode())
