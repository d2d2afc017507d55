"""The search space of ``hil tune``: which numbers of a controller file vary, and between what bounds.

A space file (``configs/tune/*.toml``) holds::

    description = "..."                      # optional
    objectives = ["rms_error"]               # optional; --objective overrides
    [parameters]
    "gains.kp_nm_per_rad[0]" = [10.0, 300.0]          # [min, max], in the key's own unit
    "sfc.joint1.error_support_deg[1]" = [1.0, 40.0]

Each key is a dotted path into the controller file's document, optionally ending in an array
element ``[i]``; it must name a number that is in the controller file (a space cannot invent
keys: the law's reader would refuse them anyway, later and less clearly).
"""

from __future__ import annotations

import copy
import math
import re
from dataclasses import dataclass
from typing import Any

from hil_common.config import ConfigError, Table

#: ``a.b.c`` or ``a.b.c[3]``: table names and a key, optionally an element of its array.
_KEY = re.compile(r"^(?P<path>[A-Za-z0-9_-]+(?:\.[A-Za-z0-9_-]+)*)(?:\[(?P<index>\d+)\])?$")


@dataclass(frozen=True)
class Parameter:
    """One tuned number.

    Attributes
    ----------
    key
        Dotted key as written in the space file, e.g. ``gains.kp_nm_per_rad[0]``.
    path
        The key split into its table names and key.
    index
        Array element, or None for a scalar key.
    low, high
        Bounds, in the unit of the key (the unit is in its name: ``_deg``, ``_nm``, ...).
    """

    key: str
    path: tuple[str, ...]
    index: int | None
    low: float
    high: float


@dataclass(frozen=True)
class SearchSpace:
    """The parameters of one space file, in file order.

    Attributes
    ----------
    parameters
        What varies.
    objectives
        The file's default objectives (may be empty: then the command's default).
    description
        Free text.
    source
        The space file's path, for messages.
    """

    parameters: tuple[Parameter, ...]
    objectives: tuple[str, ...]
    description: str
    source: str

    @property
    def keys(self) -> list[str]:
        """The dotted keys, in order."""
        return [p.key for p in self.parameters]

    @property
    def lower(self) -> list[float]:
        """Lower bounds, in order."""
        return [p.low for p in self.parameters]

    @property
    def upper(self) -> list[float]:
        """Upper bounds, in order."""
        return [p.high for p in self.parameters]


def read_space(top: Table, controller_document: dict[str, Any], controller_source: str) -> SearchSpace:
    """Read and check a space file against the controller file it tunes.

    Parameters
    ----------
    top
        The space file's top-level table (``load_toml(path)``).
    controller_document
        The controller file's parsed document.
    controller_source
        Its path, named in the message for a key it does not have.

    Raises
    ------
    ConfigError
        A key that is not a dotted key, not in the controller file or not a number there;
        bounds that are not two finite numbers or have min > max; no parameters.
    """
    description = top.string("description", "")
    objectives = top.strings("objectives", ())
    table = top.table("parameters")
    if not table.keys():
        raise ConfigError(top.path, "parameters", "no parameters to tune")
    parameters = []
    for key in table.keys():
        low, high = table.numbers(key, 2)
        if low > high:
            raise table.error(key, f"bounds [min, max] with min {low:g} > max {high:g}")
        path, index = _parse_key(table, key)
        current = lookup(controller_document, path, index)
        if not _is_number(current):
            where = f"{'.'.join(path)}" + (f"[{index}]" if index is not None else "")
            problem = "is not in" if current is _ABSENT else f"is not a number ({current!r}) in"
            raise table.error(key, f"{where} {problem} the controller file {controller_source}")
        parameters.append(Parameter(key, path, index, low, high))
    top.finish()
    return SearchSpace(tuple(parameters), objectives, description, str(top.path))


def _parse_key(table: Table, key: str) -> tuple[tuple[str, ...], int | None]:
    match = _KEY.match(key)
    if match is None:
        raise table.error(key, "expected a dotted key of the controller file, e.g. gains.kp_nm_per_rad[0]")
    index = match.group("index")
    return tuple(match.group("path").split(".")), None if index is None else int(index)


class _Absent:
    def __repr__(self) -> str:
        return "<absent>"


_ABSENT: Any = _Absent()


def lookup(document: dict[str, Any], path: tuple[str, ...], index: int | None) -> Any:
    """The value at ``path`` (and element ``index``) of ``document``, or an absent marker."""
    node: Any = document
    for name in path:
        if not isinstance(node, dict) or name not in node:
            return _ABSENT
        node = node[name]
    if index is None:
        return node
    if not isinstance(node, list) or index >= len(node):
        return _ABSENT
    return node[index]


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def base_values(space: SearchSpace, document: dict[str, Any]) -> list[float]:
    """The controller file's own values of the space's parameters, in order."""
    return [float(lookup(document, p.path, p.index)) for p in space.parameters]


def apply(space: SearchSpace, document: dict[str, Any], values: list[float]) -> dict[str, Any]:
    """A copy of ``document`` with the space's parameters set to ``values`` (one per parameter).

    The document's own copy is untouched; an array keeps its other elements.
    """
    candidate = copy.deepcopy(document)
    for parameter, value in zip(space.parameters, values, strict=True):
        node = candidate
        for name in parameter.path[:-1]:
            node = node[name]
        if parameter.index is None:
            node[parameter.path[-1]] = float(value)
        else:
            node[parameter.path[-1]][parameter.index] = float(value)
    return candidate
