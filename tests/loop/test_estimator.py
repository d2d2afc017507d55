"""The velocity estimator: exactness on polynomials, the low-pass, missed samples."""

import math

import pytest

from hil.loop.estimator import VelocityEstimator

T = 0.001


def feed(estimator, positions):
    return [estimator.update(q) for q in positions]


def test_first_sample_reads_rest():
    assert VelocityEstimator(T).update((0.3, -0.2)) == (0.0, 0.0)


def test_backward_difference_is_exact_on_a_ramp():
    v = (0.5, -1.25)
    estimates = feed(VelocityEstimator(T), [(v[0] * k * T, v[1] * k * T) for k in range(5)])
    assert estimates[-1] == pytest.approx(v, rel=1e-9)


def test_backward_difference_lags_on_a_parabola_and_bdf2_does_not():
    a = 10.0  # rad/s²: q = a t² / 2, q̇ = a t
    positions = [(0.5 * a * (k * T) ** 2, 0.0) for k in range(10)]
    exact = a * 9 * T
    first = feed(VelocityEstimator(T, "backward-difference"), positions)[-1][0]
    second = feed(VelocityEstimator(T, "bdf2"), positions)[-1][0]
    assert first == pytest.approx(exact - 0.5 * a * T, rel=1e-9)  # half a period behind
    assert second == pytest.approx(exact, rel=1e-9)


def test_low_pass_step_response_is_first_order():
    cutoff = 50.0
    estimator = VelocityEstimator(T, cutoff_hz=cutoff)
    alpha = T / (T + 1 / (2 * math.pi * cutoff))
    estimates = feed(estimator, [(k * T, 0.0) for k in range(4)])  # raw: 0, 1, 1, 1 rad/s
    assert estimates[1][0] == pytest.approx(alpha)
    assert estimates[3][0] == pytest.approx(1 - (1 - alpha) ** 3)


def test_a_missed_sample_is_no_velocity_spike():
    estimator = VelocityEstimator(T, "bdf2")
    feed(estimator, [(k * T, 0.0) for k in range(3)])
    assert estimator.update((4 * T, 0.0), periods=2)[0] == pytest.approx(1.0)
    assert estimator.update((5 * T, 0.0))[0] == pytest.approx(1.0)


def test_unknown_method_is_refused():
    with pytest.raises(ValueError, match="unknown velocity estimator"):
        VelocityEstimator(T, "central")


def test_a_late_sample_is_divided_by_the_time_it_spans():
    estimator = VelocityEstimator(T, "bdf2")
    feed(estimator, [(k * T, 0.0) for k in range(3)])
    assert estimator.update((2 * T + 1.5 * T, 0.0), periods=1.5)[0] == pytest.approx(1.0)
