"""Membership functions against scikit-fuzzy (the oracle) and MATLAB's edge-case semantics."""

from __future__ import annotations

import math

import numpy as np
import pytest
import skfuzzy

from hil.fuzzy.membership import (
    KINDS,
    MembershipParamError,
    gbellmf,
    gbellmf_array,
    trapmf,
    trapmf_array,
    trimf,
    trimf_array,
    validate_params,
)

RNG = np.random.default_rng(20240611)
N_SETS = 40  # random parameter sets per kind
N_POINTS = 300  # random points per set (plus the parameters themselves)


def _points(params: np.ndarray) -> np.ndarray:
    lo, hi = params.min() - 1.0, params.max() + 1.0
    return np.concatenate([RNG.uniform(lo, hi, N_POINTS), params])


def _sorted_params(n: int) -> np.ndarray:
    return np.sort(RNG.uniform(-3.0, 3.0, n))


@pytest.mark.parametrize("index", range(N_SETS))
def test_trimf_matches_skfuzzy(index: int) -> None:
    params = _sorted_params(3)
    x = _points(params)
    expected = skfuzzy.trimf(x, params)
    np.testing.assert_allclose(trimf_array(x, params), expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose([trimf(float(v), params) for v in x], expected, rtol=0, atol=1e-12)


@pytest.mark.parametrize("index", range(N_SETS))
def test_trapmf_matches_skfuzzy(index: int) -> None:
    params = _sorted_params(4)
    x = _points(params)
    expected = skfuzzy.trapmf(x, params)
    np.testing.assert_allclose(trapmf_array(x, params), expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose([trapmf(float(v), params) for v in x], expected, rtol=0, atol=1e-12)


@pytest.mark.parametrize("index", range(N_SETS))
def test_gbellmf_matches_skfuzzy(index: int) -> None:
    a = RNG.uniform(0.01, 2.0) * RNG.choice([-1.0, 1.0])
    b = RNG.uniform(0.2, 4.0)
    c = RNG.uniform(-2.0, 2.0)
    params = np.array([a, b, c])
    x = np.concatenate([RNG.uniform(c - 5.0, c + 5.0, N_POINTS), [c, c + a, c - a]])
    expected = skfuzzy.gbellmf(x, a, b, c)
    np.testing.assert_allclose(gbellmf_array(x, params), expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose([gbellmf(float(v), params) for v in x], expected, rtol=0, atol=1e-12)


@pytest.mark.parametrize(
    ("params", "x", "expected"),
    [
        # MATLAB trimf: a vertical side is 1 at x == b and 0 just beyond it
        ((0.0, 0.0, 1.0), 0.0, 1.0),
        ((0.0, 0.0, 1.0), -1e-9, 0.0),
        ((0.0, 0.0, 1.0), 0.25, 0.75),
        ((0.0, 1.0, 1.0), 1.0, 1.0),
        ((0.0, 1.0, 1.0), 1.0 + 1e-9, 0.0),
        ((0.0, 1.0, 1.0), 0.5, 0.5),
        ((1.0, 1.0, 1.0), 1.0, 1.0),
        ((1.0, 1.0, 1.0), 1.5, 0.0),
    ],
)
def test_degenerate_trimf_like_matlab(params: tuple[float, ...], x: float, expected: float) -> None:
    assert trimf(x, params) == expected
    assert trimf_array(np.array([x]), params)[0] == expected
    assert skfuzzy.trimf(np.array([x]), np.array(params))[0] == expected


def test_trapmf_open_shoulders() -> None:
    left = (-math.inf, -math.inf, -2.0, -1.0)
    right = (1.0, 2.0, math.inf, math.inf)
    x = np.array([-1e6, -2.0, -1.5, -1.0, 0.0, 1.0, 1.5, 2.0, 1e6])
    np.testing.assert_array_equal(trapmf_array(x, left), [1, 1, 0.5, 0, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(trapmf_array(x, right), [0, 0, 0, 0, 0, 0, 0.5, 1, 1])
    assert [trapmf(float(v), right) for v in x] == [0, 0, 0, 0, 0, 0, 0.5, 1, 1]


@pytest.mark.parametrize(
    ("kind", "params", "fragment"),
    [
        ("trimf", (0.0, 2.0, 1.0), "out of order"),
        ("trimf", (1.0, 0.0, 2.0), "out of order"),
        ("trimf", (0.0, 1.0), "needs 3 parameters"),
        ("trimf", (0.0, math.nan, 1.0), "finite"),
        ("trapmf", (0.0, 1.0, 0.5, 2.0), "out of order"),
        ("trapmf", (0.0, 1.0, 2.0, 1.5), "out of order"),
        ("trapmf", (-math.inf, 0.0, 1.0, 2.0), "infinite"),
        ("gbellmf", (0.0, 2.0, 0.0), "a must not be 0"),
        ("gbellmf", (1e-160, 2.0, 0.0), "1/a² would overflow"),
        ("gbellmf", (-1e-160, 2.0, 0.0), "1/a² would overflow"),
        ("gbellmf", (math.inf, 2.0, 0.0), "finite"),
        ("gbellmf", (1.0, 2.0, math.nan), "finite"),
        ("trimf", (-1.5e308, 1.5e308, 1.6e308), "overflows"),
        ("trapmf", (-math.inf, -math.inf, -1.5e308, 1.5e308), "overflows"),
        ("trapmf", (0.0, 1.0, 2.0, math.nan), "NaN"),
        ("gbellmf", (1.0, 0.0, 0.0), "slope b must be positive"),
        ("gbellmf", (1.0, -1.0, 0.0), "slope b must be positive"),
        ("bellmf", (1.0, 1.0, 0.0), "unknown membership function type"),
    ],
)
def test_validate_params_rejects(kind: str, params: tuple[float, ...], fragment: str) -> None:
    with pytest.raises(MembershipParamError, match=fragment):
        validate_params(kind, params)


@pytest.mark.parametrize(
    ("kind", "params"),
    [
        ("trimf", (0.0, 0.0, 1.0)),
        ("trimf", (-1e308, 0.0, 1e308)),  # each side is a float, though c - a is not
        ("trapmf", (0.0, 0.0, 1.0, 1.0)),
        ("trapmf", (-math.inf, -math.inf, 0.0, 1.0)),
        ("gbellmf", (-0.5, 2.0, 1.0)),
        ("gbellmf", (1e-150, 2.0, 1.0)),  # the smallest half-width: 1/a² = 1e300
    ],
)
def test_validate_params_accepts(kind: str, params: tuple[float, ...]) -> None:
    validate_params(kind, params)
    assert KINDS[kind].n_params == len(params)
