"""Joint-space test trajectory of paper 001, Sec. 5.3 (after Kelly et al., 2005).

q_id(t) = d_i + k_i (1 − e^(−β_i t³)) + k_(i+2) (1 − e^(−β_i t³)) sin(ω_i t) [rad], with
β = (2, 1.8) s⁻³. The exponential ramps the arm from q = d smoothly into an oscillation about
d + k. Derivatives are analytic: with E = 1 − e^(−β t³), Ė = 3 β t² e^(−β t³) and
Ë = (6 β t − 9 β² t⁴) e^(−β t³).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from hil.trajectories.base import JOINT, Reference
from hil_common.config import Table


@dataclass(frozen=True)
class KellyJoint:
    """Paper 001's trajectory (defaults: the paper's values).

    Attributes
    ----------
    offset_rad
        (d1, d2) [rad].
    ramp_rad
        (k1, k2) [rad], the ramp amplitude.
    oscillation_rad
        (k3, k4) [rad], the sine amplitude.
    frequency_rad_s
        (ω1, ω2) [rad/s].
    ramp_rate_per_s3
        (β1, β2) [s⁻³] in e^(−β t³).
    duration_s
        Length of the run [s] (the paper does not state it; SEED_NOTES 001-5).
    """

    offset_rad: tuple[float, float] = (math.pi / 2.0, math.pi / 2.0)
    ramp_rad: tuple[float, float] = (math.pi / 4.0, math.pi / 3.0)
    oscillation_rad: tuple[float, float] = (math.pi / 18.0, 25.0 * math.pi / 36.0)
    frequency_rad_s: tuple[float, float] = (15.0, 3.5)
    ramp_rate_per_s3: tuple[float, float] = (2.0, 1.8)
    duration_s: float = 10.0
    name: str = "kelly-joint"
    space: str = JOINT

    def _joint(self, i: int, t: float) -> tuple[float, float, float]:
        beta = self.ramp_rate_per_s3[i]
        w = self.frequency_rad_s[i]
        k_ramp = self.ramp_rad[i]
        k_osc = self.oscillation_rad[i]
        decay = math.exp(-beta * t**3)
        e = 1.0 - decay
        de = 3.0 * beta * t * t * decay
        dde = (6.0 * beta * t - 9.0 * beta * beta * t**4) * decay
        sn, cs = math.sin(w * t), math.cos(w * t)
        pos = self.offset_rad[i] + k_ramp * e + k_osc * e * sn
        vel = k_ramp * de + k_osc * (de * sn + e * w * cs)
        acc = k_ramp * dde + k_osc * (dde * sn + 2.0 * de * w * cs - e * w * w * sn)
        return pos, vel, acc

    def sample(self, t_s: float) -> Reference:
        """q_d, q̇_d, q̈_d at ``t_s`` [s]."""
        p1, v1, a1 = self._joint(0, t_s)
        p2, v2, a2 = self._joint(1, t_s)
        return Reference((p1, p2), (v1, v2), (a1, a2))

    @classmethod
    def from_table(cls, table: Table) -> "KellyJoint":
        """Read the parameters of a ``kind = "kelly-joint"`` trajectory file (all optional)."""
        d = cls()
        result = cls(
            offset_rad=table.numbers("offset_rad", 2, d.offset_rad),  # type: ignore[arg-type]
            ramp_rad=table.numbers("ramp_rad", 2, d.ramp_rad),  # type: ignore[arg-type]
            oscillation_rad=table.numbers("oscillation_rad", 2, d.oscillation_rad),  # type: ignore[arg-type]
            frequency_rad_s=table.numbers("frequency_rad_s", 2, d.frequency_rad_s),  # type: ignore[arg-type]
            ramp_rate_per_s3=table.numbers("ramp_rate_per_s3", 2, d.ramp_rate_per_s3, positive=True),  # type: ignore[arg-type]
            duration_s=table.number("duration_s", d.duration_s, positive=True),
        )
        table.finish()
        return result
