"""Properties of mode-command parsing (``hil.service.commands.parse_command``) and of the gain
updates ``set-gains`` carries (``hil.control.gains.with_gains``): any verb with any payload, any
bytes or any JSON value, gives a checked :class:`Command` or a one-line :class:`CommandError`,
nothing else; what is accepted is what the verb's schema allows; and any accepted ``set-gains``
object gives a controller with checked gains or a :class:`GainError`.

A few hundred examples by default, 10 000 with ``pytest -m long`` (``property_settings``).
"""

from __future__ import annotations

import json
import math
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st

from hil.control import Controller, load_controller
from hil.control.gains import GainError, gains_of, tunable_gains, with_gains
from hil.service.commands import MAX_DURATION_S, MAX_PAYLOAD, Command, CommandError, parse_command
from hil.telemetry.keys import VERBS
from hil_common.robots import load_robot

_VERBS = st.one_of(st.sampled_from(VERBS), st.text(max_size=20), st.sampled_from([v.upper() for v in VERBS]))
_KEYS = st.sampled_from(["trajectory", "controller", "duration_s", "reason", "kp_per_s", "kp_nm_per_rad", "x", ""])
_NUMBERS = st.one_of(
    st.integers(),
    st.integers(-(10**400), 10**400),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0, -0.0, 1e-300, 5e-324, 1e308, 2**63, 10**400, -(10**400)]),
)
_JSON = st.recursive(
    st.none() | st.booleans() | _NUMBERS | st.text(max_size=10),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=10) | _KEYS, inner, max_size=3),
    max_leaves=8,
)


def _is_duration(value: Any) -> bool:
    return (
        isinstance(value, (int, float))
        and not isinstance(value, bool)
        and math.isfinite(value)
        and 0 < value <= MAX_DURATION_S
    )


def refused_or_checked(verb: str, payload: bytes) -> Command | None:
    """``parse_command``, asserting that it gives a Command of ``verb`` or a one-line CommandError."""
    try:
        command = parse_command(verb, payload)
    except CommandError as error:
        assert "\n" not in str(error)
        return None
    assert command.verb == verb and verb in VERBS and isinstance(command.args, dict)
    return command


def test_arbitrary_bytes_give_a_command_or_a_command_error(property_settings):
    @property_settings
    @given(verb=_VERBS, payload=st.binary(max_size=200) | st.binary(min_size=MAX_PAYLOAD - 2, max_size=MAX_PAYLOAD + 2))
    def check(verb: str, payload: bytes) -> None:
        refused_or_checked(verb, payload)

    check()


#: Values a schema must refuse or take: beyond every range, of every wrong type.
_AWKWARD = st.sampled_from(
    [
        10**400,
        -(10**400),
        2**1000,
        0,
        -0.0,
        -1,
        5e-324,
        1e308,
        math.nan,
        math.inf,
        -math.inf,
        True,
        False,
        None,
        "",
        " ",
        "\n",
        "x",
        "2",
        [],
        [1],
        {},
        {"a": 1},
    ]
)


@st.composite
def json_payloads(draw: st.DrawFn) -> bytes:
    """Any JSON value, mostly objects, written compactly, indented or padded with whitespace."""
    value = draw(st.dictionaries(_KEYS, _AWKWARD | _JSON, max_size=4) | _JSON)
    indent = draw(st.sampled_from([None, 0, 2]))
    text = json.dumps(value, indent=indent)  # NaN and ±inf as JSON5-style literals, as json.loads reads them
    return (draw(st.sampled_from(["", " ", "\n\t"])) + text + draw(st.sampled_from(["", " \n"]))).encode()


def test_arbitrary_json_values_give_a_command_or_a_command_error(property_settings):
    @property_settings
    @given(verb=st.sampled_from(VERBS), payload=json_payloads())
    def check(verb: str, payload: bytes) -> None:
        command = refused_or_checked(verb, payload)
        if command is None or verb == "set-gains":  # set-gains is checked against the law (below)
            return
        for key, value in command.args.items():  # what got through is what the schema allows
            if key == "duration_s":
                assert _is_duration(value)
            else:
                assert key in ("trajectory", "controller", "reason") and isinstance(value, str) and value.strip()

    check()


