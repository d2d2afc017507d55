"""The state sample's layout: zenoh.ext compatible, the table of docs/zenoh.md, strict decoding (its
properties over arbitrary payloads are in test_state_properties.py)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
import zenoh
from zenoh.ext import Int64, UInt8, UInt32, UInt64, z_deserialize, z_serialize

from hil.telemetry import state

PAGE = Path(__file__).resolve().parents[2] / "docs" / "zenoh.md"

SAMPLE = dict(
    run=3,
    cycle=2**40 + 5,
    phase=1,
    t_s=12.345,
    stamp_ns=-7,
    lateness_ns=123_456,
    compute_ns=17_000,
    latency_ns=61_000,
    q=(0.1, -0.2),
    dq=(1.5, -2.5),
    q_d=(math.nan, math.nan),
    x=(0.5, 0.25),
    x_d=(0.51, 0.26),
    error=(0.01, 0.01),
    tau=(100.0, -50.0),
    current=(5.0, -2.5),
    saturated=(True, False),
)

ZENOH_TYPE = tuple[
    UInt32,
    UInt64,
    UInt8,
    float,
    Int64,
    Int64,
    UInt32,
    UInt32,
    list[float],
    list[float],
    list[float],
    list[float],
    list[float],
    list[float],
    list[float],
    list[float],
    list[bool],
]


def encoded() -> bytes:
    return state.encode(**SAMPLE)  # type: ignore[arg-type]


def test_size_and_round_trip():
    payload = encoded()
    assert len(payload) == state.SIZE == 184
    sample = state.decode(payload)
    assert sample["cycle"] == 2**40 + 5 and sample["phase"] == 1 and sample["stamp_ns"] == -7
    assert sample["q_rad"] == (0.1, -0.2) and sample["saturated"] == (True, False)
    assert all(math.isnan(v) for v in sample["q_d_rad"])


def test_zenoh_ext_deserializes_the_payload_and_serializes_the_same_bytes():
    payload = encoded()
    values = z_deserialize(ZENOH_TYPE, zenoh.ZBytes(payload))
    assert values[1] == 2**40 + 5 and values[8] == [0.1, -0.2] and values[16] == [True, False]
    s = SAMPLE
    again = z_serialize(
        (
            UInt32(s["run"]),
            UInt64(s["cycle"]),
            UInt8(s["phase"]),
            s["t_s"],
            Int64(s["stamp_ns"]),
            Int64(s["lateness_ns"]),
            UInt32(s["compute_ns"]),
            UInt32(s["latency_ns"]),
            *[list(s[k]) for k in ("q", "dq", "q_d", "x", "x_d", "error", "tau", "current")],
            list(s["saturated"]),
        )
    )
    assert again.to_bytes() == payload


def test_the_zenoh_page_gives_the_layout_table_of_the_code():
    assert state.layout_table() in PAGE.read_text(encoding="utf-8")


def test_json_form_round_trips_with_nan_as_null():
    sample = state.decode(encoded())
    text = state.encode_json(sample)
    data = json.loads(text)
    assert data["q_d_rad"] == [None, None] and data["saturated"] == [True, False]
    back = state.decode_payload(text, state.JSON_ENCODING)
    assert back["x_m"] == (0.5, 0.25) and math.isnan(back["q_d_rad"][0])
    assert state.decode_payload(encoded(), state.BINARY_ENCODING)["cycle"] == sample["cycle"]


@pytest.mark.parametrize(
    "payload, words",
    [
        (b"", "0 bytes"),
        (bytes(183), "183 bytes"),
        (bytes(185), "185 bytes"),
        (bytes(state.SIZE), "sequence length 0"),
    ],
)
def test_bad_binary_payloads_are_refused_with_the_reason(payload, words):
    with pytest.raises(state.StateDecodeError, match=words):
        state.decode(payload)


@pytest.mark.parametrize(
    "change, words",
    [
        ({"cycle": "7"}, "cycle: expected an integer"),
        ({"q_rad": [1.0]}, "q_rad: expected a list of 2"),
        ({"saturated": [1, 0]}, "saturated: expected true/false"),
        ({"t_s": "x"}, "t_s: expected a number"),
    ],
)
def test_bad_json_samples_name_the_field(change, words):
    data = json.loads(state.encode_json(state.decode(encoded())))
    data.update(change)
    with pytest.raises(state.StateDecodeError, match=words):
        state.from_json_dict(data)
    with pytest.raises(state.StateDecodeError, match="no field 'run'"):
        state.from_json_dict({})
    with pytest.raises(state.StateDecodeError, match="not JSON"):
        state.decode_payload(b"{", state.JSON_ENCODING)


def test_json_schema_lists_every_field():
    schema = state.json_schema()
    assert schema["required"] == list(state.NAMES)
    assert schema["properties"]["q_rad"]["maxItems"] == 2
