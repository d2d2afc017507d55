"""Properties of the fault specs from outside (``hil_common.fault_spec``): any ``--fault`` text gives a
:class:`FaultSpec` or a one-line :class:`FaultSpecError`, any scenario file's contents give a
list of specs or a :class:`ConfigError` naming the file, and reading any spec's values through
``number``/``integer``/``choice``/``finish`` gives a value or a FaultSpecError, nothing else.
What is written as ``KIND:key=value,…`` parses back to the same kind and values.

A few hundred examples by default, 10 000 with ``pytest -m long`` (``property_settings``).
"""

from __future__ import annotations

import itertools
import math
import re
from typing import Any

import pytest
import tomli_w
from hypothesis import given
from hypothesis import strategies as st

from hil_common import CONFIG_DIR
from hil_common.config import ConfigError
from hil_common.fault_spec import FaultSpec, FaultSpecError, load_fault_file, parse_fault

_KIND = re.compile(r"[a-z][a-z0-9-]*")
_KEY = re.compile(r"[a-z][a-z0-9_]*")
_files = itertools.count()

KINDS = st.from_regex(_KIND, fullmatch=True).map(lambda k: k[:20])
KEYS = st.from_regex(_KEY, fullmatch=True).map(lambda k: k[:20])


def read_every_value(spec: FaultSpec) -> None:
    """Read each value as every type a consumer might ask for, with bounds; only FaultSpecError
    may come out, and only values of the asked type."""
    for key in [*spec.params, "missing"]:
        for read in (
            lambda: spec.number(key),  # noqa: B023 (called in this iteration)
            lambda: spec.number(key, 0.5, minimum=0.0, maximum=1.0),  # noqa: B023 (called in this iteration)
            lambda: spec.integer(key),  # noqa: B023 (called in this iteration)
            lambda: spec.integer(key, 1, minimum=1, maximum=127),  # noqa: B023 (called in this iteration)
            lambda: spec.choice(key, ["to-controller", "to-drives"]),  # noqa: B023 (called in this iteration)
        ):
            try:
                value = read()
            except FaultSpecError as error:
                assert "\n" not in str(error) and spec.source in str(error)
            else:
                assert isinstance(value, (int, float, str)) and not isinstance(value, bool)
                assert not isinstance(value, float) or math.isfinite(value)
    try:
        spec.finish()
    except FaultSpecError as error:
        assert "\n" not in str(error)
    try:
        raise spec.unknown_kind(["drop", "delay"])
    except FaultSpecError as error:
        assert spec.kind in str(error) or repr(spec.kind) in str(error)


# -- --fault KIND:key=value,… ------------------------------------------------------------------------

_VALUE_TEXT = st.one_of(
    st.text(max_size=12),
    st.integers().map(str),
    st.integers(-(10**400), 10**400).map(str),
    st.integers(0, 2**64).map(hex),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.sampled_from(["true", "False", "nan", "-inf", "1e400", "0x", "0b102", "1_000", "=", " ", "9" * 5000]),
)


@st.composite
def fault_texts(draw: st.DrawFn) -> str:
    """Anything at all, or something shaped like ``KIND:key=value,…`` with broken parts."""
    if draw(st.integers(0, 3)) == 0:
        return draw(st.text(max_size=40))
    kind = draw(KINDS | st.text(max_size=8))
    items = []
    for _ in range(draw(st.integers(0, 4))):
        key = draw(KEYS | st.text(max_size=6))
        items.append(key + draw(st.sampled_from(["=", "=", " = ", "", "=="])) + draw(_VALUE_TEXT))
    separator = draw(st.sampled_from([",", ", ", ",,", ";"]))
    return kind + draw(st.sampled_from([":", ":", "", " : "])) + separator.join(items)


def test_any_fault_text_gives_a_spec_or_a_fault_spec_error(property_settings):
    @property_settings
    @given(text=fault_texts())
    def check(text: str) -> None:
        try:
            spec = parse_fault(text)
        except FaultSpecError as error:
            assert "\n" not in str(error) and repr(text) in str(error)
            return
        assert _KIND.fullmatch(spec.kind), spec.kind
        assert all(_KEY.fullmatch(key) for key in spec.params)
        assert all(isinstance(value, (bool, int, float, str)) for value in spec.params.values())
        read_every_value(spec)

    check()


