"""Operational-space test task of paper 000, Eqs. (20)–(21).

A wave of amplitude d_r around the arc of radius r, swept from angle a_i to a_f in the first
10 s; then x and y swap and the sweep runs again, i.e. the path comes back from a_f to a_i
(SEED_NOTES 000-9). The time law s(t) = 5 − 5 cos(ω t) + k sin(ω t) gives a soft start;
its ṡ(0) = k ω ≈ 0.023 is not zero, so the start is only approximately at rest, and ẍ_d jumps
at t = 10 s where the two halves meet.

With ρ(s) = r + d_r sin(w_r s) and θ(s) = c_r s + a_i, the first half is
x = ρ cos θ, y = ρ sin θ; derivatives follow by the chain rule through s(t).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from hil.trajectories.base import OPERATIONAL, Reference
from hil_common.config import Table


@dataclass(frozen=True)
class BertolWave:
    """Paper 000's trajectory (defaults: the paper's values).

    Attributes
    ----------
    radius_m, amplitude_m
        r and d_r [m].
    wave_rad_per_s
        w_r [rad per unit of s].
    angle_start_rad, angle_end_rad
        a_i and a_f [rad].
    half_period_s
        Length of one sweep [s] (10 s); x and y swap after it.
    time_law_rad_s, time_law_sine
        ω [rad/s] and k of s(t) = 5 − 5 cos(ω t) + k sin(ω t).
    duration_s
        Length of the task [s] (two sweeps).
    """

    radius_m: float = 0.39
    amplitude_m: float = 0.075
    wave_rad_per_s: float = math.pi
    angle_start_rad: float = math.pi / 180.0
    angle_end_rad: float = 89.0 * math.pi / 180.0
    half_period_s: float = 10.0
    time_law_rad_s: float = 0.3112
    time_law_sine: float = 0.07388
    duration_s: float = 20.0
    name: str = "bertol-wave"
    space: str = OPERATIONAL

    @property
    def sweep_rad_per_s(self) -> float:
        """c_r = (a_f − a_i) / 10 s [rad per unit of s]."""
        return (self.angle_end_rad - self.angle_start_rad) / self.half_period_s

    def sample(self, t_s: float) -> Reference:
        """x_d, ẋ_d, ẍ_d at ``t_s`` [s]."""
        swapped = t_s > self.half_period_s
        tau = t_s - self.half_period_s if swapped else t_s
        w = self.time_law_rad_s
        k = self.time_law_sine
        cos_wt, sin_wt = math.cos(w * tau), math.sin(w * tau)
        s = 5.0 - 5.0 * cos_wt + k * sin_wt
        ds = 5.0 * w * sin_wt + k * w * cos_wt
        dds = 5.0 * w * w * cos_wt - k * w * w * sin_wt

        wr = self.wave_rad_per_s
        cr = self.sweep_rad_per_s
        rho = self.radius_m + self.amplitude_m * math.sin(wr * s)
        drho = self.amplitude_m * wr * math.cos(wr * s)  # dρ/ds
        ddrho = -self.amplitude_m * wr * wr * math.sin(wr * s)  # d²ρ/ds²
        theta = cr * s + self.angle_start_rad
        c, sn = math.cos(theta), math.sin(theta)

        # Derivatives with respect to s of (ρ cos θ, ρ sin θ), θ' = c_r.
        u = rho * c
        v = rho * sn
        du = drho * c - rho * cr * sn
        dv = drho * sn + rho * cr * c
        ddu = ddrho * c - 2.0 * drho * cr * sn - rho * cr * cr * c
        ddv = ddrho * sn + 2.0 * drho * cr * c - rho * cr * cr * sn

        # Chain rule through s(t): d/dt = ṡ d/ds, d²/dt² = s̈ d/ds + ṡ² d²/ds².
        vel = (du * ds, dv * ds)
        acc = (du * dds + ddu * ds * ds, dv * dds + ddv * ds * ds)
        if swapped:
            return Reference((v, u), (vel[1], vel[0]), (acc[1], acc[0]))
        return Reference((u, v), vel, acc)

    @classmethod
    def from_table(cls, table: Table) -> "BertolWave":
        """Read the parameters of a ``kind = "bertol-wave"`` trajectory file (all optional)."""
        d = cls()
        result = cls(
            radius_m=table.number("radius_m", d.radius_m, positive=True),
            amplitude_m=table.number("amplitude_m", d.amplitude_m, non_negative=True),
            wave_rad_per_s=table.number("wave_rad_per_s", d.wave_rad_per_s),
            angle_start_rad=table.number("angle_start_rad", d.angle_start_rad),
            angle_end_rad=table.number("angle_end_rad", d.angle_end_rad),
            half_period_s=table.number("half_period_s", d.half_period_s, positive=True),
            time_law_rad_s=table.number("time_law_rad_s", d.time_law_rad_s, positive=True),
            time_law_sine=table.number("time_law_sine", d.time_law_sine),
            duration_s=table.number("duration_s", d.duration_s, positive=True),
        )
        table.finish()
        return result
