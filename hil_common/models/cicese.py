"""CICESE 2-DOF direct-drive arm moving in the vertical plane (paper 001, Sec. 5.1).

q = 0 hangs straight down; gravity acts; viscous plus Coulomb friction (SEED_NOTES 001-2: the
Coulomb values are not given by the paper and are configuration). C21 = +m2 l1 lc2 sin(q2) q̇1,
the Christoffel form (SEED_NOTES 001-1; the printed minus sign breaks Ṁ − 2C skew-symmetry).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from hil_common.models.two_link import TwoLinkArm, TwoLinkCoefficients


@dataclass(frozen=True)
class CiceseParams:
    """Sec. 5.1 of paper 001 (lengths [m], masses [kg], inertias [kg·m²], friction, g [m/s²])."""

    l1_m: float
    l2_m: float
    lc1_m: float
    lc2_m: float
    m1_kg: float
    m2_kg: float
    i1_kgm2: float
    i2_kgm2: float
    fv1_nms_per_rad: float
    fv2_nms_per_rad: float
    fc1_nm: float
    fc2_nm: float
    g_m_s2: float
    coulomb_velocity_scale_rad_s: float

    def coefficients(self) -> TwoLinkCoefficients:
        """The lumped two-link coefficients of the Sec. 5.1 model."""
        m2 = self.m2_kg
        b = m2 * self.lc2_m**2 + self.i2_kgm2
        return TwoLinkCoefficients(
            link_length_m=(self.l1_m, self.l2_m),
            base_angle_rad=-math.pi / 2.0,
            inertia_a_kgm2=self.m1_kg * self.lc1_m**2
            + m2 * (self.l1_m**2 + self.lc2_m**2)
            + self.i1_kgm2
            + self.i2_kgm2,
            inertia_b_kgm2=b,
            inertia_c_kgm2=m2 * self.l1_m * self.lc2_m,
            inertia_d_kgm2=b,
            gravity_1_nm=(self.m1_kg * self.lc1_m + m2 * self.l1_m) * self.g_m_s2,
            gravity_2_nm=m2 * self.lc2_m * self.g_m_s2,
            viscous_friction_nms_per_rad=(self.fv1_nms_per_rad, self.fv2_nms_per_rad),
            coulomb_friction_nm=(self.fc1_nm, self.fc2_nm),
            coulomb_velocity_scale_rad_s=self.coulomb_velocity_scale_rad_s,
        )


def build(params: CiceseParams, elbow_sign: int) -> TwoLinkArm:
    """The CICESE arm as a :class:`TwoLinkArm`."""
    return TwoLinkArm(params.coefficients(), elbow_sign)