_WORDS = st.from_regex(r"[a-z][a-z./_-]{0,15}", fullmatch=True).filter(
    lambda w: w.lower() not in ("true", "false", "nan", "inf", "infinity")
)
_WRITTEN = st.one_of(
    st.booleans().map(lambda b: (b, str(b).lower())),
    st.integers(-(10**300), 10**300).map(lambda i: (i, str(i))),
    st.integers(0, 2**64).map(lambda i: (i, hex(i))),
    st.floats(allow_nan=True, allow_infinity=True).map(lambda f: (f, repr(f))),
    _WORDS.map(lambda w: (w, w)),
)


def test_a_written_spec_parses_back_to_its_kind_and_values(property_settings):
    @property_settings
    @given(kind=KINDS, params=st.dictionaries(KEYS, _WRITTEN, max_size=5))
    def check(kind: str, params: dict[str, tuple[Any, str]]) -> None:
        text = kind + (":" + ",".join(f"{key}={written}" for key, (_, written) in params.items()) if params else "")
        spec = parse_fault(text)
        assert spec.kind == kind and list(spec.params) == list(params)
        for key, (value, _) in params.items():
            parsed = spec.params[key]
            assert type(parsed) is type(value) and (parsed == value or (math.isnan(value) and math.isnan(parsed)))

    check()


def test_an_integer_beyond_the_float_range_is_a_fault_spec_error():
    spec = parse_fault("drop:p=" + "9" * 400)
    assert spec.integer("p") == int("9" * 400)
    with pytest.raises(FaultSpecError, match="p: expected a finite number, got an integer of 1329 bits"):
        spec.number("p")


def test_a_kind_ending_in_a_line_break_is_refused():
    # ``$`` matches before a final newline: the kind "drop\n" used to pass the check.
    with pytest.raises(FaultSpecError, match="expected KIND"):
        parse_fault("drop\n:p=1")


# -- the consumers: the emulator's schedule and the bus proxy -------------------------------------

#: Specs each consumer takes (the emulator's first, then the proxy's): the seeds of the edits below.
_GOOD = [
    "encoder-freeze:joint=1,at_s=2.0,duration_s=0.5",
    "encoder-jump:joint=2,counts=-0x10",
    "drive-fault:joint=1",
    "drive-silent:joint=2,at_s=1",
    "drop:direction=to-controller,frame=encoder,node=1,at_sync=500,burst=3",
    "drop:p=0.1",
    "delay:delay_s=0.01",
    "duplicate:copies=2",
    "reorder",
    "corrupt:bits=3",
    "spoof:as_id=0x181",
    "babble:rate_hz=100",
    "error-frames",
    "bus-off",
    "silence:node=1",
    "encoder-freeze:node=1",
    "encoder-jump:node=2,counts=100",
]
#: Keys and words the consumers read, to edit the seeds with.
_REAL_KEYS = [
    "joint",
    "at_s",
    "duration_s",
    "counts",
    "direction",
    "frame",
    "node",
    "p",
    "at_sync",
    "duration_syncs",
    "burst",
    "every",
    "delay_s",
    "copies",
    "bits",
    "as_id",
    "id",
    "rate_hz",
    "class",
]
_REAL_WORDS = [
    "to-controller",
    "to-drives",
    "both",
    "any",
    "encoder",
    "status",
    "sync",
    "current-cmd",
    "drive-control",
    "velocity",
    "bus-error",
    "passive",
    "warning",
    "no-ack",
    "bus-off",
]


@st.composite
def consumer_texts(draw: st.DrawFn) -> str:
    """A spec a consumer takes, with up to three edits: a key set to an awkward value (its own,
    or another the consumers read), or a key dropped."""
    kind, _, rest = draw(st.sampled_from(_GOOD)).partition(":")
    params = dict(item.split("=") for item in rest.split(",")) if rest else {}
    values = st.one_of(
        st.sampled_from(_REAL_WORDS),
        st.integers(-3, 200).map(str),
        st.sampled_from(
            [
                "0",
                "-1",
                "1e400",
                "nan",
                "inf",
                "-0.0",
                "1e-300",
                "0.5",
                "9" * 400,
                "0x7ff",
                "0x800",
                "true",
                "2.5",
                "60.0001",
                "1e308",
                "3",
                "128",
            ]
        ),
        _VALUE_TEXT.filter(lambda v: v.strip() and "," not in v),
    )
    for _ in range(draw(st.integers(0, 3))):
        keys = st.sampled_from(sorted(params)) if params else st.sampled_from(_REAL_KEYS)
        key = draw(keys | st.sampled_from(_REAL_KEYS))
        if params and draw(st.integers(0, 4)) == 0:
            params.pop(key, None)
        else:
            params[key] = draw(values)
    return kind + (":" + ",".join(f"{key}={value}" for key, value in params.items()) if params else "")


