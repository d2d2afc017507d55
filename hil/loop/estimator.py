"""Joint velocity from encoder positions: a finite difference and an optional low-pass.

The drives report positions only, so q̇ is differentiated from quantised counts; at 1 kHz one
count of the SCARA's motor encoder (1/65 190 rad at the joint) is a 0.015 rad/s step in the
backward difference. This is the noise source paper 000 Sec. 7 blames for the gap between its
simulated and experimental figures. Pure: no clock, no bus.
"""

from __future__ import annotations

import math

from hil.trajectories.base import Vec2


class VelocityEstimator:
    """Backward difference (first or second order) of joint positions, then a first-order
    low-pass.

    Parameters
    ----------
    period_s
        Sampling period T [s].
    method
        ``backward-difference``: v_k = (q_k − q_{k−1}) / T; ``bdf2``: v_k = (3 q_k − 4 q_{k−1}
        + q_{k−2}) / (2 T), exact for quadratic motion (its first step is a backward difference).
    cutoff_hz
        Low-pass corner frequency [Hz]; 0 turns the filter off. The filter is
        y_k = y_{k−1} + α (v_k − y_{k−1}) with α = T / (T + 1 / (2π f_c)).

    The estimate starts at rest: the first sample gives q̇ = 0.
    """

    def __init__(self, period_s: float, method: str = "backward-difference", cutoff_hz: float = 0.0) -> None:
        if method not in ("backward-difference", "bdf2"):
            raise ValueError(f"unknown velocity estimator {method!r}")
        self.period_s = period_s
        self.method = method
        self.cutoff_hz = cutoff_hz
        self.alpha = period_s / (period_s + 1.0 / (2.0 * math.pi * cutoff_hz)) if cutoff_hz > 0 else 1.0
        self._previous: Vec2 | None = None
        self._before: Vec2 | None = None
        self._estimate: Vec2 = (0.0, 0.0)

    def update(self, q: Vec2, periods: float = 1.0) -> Vec2:
        """Take a position sample [rad]; returns the velocity estimate [rad/s].

        Parameters
        ----------
        q
            Joint angles of this sample [rad].
        periods
            Time since the previous sample taken, in periods: more than 1 after missed
            samples, and not exactly 1 when realtime SYNCs jitter. The difference is divided by
            the time it spans, so a lost frame or a late cycle is no velocity spike; the
            second-order formula is used only on an even grid (within 10 % of one period) and
            restarts after a gap.
        """
        previous, before = self._previous, self._before
        inv_t = 1.0 / (self.period_s * periods)
        even = abs(periods - 1.0) < 0.1
        if previous is None:
            raw = (0.0, 0.0)
        elif before is None or not even or self.method == "backward-difference":
            raw = ((q[0] - previous[0]) * inv_t, (q[1] - previous[1]) * inv_t)
        else:
            half = 0.5 * inv_t
            raw = (
                (3.0 * q[0] - 4.0 * previous[0] + before[0]) * half,
                (3.0 * q[1] - 4.0 * previous[1] + before[1]) * half,
            )
        self._before, self._previous = (previous if even else None), q
        alpha, last = self.alpha, self._estimate
        self._estimate = (last[0] + alpha * (raw[0] - last[0]), last[1] + alpha * (raw[1] - last[1]))
        return self._estimate

    @property
    def estimate(self) -> Vec2:
        """The latest estimate [rad/s] (what a cycle without a new sample holds)."""
        return self._estimate
