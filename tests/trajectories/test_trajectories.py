"""The two papers' desired trajectories: formulas, analytic derivatives, and the files that load them."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from hil.trajectories import JOINT, OPERATIONAL, BertolWave, KellyJoint, Trajectory, load_trajectory

BERTOL = BertolWave()
KELLY = KellyJoint()

# Sample times away from BertolWave's t = 10 s switch and from both ends.
BERTOL_TIMES = [*np.linspace(0.05, 9.95, 23), *np.linspace(10.05, 19.95, 23)]
KELLY_TIMES = list(np.linspace(0.05, 9.95, 41))


def central_difference(trajectory: Trajectory, t: float, h: float = 1e-5) -> tuple[np.ndarray, np.ndarray]:
    """(d pos/dt, d vel/dt) at t by central differences."""
    plus, minus = trajectory.sample(t + h), trajectory.sample(t - h)
    d_pos = (np.array(plus.pos) - np.array(minus.pos)) / (2 * h)
    d_vel = (np.array(plus.vel) - np.array(minus.vel)) / (2 * h)
    return d_pos, d_vel


@pytest.mark.parametrize(
    ("trajectory", "times"),
    [(BERTOL, BERTOL_TIMES), (KELLY, KELLY_TIMES)],
    ids=["bertol-wave", "kelly-joint"],
)
def test_analytic_derivatives_match_finite_differences(trajectory: Trajectory, times: list[float]) -> None:
    for t in times:
        reference = trajectory.sample(float(t))
        d_pos, d_vel = central_difference(trajectory, float(t))
        np.testing.assert_allclose(reference.vel, d_pos, rtol=1e-7, atol=1e-8, err_msg=f"velocity at t = {t}")
        np.testing.assert_allclose(reference.acc, d_vel, rtol=1e-6, atol=1e-7, err_msg=f"acceleration at t = {t}")


# -- BertolWave (paper 000, Eqs. 20–21) --------------------------------------------------------------


def bertol_printed(t: float) -> tuple[float, float]:
    """Eqs. (20)–(21) as printed, with the paper's numbers."""
    r, d_r, w_r = 0.39, 0.075, math.pi
    a_i, a_f = math.pi / 180, 89 * math.pi / 180
    c_r = (a_f - a_i) / 10
    tt = t if t <= 10 else t - 10
    s = 5 - 5 * math.cos(0.3112 * tt) + 0.07388 * math.sin(0.3112 * tt)
    rho, angle = r + d_r * math.sin(w_r * s), c_r * s + a_i
    if t <= 10:
        return rho * math.cos(angle), rho * math.sin(angle)
    return rho * math.sin(angle), rho * math.cos(angle)


def test_bertol_position_is_paper000_eq20() -> None:
    for t in np.linspace(0.0, 20.0, 101):
        np.testing.assert_allclose(BERTOL.sample(float(t)).pos, bertol_printed(float(t)), rtol=0, atol=1e-15)


def test_bertol_second_half_is_first_half_with_x_and_y_swapped() -> None:
    for t in np.linspace(0.1, 10.0, 25):
        first, second = BERTOL.sample(float(t)), BERTOL.sample(float(t) + 10.0)
        for a, b in zip(first, second):
            assert b == pytest.approx(a[::-1], abs=1e-12)


def test_bertol_position_is_continuous_at_the_swap() -> None:
    """s(10 s) = 9.999997 ≈ 10, so the halves meet to < 1e-6 m (measured 7.7e-7 m). ẋ_d is not
    continuous there (its tangential part reverses, a 2.8 mm/s jump) and ẍ_d jumps by 0.23 m/s²."""
    gap = math.dist(BERTOL.sample(10.0).pos, BERTOL.sample(10.0 + 1e-12).pos)
    assert gap < 1e-6
    assert math.dist(BERTOL.sample(10.0 - 1e-4).pos, BERTOL.sample(10.0 + 1e-4).pos) < 3e-6