def test_a_spec_given_to_either_consumer_is_taken_or_a_fault_spec_error(property_settings):
    from hil.faults.proxy import FaultProxy
    from plant_emulator.faults import EmulatorFaults

    @property_settings
    @given(text=consumer_texts() | fault_texts(), seed=st.integers(0, 2**32))
    def check(text: str, seed: int) -> None:
        try:
            spec = parse_fault(text)
        except FaultSpecError:
            return
        for build in (lambda s: EmulatorFaults([s], joints=2), lambda s: FaultProxy([s], seed=seed)):
            fresh = FaultSpec(spec.kind, dict(spec.params), spec.source)  # each consumer reads its own copy
            try:
                build(fresh)
            except FaultSpecError as error:
                assert "\n" not in str(error) and spec.source in str(error)

    check()


# -- scenario files ---------------------------------------------------------------------------------

_TOML_VALUES = st.recursive(
    st.one_of(
        st.booleans(),
        st.integers(),
        st.integers(-(10**400), 10**400),
        st.floats(allow_nan=True),
        st.text(alphabet=st.characters(exclude_categories=["Cs"]), max_size=10),
        st.datetimes(),
        st.dates(),
    ),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=6), inner, max_size=3),
    max_leaves=6,
)


@st.composite
def fault_tables(draw: st.DrawFn) -> dict[str, Any]:
    table: dict[str, Any] = {}
    if draw(st.integers(0, 4)):
        table["kind"] = draw(KINDS | st.text(max_size=8) | _TOML_VALUES)
    for key in draw(st.lists(KEYS | st.text(max_size=6), max_size=4)):
        table[key] = draw(_TOML_VALUES | st.sampled_from([1, 0.5, "to-controller", True]))
    return table


def _scenario_texts() -> list[str]:
    """The scenario files in ``configs/faults/`` (if any) as seeds to break."""
    return [path.read_text() for path in sorted((CONFIG_DIR / "faults").glob("*.toml"))]


@st.composite
def scenario_files(draw: st.DrawFn) -> bytes:
    """What a scenario file might hold: generated ``[[fault]]`` documents, real scenarios cut
    short or with bytes spliced in, and arbitrary bytes."""
    choice = draw(st.integers(0, 5))
    seeds = _scenario_texts() or ['[[fault]]\nkind = "drop"\np = 0.1\n']
    if choice == 0:
        return draw(st.binary(max_size=200))
    if choice == 1:
        text = draw(st.sampled_from(seeds)).encode()
        cut = draw(st.integers(0, len(text)))
        return text[:cut] + draw(st.binary(max_size=8)) + text[cut + draw(st.integers(0, 3)) :]
    document: dict[str, Any] = {}
    if draw(st.booleans()):
        document["description"] = draw(st.text(max_size=20) | _TOML_VALUES)
    if draw(st.integers(0, 5)):
        document["fault"] = draw(st.lists(fault_tables(), max_size=4) | _TOML_VALUES)
    for key in draw(st.lists(st.text(max_size=6), max_size=2)):
        document[key] = draw(_TOML_VALUES)
    try:
        return tomli_w.dumps(document).encode()
    except (TypeError, ValueError):  # e.g. a list mixing tables and values: not writable as TOML
        return b'[[fault]]\nkind = "drop"\n'


def test_any_scenario_file_gives_specs_or_a_config_error(property_settings, tmp_path):
    @property_settings
    @given(contents=scenario_files())
    def check(contents: bytes) -> None:
        path = tmp_path / f"scenario-{next(_files)}.toml"
        path.write_bytes(contents)
        try:
            specs = load_fault_file(path)
        except ConfigError as error:
            assert str(path) in str(error) and "\n" not in str(error)
            return
        finally:
            path.unlink()
        for index, spec in enumerate(specs):
            assert _KIND.fullmatch(spec.kind) and spec.source == f"{path}: fault[{index}]"
            assert all(isinstance(value, (bool, int, float, str)) for value in spec.params.values())
            read_every_value(spec)

    check()
