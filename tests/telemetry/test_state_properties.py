"""Properties of the state sample's codecs (``hil.telemetry.state``): both forms round-trip over
the whole range of every field, and any payload at all, in either form and under any encoding
string, decodes to a sample or raises :class:`StateDecodeError`, nothing else.

A few hundred examples by default, 10 000 with ``pytest -m long`` (``property_settings``).
"""

from __future__ import annotations

import json
import math
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st

from hil.telemetry import state

_FLOATS = st.floats(allow_nan=True, allow_infinity=True)
_PAIRS = st.tuples(_FLOATS, _FLOATS)
_INTS = {
    "u8": st.integers(0, 2**8 - 1),
    "u32": st.integers(0, 2**32 - 1),
    "u64": st.integers(0, 2**64 - 1),
    "i64": st.integers(-(2**63), 2**63 - 1),
}

#: Keyword arguments of :func:`state.encode`, over the whole range of every field (the timing
#: fields beyond 32 bits, which the encoder saturates).
SAMPLES = st.fixed_dictionaries(
    {
        "run": _INTS["u32"],
        "cycle": _INTS["u64"],
        "phase": _INTS["u8"],
        "t_s": _FLOATS,
        "stamp_ns": _INTS["i64"],
        "lateness_ns": _INTS["i64"],
        "compute_ns": st.integers(0, 2**40),
        "latency_ns": st.integers(0, 2**40),
        "q": _PAIRS,
        "dq": _PAIRS,
        "q_d": _PAIRS,
        "x": _PAIRS,
        "x_d": _PAIRS,
        "error": _PAIRS,
        "tau": _PAIRS,
        "current": _PAIRS,
        "saturated": st.tuples(st.booleans(), st.booleans()),
    }
)

#: encode()'s argument name of each field.
_ARGUMENT = {
    "q_rad": "q",
    "dq_rad_s": "dq",
    "q_d_rad": "q_d",
    "x_m": "x",
    "x_d_m": "x_d",
    "tau_nm": "tau",
    "current_a": "current",
}


def same(a: Any, b: Any) -> bool:
    """Equal, NaN equal to NaN (element-wise for pairs)."""
    if isinstance(a, tuple):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    return a == b or (isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b))


def test_the_binary_form_round_trips(property_settings):
    @property_settings
    @given(fields=SAMPLES)
    def check(fields: dict[str, Any]) -> None:
        payload = state.encode(**fields)
        assert len(payload) == state.SIZE
        sample = state.decode(payload)
        assert list(sample) == list(state.NAMES)
        for name, value in sample.items():
            given_value = fields[_ARGUMENT.get(name, name)]
            if name in ("compute_ns", "latency_ns"):
                given_value = min(given_value, 2**32 - 1)
            assert same(value, given_value), name

    check()


def test_the_json_form_round_trips_with_non_finite_numbers_as_null(property_settings):
    @property_settings
    @given(fields=SAMPLES)
    def check(fields: dict[str, Any]) -> None:
        sample = state.decode(state.encode(**fields))
        text = state.encode_json(sample)
        assert b"NaN" not in text and b"Infinity" not in text  # strict JSON for any client
        back = state.decode_payload(text, state.JSON_ENCODING)
        for name, value in sample.items():
            if isinstance(value, float) or (isinstance(value, tuple) and isinstance(value[0], float)):
                values = value if isinstance(value, tuple) else (value,)
                expected = tuple(v if math.isfinite(v) else math.nan for v in values)
                assert same(back[name] if isinstance(value, tuple) else (back[name],), expected), name
            else:
                assert back[name] == value, name

    check()


def test_arbitrary_bytes_decode_or_raise_state_decode_error(property_settings):
    # Lengths around the sample's, and exactly its: only then are the pair length bytes checked.
    @property_settings
    @given(
        payload=st.binary(max_size=400) | st.binary(min_size=state.SIZE, max_size=state.SIZE),
        encoding=st.sampled_from([state.BINARY_ENCODING, state.JSON_ENCODING, "", "text/plain"]) | st.text(max_size=30),
    )
    def check(payload: bytes, encoding: str) -> None:
        for decode in (state.decode, lambda p: state.decode_payload(p, encoding)):
            try:
                sample = decode(payload)
            except state.StateDecodeError as error:
                assert "\n" not in str(error)
            else:
                assert set(sample) == set(state.NAMES)

    check()


