"""Count the arithmetic operations of one evaluation of a law: a platform-independent view of
"computational load" (paper 000's claim was measured on a 200 MHz PowerPC; SEED_NOTES 000-11).

The law is run once on :class:`CountingFloat` inputs. Every arithmetic operator on them is
counted by kind and returns a CountingFloat again, so the count follows the data through the
whole law; the ``math`` functions the law's modules call are swapped, for the duration of the
count, for counting versions. Constants folded at load time (gains, model coefficients) are
plain floats and cost nothing, as on a real controller.
"""

from __future__ import annotations

import math
import sys
from collections import Counter
from contextlib import contextmanager
from types import SimpleNamespace
from typing import Any, Callable, Iterator

_COUNTS: Counter[str] = Counter()

#: operator → kind it is counted as
_KINDS = {
    "add": "add/sub",
    "sub": "add/sub",
    "radd": "add/sub",
    "rsub": "add/sub",
    "neg": "add/sub",
    "mul": "mul",
    "rmul": "mul",
    "pow": "pow",
    "rpow": "pow",
    "truediv": "div",
    "rtruediv": "div",
    "lt": "compare",
    "le": "compare",
    "gt": "compare",
    "ge": "compare",
    "abs": "compare",
}


class CountingFloat(float):
    """A float whose arithmetic is counted (see the module docstring)."""


def _make_operator(name: str) -> Callable[..., Any]:
    base = getattr(float, f"__{name}__")
    kind = _KINDS[name]

    def operator(self: float, *other: Any) -> Any:
        _COUNTS[kind] += 1
        result = base(self, *other)
        return CountingFloat(result) if isinstance(result, float) else result

    return operator


for _name in _KINDS:
    setattr(CountingFloat, f"__{_name}__", _make_operator(_name))

_TRANSCENDENTAL = ("sin", "cos", "tan", "atan2", "hypot", "sqrt", "exp", "tanh", "acos", "asin", "atan", "log")


def _counting_math() -> SimpleNamespace:
    shim = SimpleNamespace(**{name: getattr(math, name) for name in dir(math) if not name.startswith("_")})

    def wrap(name: str) -> Callable[..., float]:
        function = getattr(math, name)

        def counted(*args: float) -> float:
            _COUNTS[name] += 1
            return CountingFloat(function(*args))

        return counted

    for name in _TRANSCENDENTAL:
        setattr(shim, name, wrap(name))
    return shim


@contextmanager
def counting_math(
    extra_globals: list[dict[str, Any]] | None = None, module_prefixes: tuple[str, ...] = ("hil.", "plant_emulator.")
) -> Iterator[None]:
    """Swap ``math`` for a counting shim in every loaded module of the project and in
    ``extra_globals`` (the globals of generated code that refers to ``math``)."""
    shim = _counting_math()
    namespaces = [
        module.__dict__
        for name, module in list(sys.modules.items())
        if module is not None and name.startswith(module_prefixes)
    ]
    # This module is left alone: it needs the real math to restore the others.
    swapped = [ns for ns in namespaces + list(extra_globals or []) if ns.get("math") is math and ns is not globals()]
    for namespace in swapped:
        namespace["math"] = shim
    try:
        yield
    finally:
        for namespace in swapped:
            namespace["math"] = math


def count_operations(call: Callable[[], Any], extra_globals: list[dict[str, Any]] | None = None) -> dict[str, int]:
    """Count the operations of ``call()``, whose float inputs should be CountingFloats.

    Returns
    -------
    Counts by kind (``add/sub``, ``mul``, ``div``, ``compare``, one key per math function)
    and their ``total``.
    """
    _COUNTS.clear()
    with counting_math(extra_globals):
        call()
    counts = dict(sorted(_COUNTS.items()))
    counts["total"] = sum(_COUNTS.values())
    return counts


def counting(values: tuple[float, float]) -> tuple[float, float]:
    """Wrap a pair of floats as CountingFloats."""
    return (CountingFloat(values[0]), CountingFloat(values[1]))
