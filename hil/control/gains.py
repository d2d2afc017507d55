"""The tunable gains of each law: read them, and make a controller with new ones, checked.

Only scalar and per-joint gains are tunable at run time (``hil cmd set-gains``); the fuzzy
maps and the sectorial controller's tables stay as their files define them.
"""

from __future__ import annotations

import math
from dataclasses import fields, replace
from typing import Any

from hil.control import joint, operational
from hil.control.base import Controller

#: params class → gain name → (values per gain: 1 or 2, may be zero)
TUNABLE: dict[type, dict[str, tuple[int, bool]]] = {
    operational.PdParams: {"kp_n_per_m": (1, False), "kd_ns_per_m": (1, True)},
    operational.SlotineLiParams: {"kp_per_s": (1, False), "kd_ns_per_m": (1, False)},
    joint.PdFeedforwardParams: {"kp_nm_per_rad": (2, False), "kv_nms_per_rad": (2, False)},
}


class GainError(ValueError):
    """A gain update that cannot be applied; says which gain and why."""


def tunable_gains(controller: Controller) -> dict[str, tuple[int, bool]]:
    """The gains of ``controller`` that can be changed, with their arity and whether zero is allowed."""
    return TUNABLE.get(type(controller.params), {})


def gains_of(controller: Controller) -> dict[str, Any]:
    """The current value of every tunable gain (a number, or a list of two per-joint values)."""
    out: dict[str, Any] = {}
    for name, (arity, _) in tunable_gains(controller).items():
        value = getattr(controller.params, name)
        out[name] = [float(v) for v in value] if arity == 2 else float(value)
    return out


def with_gains(controller: Controller, updates: Any) -> Controller:
    """``controller`` with some gains replaced.

    Parameters
    ----------
    controller
        The controller to change.
    updates
        Gain name → a number (scalar gains) or two numbers (per-joint gains), in the units of
        the gain's name.

    Raises
    ------
    GainError
        For an unknown gain, a wrong type or arity, NaN, ±inf, a negative value or zero where
        the law needs a positive gain.
    """
    tunable = tunable_gains(controller)
    if not tunable:
        raise GainError(f"controller {controller.name} has no tunable gains (its tables are in its file)")
    if not isinstance(updates, dict) or not updates:
        raise GainError(
            f"set-gains needs an object of gains, e.g. {{{next(iter(tunable))!r}: 10}}; "
            f"{controller.name} has {', '.join(tunable)}"
        )
    changes: dict[str, Any] = {}
    for name, value in updates.items():
        if name not in tunable:
            raise GainError(f"controller {controller.name} has no gain {name!r}; its gains are {', '.join(tunable)}")
        arity, zero_ok = tunable[name]
        values = value if isinstance(value, (list, tuple)) else [value]
        if len(values) != arity:
            raise GainError(
                f"gain {name} takes {'one number' if arity == 1 else 'two numbers (one per joint)'}, got {value!r}"
            )
        checked = []
        for v in values:
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise GainError(f"gain {name} must be a number, got {v!r}")
            try:
                number = float(v)
            except OverflowError:  # a JSON integer beyond the float range
                raise GainError(f"gain {name} must be finite, got an integer of {int(v).bit_length()} bits") from None
            if not math.isfinite(number):
                raise GainError(f"gain {name} must be finite, got {v!r}")
            if number < 0 or (number == 0 and not zero_ok):
                raise GainError(f"gain {name} must be {'non-negative' if zero_ok else 'positive'}, got {v!r}")
            checked.append(number)
        changes[name] = tuple(checked) if arity == 2 else checked[0]
    assert all(name in {f.name for f in fields(controller.params)} for name in changes)
    return replace(controller, params=replace(controller.params, **changes))
