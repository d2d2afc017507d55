"""The state sample: one per control cycle on ``hil/<rig>/state``, in a fixed binary layout.

The layout is declared once, in :data:`FIELDS`, and everything else is derived from it: the
``struct`` format, the decoder, the JSON form and the JSON schema the recorder registers. It
is the zenoh.ext serialization of the tuple of the fields, so a client in any language decodes
it from this table alone (docs/zenoh.md, "The public interface"):

- little endian; ``u8``/``u32``/``u64``/``i64`` are unsigned/signed integers of that width,
  ``f64`` an IEEE 754 double, ``bool`` one byte (0 or 1);
- a pair (``2×f64``, ``2×bool``) is zenoh.ext's sequence: one length byte (always 2, LEB128)
  followed by the two items;
- no header, no padding: :data:`SIZE` bytes in all. A payload of another length is refused.

Values that do not apply are NaN: ``q_d_rad`` for operational-space laws, ``x_d_m`` for
joint-space laws. ``error`` is the reference minus the position in the law's space: x_d − x
[m] for operational-space laws, q_d − q [rad] for joint-space laws.

A JSON form of the same sample (``--state-encoding json``) uses the field names as keys, pairs
as two-element lists and NaN as null.

The loop does not build this layout: once per cycle it hands over a :class:`CycleSample`, the
numbers it has at hand, and :func:`encode_cycle` derives the rest (x, the reference in the other
space, the error) in a sink, on the telemetry pump's thread (:mod:`hil.telemetry.pump`).

This module is pure: struct and json only, no Zenoh.
"""

from __future__ import annotations

import json
import math
import struct
from dataclasses import dataclass
from typing import Any, Callable, NamedTuple

#: Zenoh encoding strings of the two forms of a state sample.
BINARY_ENCODING = "application/octet-stream;hil.state.v1"
JSON_ENCODING = "application/json;hil.state.v1"

#: Phase of a cycle: following the trajectory, holding its last point after its end, or
#: approaching its first point before its time starts (a start from elsewhere; ``t_s`` < 0).
PHASE_TRAJECTORY = 0
PHASE_HOLD = 1
PHASE_APPROACH = 2
PHASES = {PHASE_TRAJECTORY: "trajectory", PHASE_HOLD: "hold", PHASE_APPROACH: "approach"}


@dataclass(frozen=True)
class Field:
    """One field of the state sample.

    Attributes
    ----------
    name
        Key in the JSON form and in the recording.
    kind
        ``u8``, ``u32``, ``u64``, ``i64``, ``f64``, ``2×f64`` or ``2×bool``.
    unit
        SI unit, or ``""``.
    description
        One line for docs/zenoh.md and the JSON schema.
    """

    name: str
    kind: str
    unit: str
    description: str


#: The state sample, in wire order.
FIELDS = (
    Field("run", "u32", "", "run number of this service, counted from 1 at each start"),
    Field("cycle", "u64", "", "cycle index k within the run, from 0; continues through the hold phase"),
    Field(
        "phase",
        "u8",
        "",
        "0: following the trajectory; 1: holding its last point after its end; "
        "2: approaching its first point before its time starts",
    ),
    Field("t_s", "f64", "s", "trajectory time (k − n)·T after n approach cycles (0 without): negative in the approach"),
    Field("stamp_ns", "i64", "ns", "CLOCK_MONOTONIC of the controller host when SYNC was sent"),
    Field("lateness_ns", "i64", "ns", "wake-up lateness of the cycle (0 in lockstep)"),
    Field("compute_ns", "u32", "ns", "estimate + reference + law + saturation time"),
    Field("latency_ns", "u32", "ns", "SYNC to the last CURRENT_CMD of the cycle"),
    Field("q_rad", "2×f64", "rad", "measured joint angles"),
    Field("dq_rad_s", "2×f64", "rad/s", "joint velocities as estimated (or reported by the drives)"),
    Field("q_d_rad", "2×f64", "rad", "desired joint angles (NaN for operational-space laws)"),
    Field("x_m", "2×f64", "m", "tool position from the measured angles (forward kinematics)"),
    Field("x_d_m", "2×f64", "m", "desired tool position (NaN for joint-space laws)"),
    Field("error", "2×f64", "m or rad", "reference − position in the law's space (x_d − x or q_d − q)"),
    Field("tau_nm", "2×f64", "N·m", "commanded joint torque after saturation"),
    Field("current_a", "2×f64", "A", "commanded drive current"),
    Field("saturated", "2×bool", "", "the law's demand on the joint exceeded its torque limit"),
)

_STRUCT_CODES = {"u8": "B", "u32": "I", "u64": "Q", "i64": "q", "f64": "d", "2×f64": "B2d", "2×bool": "B2?"}

#: The whole sample as one struct (the ``B`` before each pair is its length byte, 2).
STATE_STRUCT = struct.Struct("<" + "".join(_STRUCT_CODES[f.kind] for f in FIELDS))
#: Bytes per sample.
SIZE = STATE_STRUCT.size
#: Field names, in wire order.
NAMES = tuple(f.name for f in FIELDS)
#: The sequence length byte of every pair.
PAIR = 2


