"""One textual form of an injected fault, shared by ``hil emulate --fault`` and the bus proxy.

On the command line a fault is ``KIND`` or ``KIND:key=value,key=value`` (``--fault
encoder-freeze:joint=1,at_s=2.0,duration_s=0.5``); in a scenario file it is one ``[[fault]]``
table with a ``kind`` key and the same keys (``configs/faults/*.toml``). Values are integers
(decimal or ``0x`` hex), floats, ``true``/``false`` or plain words. Which kinds and keys are
valid is up to the consumer (:mod:`plant_emulator.faults`, :mod:`hil.faults.proxy`): it reads
them through :meth:`FaultSpec.number` and friends and calls :meth:`FaultSpec.finish`, so every
error names the fault as written and the key.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

from hil_common.config import ConfigError, load_toml, one_line

_KIND = re.compile(r"[a-z][a-z0-9-]*")
_KEY = re.compile(r"[a-z][a-z0-9_]*")


class FaultSpecError(ValueError):
    """A fault that cannot be injected as written; the message names it and the key."""


@dataclass
class FaultSpec:
    """One fault: its kind and parameters, and where it was written (for error messages).

    Attributes
    ----------
    kind
        E.g. ``encoder-freeze``, ``drop``.
    params
        Key → value (int, float, bool or str).
    source
        ``--fault 'drop:p=0.1'`` or ``configs/faults/x.toml: fault[2]``.
    """

    kind: str
    params: dict[str, Any]
    source: str
    _read: set[str] = field(default_factory=set, repr=False, compare=False)

    def _error(self, key: str, message: str) -> FaultSpecError:
        return FaultSpecError(one_line(f"{self.source}: {key}: {message}" if key else f"{self.source}: {message}"))

    def number(
        self, key: str, default: float | None = None, minimum: float | None = None, maximum: float | None = None
    ) -> float:
        """The float value of ``key`` (``default`` when absent; required when that is None),
        checked against ``minimum`` and ``maximum`` (inclusive)."""
        self._read.add(key)
        value = self.params.get(key, default)
        if value is None:
            raise self._error(key, "required")
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self._error(key, f"expected a number, got {value!r}")
        try:
            value = float(value)
        except OverflowError:  # an integer beyond the float range
            raise self._error(
                key, f"expected a finite number, got an integer of {int(value).bit_length()} bits"
            ) from None
        if value != value or value in (float("inf"), float("-inf")):
            raise self._error(key, f"expected a finite number, got {value}")
        if minimum is not None and value < minimum:
            raise self._error(key, f"must be at least {minimum:g}, got {value:g}")
        if maximum is not None and value > maximum:
            raise self._error(key, f"must be at most {maximum:g}, got {value:g}")
        return value

    def integer(
        self, key: str, default: int | None = None, minimum: int | None = None, maximum: int | None = None
    ) -> int:
        """The integer value of ``key``, as :meth:`number`."""
        self._read.add(key)
        value = self.params.get(key, default)
        if value is None:
            raise self._error(key, "required")
        if isinstance(value, bool) or not isinstance(value, int):
            raise self._error(key, f"expected an integer, got {value!r}")
        if minimum is not None and value < minimum:
            raise self._error(key, f"must be at least {minimum}, got {value}")
        if maximum is not None and value > maximum:
            raise self._error(key, f"must be at most {maximum}, got {value}")
        return value

    def choice(self, key: str, choices: Iterable[str], default: str | None = None) -> str:
        """The word value of ``key``, one of ``choices``."""
        self._read.add(key)
        choices = tuple(choices)
        value = self.params.get(key, default)
        if value is None:
            raise self._error(key, f"required, one of {', '.join(choices)}")
        if not isinstance(value, str) or value not in choices:
            raise self._error(key, f"expected one of {', '.join(choices)}, got {value!r}")
        return value

    def finish(self) -> None:
        """Refuse keys nobody read (a typo must not silently inject a different fault)."""
        unknown = sorted(set(self.params) - self._read)
        if unknown:
            raise self._error(
                unknown[0],
                f"unknown key for fault {self.kind}"
                + (f" (known: {', '.join(sorted(self._read))})" if self._read else ""),
            )

    def unknown_kind(self, kinds: Iterable[str]) -> FaultSpecError:
        """The error for a kind this consumer does not inject."""
        return self._error("", f"unknown fault kind {self.kind!r}; known: {', '.join(sorted(kinds))}")


def _value(text: str) -> Any:
    lowered = text.lower()
    if lowered in ("true", "false"):
        return lowered == "true"
    try:
        return int(text, 0)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        return text


def parse_fault(text: str) -> FaultSpec:
    """Parse ``KIND`` or ``KIND:key=value,…`` (one ``--fault`` argument).

    Raises
    ------
    FaultSpecError
        For an empty kind, a bad key or a ``key`` without ``=value``; the message quotes ``text``.
    """
    source = f"--fault {text!r}"
    kind, _, rest = text.strip().partition(":")
    if not _KIND.fullmatch(kind):
        raise FaultSpecError(f"{source}: expected KIND or KIND:key=value,… with a kind such as drop or encoder-freeze")
    params: dict[str, Any] = {}
    for item in filter(None, (part.strip() for part in rest.split(","))):
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or not _KEY.fullmatch(key) or not value.strip():
            raise FaultSpecError(f"{source}: {item!r} is not key=value")
        if key in params:
            raise FaultSpecError(f"{source}: {key}: given twice")
        params[key] = _value(value.strip())
    return FaultSpec(kind, params, source)


def load_fault_file(path: str | Path) -> list[FaultSpec]:
    """The ``[[fault]]`` tables of a scenario file, in order.

    Raises
    ------
    ConfigError
        When the file is missing, not TOML, or a table has no ``kind`` (names file and key).
    """
    table = load_toml(path)
    faults = table.data.get("fault", [])
    if not isinstance(faults, list) or not all(isinstance(item, dict) for item in faults):
        raise ConfigError(path, "fault", "expected [[fault]] tables")
    extra = sorted(set(table.data) - {"fault", "description"})
    if extra:
        raise ConfigError(path, extra[0], "unknown key (a scenario file has [[fault]] tables and a description)")
    specs = []
    for index, item in enumerate(faults):
        kind = item.get("kind")
        if not isinstance(kind, str) or not _KIND.fullmatch(kind):
            raise ConfigError(path, f"fault[{index}].kind", f"expected a fault kind such as drop, got {kind!r}")
        params = {key: value for key, value in item.items() if key != "kind"}
        for key, value in params.items():
            if not isinstance(value, (bool, int, float, str)):
                raise ConfigError(path, f"fault[{index}].{key}", f"expected a number, boolean or word, got {value!r}")
        specs.append(FaultSpec(kind, params, f"{path}: fault[{index}]"))
    return specs