_SIZES = {"u8": 1, "u32": 4, "u64": 8, "i64": 8, "f64": 8, "2×f64": 17, "2×bool": 3}


def test_a_sample_sized_payload_with_good_pair_lengths_always_decodes(property_settings):
    @property_settings
    @given(data=st.data())
    def check(data: st.DataObject) -> None:
        payload = bytearray(data.draw(st.binary(min_size=state.SIZE, max_size=state.SIZE)))
        offset = 0
        for f in state.FIELDS:  # the sequence length byte 2 before every pair
            if f.kind.startswith("2×"):
                payload[offset] = state.PAIR
            offset += _SIZES[f.kind]
        sample = state.decode(bytes(payload))
        for f in state.FIELDS:
            values = sample[f.name] if f.kind.startswith("2×") else (sample[f.name],)
            kind = bool if f.kind.endswith("bool") else float if f.kind.endswith("f64") else int
            assert all(type(v) is kind for v in values), f.name

    check()


_JSON = st.recursive(
    st.none() | st.booleans() | st.integers() | st.integers(-(10**400), 10**400) | _FLOATS | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=8), inner, max_size=3),
    max_leaves=8,
)


#: Field values a decoder must refuse: beyond every range, of a wrong type or length.
_AWKWARD = st.sampled_from(
    [
        10**400,
        -(10**400),
        2**64,
        -1,
        [0.0, 10**400],
        [10**400, None],
        [None, None],
        [True, 1],
        [1, True],
        "1",
        [],
        [1.0],
        [1.0, 2.0, 3.0],
        1.5,
        None,
        True,
    ]
)


@st.composite
def json_samples(draw: st.DrawFn) -> Any:
    """Arbitrary JSON values, and objects with every field of a sample whose values are arbitrary."""
    if draw(st.booleans()):
        return draw(_JSON)
    good = state.to_json_dict(state.decode(state.encode(**draw(SAMPLES))))
    for name in draw(st.lists(st.sampled_from(state.NAMES), min_size=1, max_size=2)):
        good[name] = draw(_AWKWARD | _JSON)
    return good


def test_arbitrary_json_values_decode_or_raise_state_decode_error(property_settings):
    @property_settings
    @given(value=json_samples())
    def check(value: Any) -> None:
        try:
            sample = state.from_json_dict(value)
        except state.StateDecodeError as error:
            assert "\n" not in str(error)
        else:
            assert set(sample) == set(state.NAMES)
        try:
            state.decode_payload(json.dumps(value).encode(), state.JSON_ENCODING)
        except state.StateDecodeError:
            pass

    check()


@pytest.mark.parametrize(
    "payload",
    [b"[" * 100_000, b"1" * 5000, b'{"run": ' + b"9" * 5000 + b"}"],
    ids=["nested-too-deep", "integer-too-long", "field-too-long"],
)
def test_json_beyond_the_parsers_limits_is_a_state_decode_error(payload):
    # json.loads raises RecursionError and a plain ValueError (more than 4300 digits) here.
    with pytest.raises(state.StateDecodeError, match="not JSON"):
        state.decode_payload(payload, state.JSON_ENCODING)


def test_an_integer_beyond_the_float_range_in_a_float_field_is_a_state_decode_error():
    # Found by the long run: float() of a 400-digit JSON integer raised OverflowError.
    sample = state.to_json_dict(
        state.decode(
            state.encode(
                **{
                    "run": 1,
                    "cycle": 0,
                    "phase": 0,
                    "t_s": 0.0,
                    "stamp_ns": 0,
                    "lateness_ns": 0,
                    "compute_ns": 0,
                    "latency_ns": 0,
                    "q": (0.0, 0.0),
                    "dq": (0.0, 0.0),
                    "q_d": (0.0, 0.0),
                    "x": (0.0, 0.0),
                    "x_d": (0.0, 0.0),
                    "error": (0.0, 0.0),
                    "tau": (0.0, 0.0),
                    "current": (0.0, 0.0),
                    "saturated": (False, False),
                }
            )
        )
    )
    sample["q_rad"] = [None, 10**400]
    with pytest.raises(state.StateDecodeError, match="q_rad: expected a number or null, got an integer of 1329 bits"):
        state.decode_payload(json.dumps(sample).encode(), state.JSON_ENCODING)