class CycleSample(NamedTuple):
    """One control cycle as the loop hands it over, before anything is derived from it.

    Built by the loop (:mod:`hil.loop.controller_loop`) and read by name by whatever encodes it
    (:func:`encode_cycle`). A NamedTuple so that it is still a tuple, nearly as cheap to build
    as the plain tuple it replaced; the loop builds it in field order, since a call by keyword
    costs more than the whole hand-off did (docs/zenoh.md, "Cost in the loop").

    Attributes
    ----------
    run, cycle, phase, t_s, stamp_ns, lateness_ns, compute_ns, latency_ns
        As the state sample's fields of those names (:data:`FIELDS`; ``phase`` one of
        :data:`PHASES`, times [s] and [ns]).
    q_rad
        Measured joint angles, shape (2,) [rad].
    dq_rad_s
        Joint velocities as estimated (or reported by the drives), shape (2,) [rad/s].
    reference
        The reference's position in the law's space, shape (2,): x_d [m] for an
        operational-space law, q_d [rad] for a joint-space law.
    position
        The measured position in the same space, shape (2,): x [m] or q [rad].
    tau_nm
        Commanded joint torque after saturation, shape (2,) [N·m].
    current_a
        Commanded drive current, shape (2,) [A].
    saturated
        Per joint, the law's demand exceeded its torque limit, shape (2,).
    operational
        The law works in operational space: ``reference`` and ``position`` are x, not q.
    """

    run: int
    cycle: int
    phase: int
    t_s: float
    stamp_ns: int
    lateness_ns: int
    compute_ns: int
    latency_ns: int
    q_rad: tuple[float, float]
    dq_rad_s: tuple[float, float]
    reference: tuple[float, float]
    position: tuple[float, float]
    tau_nm: tuple[float, float]
    current_a: tuple[float, float]
    saturated: tuple[bool, bool]
    operational: bool


class StateDecodeError(ValueError):
    """A payload that is not a state sample; says why."""


def encode(
    run: int,
    cycle: int,
    phase: int,
    t_s: float,
    stamp_ns: int,
    lateness_ns: int,
    compute_ns: int,
    latency_ns: int,
    q: tuple[float, float],
    dq: tuple[float, float],
    q_d: tuple[float, float],
    x: tuple[float, float],
    x_d: tuple[float, float],
    error: tuple[float, float],
    tau: tuple[float, float],
    current: tuple[float, float],
    saturated: tuple[bool, bool],
) -> bytes:
    """The binary sample (:data:`SIZE` bytes); arguments as in :data:`FIELDS`."""
    return STATE_STRUCT.pack(
        run,
        cycle,
        phase,
        t_s,
        stamp_ns,
        lateness_ns,
        min(compute_ns, 0xFFFFFFFF),
        min(latency_ns, 0xFFFFFFFF),
        PAIR,
        *q,
        PAIR,
        *dq,
        PAIR,
        *q_d,
        PAIR,
        *x,
        PAIR,
        *x_d,
        PAIR,
        *error,
        PAIR,
        *tau,
        PAIR,
        *current,
        PAIR,
        *saturated,
    )


def encode_cycle(
    sample: CycleSample, forward_kinematics: Callable[[tuple[float, float]], tuple[float, float]]
) -> bytes:
    """The binary state sample of one loop cycle (:data:`SIZE` bytes).

    Parameters
    ----------
    sample
        What the loop handed over.
    forward_kinematics
        q [rad] → x [m] of the arm: ``x_m`` of a joint-space law's sample (an operational-space
        law's ``position`` is x already).

    Returns
    -------
    bytes
        :func:`encode` of the sample: the reference in the law's space is ``x_d_m`` or
        ``q_d_rad`` and the other one NaN; ``error`` is reference − position.
    """
    reference, position = sample.reference, sample.position
    nan = (math.nan, math.nan)
    if sample.operational:
        x, x_d, q_d = position, reference, nan
    else:
        x, x_d, q_d = forward_kinematics(sample.q_rad), nan, reference
    return encode(
        sample.run,
        sample.cycle,
        sample.phase,
        sample.t_s,
        sample.stamp_ns,
        sample.lateness_ns,
        sample.compute_ns,
        sample.latency_ns,
        sample.q_rad,
        sample.dq_rad_s,
        q_d,
        x,
        x_d,
        (reference[0] - position[0], reference[1] - position[1]),
        sample.tau_nm,
        sample.current_a,
        sample.saturated,
    )


