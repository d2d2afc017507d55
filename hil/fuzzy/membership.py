"""Membership functions with MATLAB's Fuzzy Logic Toolbox definitions.

Three kinds are supported, each as a fast scalar function (pure Python, float in, float out) and
as a vectorised numpy function (same values, any array shape):

``trimf``, params ``[a, b, c]`` with ``a <= b <= c``
    0 for ``x <= a`` or ``x >= c``, rising linearly on ``(a, b)``, falling on ``(b, c)``, 1 at
    ``x == b``. A degenerate side (``a == b`` or ``b == c``) is a vertical edge: the value is 1 at
    ``x == b`` and 0 beyond the edge, exactly as MATLAB's ``trimf`` computes it.
``trapmf``, params ``[a, b, c, d]`` with ``a <= b <= c <= d``
    ``min(y1, y2)`` where ``y1`` rises from 0 at ``a`` to 1 at ``b`` and ``y2`` falls from 1 at
    ``c`` to 0 at ``d`` (MATLAB's ``trapmf``). ``a = b = -inf`` or ``c = d = +inf`` give open
    shoulders (1 all the way to that side); no other parameter may be infinite.
``gbellmf``, params ``[a, b, c]`` with ``|a| >= 1e-150`` and ``b > 0``
    ``1 / (1 + |(x - c) / a| ** (2 b))``: ``a`` the half-width, ``b`` the slope, ``c`` the centre
    (MATLAB's ``gbellmf``; SEED_NOTES 000-8). MATLAB only needs ``a != 0``; the bound keeps
    ``1 / a²``, which the compiled evaluators embed, a finite float.

All parameters must be finite (except trapmf's open shoulders), and so must the differences
between them, which the evaluators divide by.

The kinds are data: :data:`KINDS` maps a name to its parameter count, scalar and vectorised
functions and validator, so callers never branch on the kind.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "GBELLMF_MIN_HALF_WIDTH",
    "KINDS",
    "MFKind",
    "MembershipParamError",
    "gbellmf",
    "gbellmf_array",
    "trapmf",
    "trapmf_array",
    "trimf",
    "trimf_array",
    "validate_params",
]


class MembershipParamError(ValueError):
    """Membership-function parameters of the wrong count or out of order."""


# -- scalar ----------------------------------------------------------------------------------


def trimf(x: float, params: Sequence[float]) -> float:
    """Triangular membership grade of one value (MATLAB ``trimf``).

    Parameters
    ----------
    x
        The input value (any unit; the same unit as ``params``).
    params
        ``(a, b, c)`` with ``a <= b <= c``: left foot, apex, right foot.

    Returns
    -------
    float
        The grade in [0, 1].
    """
    a, b, c = params
    if x == b:
        return 1.0
    if a < x < b:
        return (x - a) / (b - a)
    if b < x < c:
        return (c - x) / (c - b)
    return 0.0


def trapmf(x: float, params: Sequence[float]) -> float:
    """Trapezoidal membership grade of one value (MATLAB ``trapmf``).

    Parameters
    ----------
    x
        The input value.
    params
        ``(a, b, c, d)`` with ``a <= b <= c <= d``; ``a = b = -inf`` or ``c = d = inf`` make an
        open shoulder.

    Returns
    -------
    float
        The grade in [0, 1].
    """
    a, b, c, d = params
    if x < a or x > d:
        return 0.0
    rising = 1.0 if x >= b else (x - a) / (b - a)
    falling = 1.0 if x <= c else (d - x) / (d - c)
    return rising if rising < falling else falling


def gbellmf(x: float, params: Sequence[float]) -> float:
    """Generalised-bell membership grade of one value (MATLAB ``gbellmf``).

    Parameters
    ----------
    x
        The input value.
    params
        ``(a, b, c)``: half-width ``a != 0``, slope ``b > 0``, centre ``c``.

    Returns
    -------
    float
        ``1 / (1 + |(x - c) / a| ** (2 b))``, in (0, 1].
    """
    a, b, c = params
    grade: float = 1.0 / (1.0 + abs((x - c) / a) ** (2.0 * b))
    return grade


# -- vectorised ------------------------------------------------------------------------------


def trimf_array(x: ArrayLike, params: Sequence[float]) -> NDArray[np.float64]:
    """Vectorised :func:`trimf`.

    Parameters
    ----------
    x
        Input values, any shape.
    params
        ``(a, b, c)`` with ``a <= b <= c``.

    Returns
    -------
    numpy.ndarray
        Grades, same shape as ``x``.
    """
    a, b, c = (float(p) for p in params)
    x = np.asarray(x, dtype=float)
    y = np.zeros_like(x)
    if a != b:
        rising = (a < x) & (x < b)
        y[rising] = (x[rising] - a) / (b - a)
    if b != c:
        falling = (b < x) & (x < c)
        y[falling] = (c - x[falling]) / (c - b)
    y[x == b] = 1.0
    return y


def trapmf_array(x: ArrayLike, params: Sequence[float]) -> NDArray[np.float64]:
    """Vectorised :func:`trapmf`.

    Parameters
    ----------
    x
        Input values, any shape.
    params
        ``(a, b, c, d)`` with ``a <= b <= c <= d``.

    Returns
    -------
    numpy.ndarray
        Grades, same shape as ``x``.
    """
    a, b, c, d = (float(p) for p in params)
    x = np.asarray(x, dtype=float)
    rising = np.ones_like(x)
    falling = np.ones_like(x)
    on_rise = (a <= x) & (x < b)
    rising[on_rise] = (x[on_rise] - a) / (b - a)
    rising[x < a] = 0.0
    on_fall = (c < x) & (x <= d)
    falling[on_fall] = (d - x[on_fall]) / (d - c)
    falling[x > d] = 0.0
    grade: NDArray[np.float64] = np.minimum(rising, falling)
    return grade


def gbellmf_array(x: ArrayLike, params: Sequence[float]) -> NDArray[np.float64]:
    """Vectorised :func:`gbellmf`.

    Parameters
    ----------
    x
        Input values, any shape.
    params
        ``(a, b, c)``: half-width ``a != 0``, slope ``b > 0``, centre ``c``.

    Returns
    -------
    numpy.ndarray
        Grades, same shape as ``x``.
    """
    a, b, c = (float(p) for p in params)
    x = np.asarray(x, dtype=float)
    with np.errstate(over="ignore"):
        return 1.0 / (1.0 + np.abs((x - c) / a) ** (2.0 * b))


# -- validation and the kind table -----------------------------------------------------------


#: Smallest gbellmf half-width |a|: below about 7.5e-155, 1 / a² overflows to inf.
GBELLMF_MIN_HALF_WIDTH = 1e-150


def _check_ordered(params: Sequence[float], names: str) -> None:
    if any(math.isnan(p) for p in params):
        raise MembershipParamError(f"parameters {list(params)} contain NaN")
    for left, right, name_l, name_r in zip(params, params[1:], names, names[1:]):
        if not left <= right:
            order = " <= ".join(names)
            raise MembershipParamError(
                f"parameters {list(params)} out of order: need {order}, but {name_l} = {left!r} > {name_r} = {right!r}"
            )
        if math.isfinite(left) and math.isfinite(right) and not math.isfinite(right - left):
            raise MembershipParamError(
                f"parameters {list(params)}: {name_r} - {name_l} overflows (the side is wider than the largest float)"
            )


def _validate_trimf(params: Sequence[float]) -> None:
    if not all(math.isfinite(p) for p in params):
        raise MembershipParamError(f"trimf parameters must be finite, got {list(params)}")
    _check_ordered(params, "abc")


def _validate_trapmf(params: Sequence[float]) -> None:
    _check_ordered(params, "abcd")
    a, b, c, d = params
    # Infinite ends are only meaningful as open shoulders (a = b = -inf, c = d = +inf).
    left_ok = math.isfinite(a) and math.isfinite(b) or (a == b == -math.inf)
    right_ok = math.isfinite(c) and math.isfinite(d) or (c == d == math.inf)
    inner_ok = math.isfinite(b) or math.isfinite(c)
    if not (left_ok and right_ok and inner_ok):
        raise MembershipParamError(
            f"trapmf parameters {list(params)}: only a = b = -inf or c = d = inf may be infinite"
        )


def _validate_gbellmf(params: Sequence[float]) -> None:
    a, b, c = params
    if not all(math.isfinite(p) for p in params):
        raise MembershipParamError(f"gbellmf parameters must be finite, got {list(params)}")
    if a == 0.0:
        raise MembershipParamError(f"gbellmf parameters {list(params)}: half-width a must not be 0")
    if abs(a) < GBELLMF_MIN_HALF_WIDTH:
        raise MembershipParamError(
            f"gbellmf parameters {list(params)}: half-width |a| = {abs(a)!r} is below {GBELLMF_MIN_HALF_WIDTH!r} "
            "(1/a² would overflow)"
        )
    if not b > 0.0:
        raise MembershipParamError(f"gbellmf parameters {list(params)}: slope b must be positive, got {b!r}")


@dataclass(frozen=True)
class MFKind:
    """What the engine needs to know about one membership-function kind.

    Attributes
    ----------
    name
        MATLAB's name (``"trimf"``, ...).
    n_params
        Number of parameters.
    scalar
        ``scalar(x, params) -> float``.
    array
        ``array(x, params) -> ndarray`` (same shape as ``x``).
    validate
        ``validate(params)`` raising :class:`MembershipParamError`.
    """

    name: str
    n_params: int
    scalar: Callable[[float, Sequence[float]], float]
    array: Callable[[ArrayLike, Sequence[float]], NDArray[np.float64]]
    validate: Callable[[Sequence[float]], None]


KINDS: dict[str, MFKind] = {
    "trimf": MFKind("trimf", 3, trimf, trimf_array, _validate_trimf),
    "trapmf": MFKind("trapmf", 4, trapmf, trapmf_array, _validate_trapmf),
    "gbellmf": MFKind("gbellmf", 3, gbellmf, gbellmf_array, _validate_gbellmf),
}


def validate_params(kind: str, params: Sequence[float]) -> None:
    """Check that ``params`` are valid for a membership function of ``kind``.

    Parameters
    ----------
    kind
        ``"trimf"``, ``"trapmf"`` or ``"gbellmf"``.
    params
        The parameters, in MATLAB's order.

    Raises
    ------
    MembershipParamError
        Unknown kind, wrong parameter count, NaN, non-finite parameters (but trapmf's open
        shoulders) or differences, or parameters out of order (trimf needs ``a <= b <= c``,
        trapmf ``a <= b <= c <= d``, gbellmf ``|a| >= 1e-150`` and ``b > 0``).
    """
    if kind not in KINDS:
        raise MembershipParamError(f"unknown membership function type {kind!r}; expected one of {', '.join(KINDS)}")
    spec = KINDS[kind]
    if len(params) != spec.n_params:
        raise MembershipParamError(f"{kind} needs {spec.n_params} parameters, got {len(params)}")
    spec.validate([float(p) for p in params])