def test_bertol_starts_with_small_nonzero_velocity() -> None:
    """ṡ(0) = k ω = 0.07388 · 0.3112 ≈ 0.023 (SEED_NOTES 000-9): ẋ_d(0) ≈ 5.6 mm/s, not 0."""
    start = BERTOL.sample(0.0)
    s_dot0 = 0.07388 * 0.3112
    assert s_dot0 == pytest.approx(0.023, abs=5e-4)
    # At s = 0: dρ/ds = d_r w_r, ρ dθ/ds = r c_r; the two are orthogonal.
    c_r = (88 * math.pi / 180) / 10
    expected = s_dot0 * math.hypot(0.075 * math.pi, 0.39 * c_r)
    speed = math.hypot(*start.vel)
    assert speed == pytest.approx(expected, rel=1e-12)
    assert 1e-3 < speed < 1e-2  # m/s
    np.testing.assert_allclose(start.pos, (0.39 * math.cos(math.pi / 180), 0.39 * math.sin(math.pi / 180)), atol=1e-15)


def test_bertol_stays_in_paper000_workspace() -> None:
    """First quadrant, radius 0.295–0.495 m, over the whole 20 s (sampled every 1 ms)."""
    samples = np.array([BERTOL.sample(float(t)).pos for t in np.linspace(0.0, 20.0, 20001)])
    radius = np.hypot(samples[:, 0], samples[:, 1])
    assert samples.min() > 0.0
    assert radius.min() >= 0.295 and radius.max() <= 0.495
    # The wave actually uses the band: r ± d_r = 0.315 .. 0.465 m.
    assert radius.min() == pytest.approx(0.315, abs=1e-3)
    assert radius.max() == pytest.approx(0.465, abs=1e-3)
    # It returns to (about) where it started.
    assert math.dist(BERTOL.sample(20.0).pos, BERTOL.sample(0.0).pos) < 1e-6


# -- KellyJoint (paper 001, Sec. 5.3) ----------------------------------------------------------------


def test_kelly_starts_at_rest_at_offset() -> None:
    start = KELLY.sample(0.0)
    assert start.pos == (math.pi / 2, math.pi / 2)
    assert start.vel == (0.0, 0.0)
    assert start.acc == (0.0, 0.0)


def test_kelly_position_is_paper001_sec53() -> None:
    for t in np.linspace(0.0, 10.0, 101):
        t = float(t)
        ramp1, ramp2 = 1 - math.exp(-2 * t**3), 1 - math.exp(-1.8 * t**3)
        q1 = math.pi / 2 + math.pi / 4 * ramp1 + math.pi / 18 * ramp1 * math.sin(15 * t)
        q2 = math.pi / 2 + math.pi / 3 * ramp2 + 25 * math.pi / 36 * ramp2 * math.sin(3.5 * t)
        np.testing.assert_allclose(KELLY.sample(t).pos, (q1, q2), rtol=0, atol=1e-14)


def test_kelly_settles_into_pure_oscillation() -> None:
    """After the ramp (e^(−β t³) ≈ 0 by t = 5 s), q̇_d = k ω cos(ω t)."""
    t = 6.0
    ref = KELLY.sample(t)
    expected = (math.pi / 18 * 15 * math.cos(15 * t), 25 * math.pi / 36 * 3.5 * math.cos(3.5 * t))
    np.testing.assert_allclose(ref.vel, expected, rtol=1e-12)


# -- files ---------------------------------------------------------------------------------------------


def test_files_hold_the_papers_values() -> None:
    bertol, kelly = load_trajectory("bertol-wave"), load_trajectory("kelly-joint")
    assert isinstance(bertol, BertolWave) and bertol.space == OPERATIONAL
    assert isinstance(kelly, KellyJoint) and kelly.space == JOINT
    # The files spell out the papers' numbers (89π/180 to within an ulp).
    assert dataclasses.replace(bertol, angle_end_rad=BERTOL.angle_end_rad) == BERTOL
    assert bertol.angle_end_rad == pytest.approx(89 * math.pi / 180, rel=1e-15)
    assert kelly == KELLY
    assert (bertol.radius_m, bertol.amplitude_m) == (0.39, 0.075)
    assert (bertol.time_law_rad_s, bertol.time_law_sine) == (0.3112, 0.07388)
    assert (kelly.frequency_rad_s, kelly.ramp_rate_per_s3) == ((15.0, 3.5), (2.0, 1.8))
    assert bertol.duration_s == 20.0 and kelly.duration_s == 10.0


def test_duration_override() -> None:
    assert load_trajectory("kelly-joint", duration_s=3.0).duration_s == 3.0