def decode(payload: bytes) -> dict[str, Any]:
    """A binary sample as a dict of its fields (pairs as tuples).

    Raises
    ------
    StateDecodeError
        When the payload has the wrong length or a pair's length byte is not 2.
    """
    if len(payload) != SIZE:
        raise StateDecodeError(f"state sample of {len(payload)} bytes, expected {SIZE}")
    values = STATE_STRUCT.unpack(payload)
    sample: dict[str, Any] = {}
    i = 0
    for f in FIELDS:
        if f.kind.startswith("2×"):
            if values[i] != PAIR:
                raise StateDecodeError(f"state field {f.name}: sequence length {values[i]}, expected {PAIR}")
            sample[f.name] = (values[i + 1], values[i + 2])
            i += 3
        else:
            sample[f.name] = values[i]
            i += 1
    return sample


def to_json_dict(sample: dict[str, Any]) -> dict[str, Any]:
    """The JSON form of a decoded sample: pairs as lists, NaN and ±inf as null."""
    out: dict[str, Any] = {}
    for f in FIELDS:
        value = sample[f.name]
        if f.kind == "2×f64":
            out[f.name] = [v if math.isfinite(v) else None for v in value]
        elif f.kind == "2×bool":
            out[f.name] = [bool(v) for v in value]
        elif f.kind == "f64":
            out[f.name] = value if math.isfinite(value) else None
        else:
            out[f.name] = value
    return out


def from_json_dict(data: Any) -> dict[str, Any]:
    """A sample from its JSON form (null back to NaN), checked field by field.

    Raises
    ------
    StateDecodeError
        Naming the missing or mistyped field.
    """
    if not isinstance(data, dict):
        raise StateDecodeError(f"state sample in JSON must be an object, got {type(data).__name__}")
    sample: dict[str, Any] = {}
    for f in FIELDS:
        if f.name not in data:
            raise StateDecodeError(f"state sample in JSON has no field {f.name!r}")
        value = data[f.name]
        if f.kind.startswith("2×"):
            if not isinstance(value, list) or len(value) != PAIR:
                raise StateDecodeError(f"state field {f.name}: expected a list of 2, got {value!r}")
            sample[f.name] = tuple(_scalar(f, v) for v in value)
        else:
            sample[f.name] = _scalar(f, value)
    return sample


def _scalar(f: Field, value: Any) -> Any:
    if f.kind.endswith("bool"):
        if not isinstance(value, bool):
            raise StateDecodeError(f"state field {f.name}: expected true/false, got {value!r}")
        return value
    if f.kind.endswith("f64"):
        if value is None:
            return math.nan
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise StateDecodeError(f"state field {f.name}: expected a number or null, got {value!r}")
        try:
            return float(value)
        except OverflowError:  # a JSON integer beyond the float range
            raise StateDecodeError(
                f"state field {f.name}: expected a number or null, got an integer of {int(value).bit_length()} bits"
            ) from None
    if isinstance(value, bool) or not isinstance(value, int):
        raise StateDecodeError(f"state field {f.name}: expected an integer, got {value!r}")
    return value


def decode_payload(payload: bytes, encoding: str) -> dict[str, Any]:
    """A sample in either form, chosen by the Zenoh encoding string (JSON when it says json).

    Raises
    ------
    StateDecodeError
        When the payload is not a sample in that form.
    """
    if "json" in encoding:
        try:
            data = json.loads(payload)
        except (ValueError, RecursionError) as error:  # also too many digits for int(), nesting too deep
            raise StateDecodeError(f"state sample is not JSON: {error}") from None
        return from_json_dict(data)
    return decode(payload)


def encode_json(sample: dict[str, Any]) -> bytes:
    """The JSON form of a decoded sample, as bytes."""
    return json.dumps(to_json_dict(sample), separators=(",", ":")).encode()


def json_schema() -> dict[str, Any]:
    """JSON schema of the JSON form (what the recorder registers for Foxglove)."""
    properties: dict[str, Any] = {}
    for f in FIELDS:
        scalar: dict[str, Any]
        if f.kind.endswith("bool"):
            scalar = {"type": "boolean"}
        elif f.kind.endswith("f64"):
            scalar = {"type": ["number", "null"]}
        else:
            scalar = {"type": "integer", "minimum": 0} if f.kind.startswith("u") else {"type": "integer"}
        description = f"{f.description}" + (f" [{f.unit}]" if f.unit else "")
        if f.kind.startswith("2×"):
            properties[f.name] = {
                "type": "array",
                "items": scalar,
                "minItems": 2,
                "maxItems": 2,
                "description": description,
            }
        else:
            properties[f.name] = {**scalar, "description": description}
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "hil.State",
        "type": "object",
        "properties": properties,
        "required": list(NAMES),
    }


def layout_table() -> str:
    """The layout as a Markdown table with byte offsets (docs/zenoh.md's copy is checked against it)."""
    lines = ["| offset | field | type | unit | meaning |", "|---|---|---|---|---|"]
    offset = 0
    sizes = {"u8": 1, "u32": 4, "u64": 8, "i64": 8, "f64": 8, "2×f64": 17, "2×bool": 3}
    for f in FIELDS:
        lines.append(f"| {offset} | `{f.name}` | {f.kind} | {f.unit or '—'} | {f.description} |")
        offset += sizes[f.kind]
    assert offset == SIZE
    return "\n".join(lines)