_WORDS = st.text(min_size=1, max_size=20).filter(str.strip)


@st.composite
def valid_commands(draw: st.DrawFn) -> tuple[str, dict[str, Any]]:
    """A verb with a payload its schema accepts (optional keys present or not)."""
    verb = draw(st.sampled_from(VERBS))
    durations = st.floats(min_value=5e-324, max_value=MAX_DURATION_S) | st.integers(1, int(MAX_DURATION_S))
    optional = {
        "start": {"trajectory": _WORDS, "controller": _WORDS, "duration_s": durations},
        "estop": {"reason": _WORDS},
        "set-trajectory": {"duration_s": durations},
    }.get(verb, {})
    args = {key: draw(strategy) for key, strategy in optional.items() if draw(st.booleans())}
    if verb == "set-controller":
        args["controller"] = draw(_WORDS)
    elif verb == "set-trajectory":
        args["trajectory"] = draw(_WORDS)
    elif verb == "set-gains":
        args = draw(st.dictionaries(st.text(max_size=10), _JSON, min_size=1, max_size=3))
    return verb, args


def test_a_payload_the_schema_allows_is_accepted_as_sent(property_settings):
    @property_settings
    @given(command=valid_commands())
    def check(command: tuple[str, dict[str, Any]]) -> None:
        verb, args = command
        payload = json.dumps(args).encode()
        if len(payload) > MAX_PAYLOAD:
            return
        parsed = parse_command(verb, payload)
        assert parsed.verb == verb and json.dumps(parsed.args) == json.dumps(args)

    check()


@pytest.mark.parametrize(
    "payload",
    [b"[" * 2000, b'{"reason": ' + b"[" * 1500 + b"]" * 1500 + b"}", b'{"reason": "x", "y": ' + b"[" * 3000],
    ids=["array-nested-too-deep", "value-nested-too-deep", "unclosed-nesting-too-deep"],
)
def test_json_nested_beyond_the_parsers_limit_is_a_command_error(payload):
    # Within MAX_PAYLOAD, yet deep enough for json.loads to raise RecursionError.
    assert len(payload) <= MAX_PAYLOAD
    with pytest.raises(CommandError, match="payload is not JSON"):
        parse_command("estop", payload)


# -- set-gains: through the running law's gains ---------------------------------------------------


@pytest.fixture(scope="module")
def controllers() -> list[Controller]:
    """A controller of each kind of tunable gains (scalar, per joint) and one without."""
    scara, cicese = load_robot("scara"), load_robot("cicese")
    return [
        load_controller("pd", scara),
        load_controller("pd-mbt", scara),
        load_controller("pd-ff", cicese),
        load_controller("sfc-ff", cicese),
    ]


@st.composite
def gain_updates(draw: st.DrawFn, controller: Controller) -> bytes:
    """A set-gains payload: the law's own gain names (or others) with any JSON value, numbers and
    pairs of numbers most of all."""
    names = st.sampled_from(sorted(tunable_gains(controller)) or ["kp_per_s"]) | st.text(max_size=8)
    values = _NUMBERS | st.lists(_NUMBERS, min_size=2, max_size=2) | _JSON
    return json.dumps(draw(st.dictionaries(names, values, max_size=3))).encode()


def test_a_set_gains_payload_gives_checked_gains_or_a_gain_error(property_settings, controllers):
    @property_settings
    @given(data=st.data())
    def check(data: st.DataObject) -> None:
        controller = data.draw(st.sampled_from(controllers))
        command = refused_or_checked("set-gains", data.draw(gain_updates(controller)))
        if command is None:
            return
        try:
            updated = with_gains(controller, command.args)
        except GainError as error:
            assert "\n" not in str(error)
            return
        for name, value in gains_of(updated).items():
            arity, zero_ok = tunable_gains(controller)[name]
            values = value if arity == 2 else [value]
            assert all(math.isfinite(v) and (v > 0 or (zero_ok and v == 0)) for v in values), (name, value)
            if name in command.args:
                sent = command.args[name]
                sent = sent if isinstance(sent, list) else [sent]  # a scalar gain may come as [x]
                assert values == [float(v) for v in sent]

    check()
