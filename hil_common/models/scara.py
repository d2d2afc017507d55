"""ETH Inter SCARA, first two joints (paper 000, Eqs. 4–7 and Table 1).

Horizontal arm (g = 0), harmonic drives with gear ratio kr, viscous friction only. The inertia
matrix includes the reflected rotor inertias j·kr² exactly as Eq. (4) prints them (SEED_NOTES
000-1): j1·kr² in b1, j2·kr² in the (2,2) element only.
"""

from __future__ import annotations

from dataclasses import dataclass

from hil_common.models.two_link import TwoLinkArm, TwoLinkCoefficients


@dataclass(frozen=True)
class ScaraParams:
    """Table 1 of paper 000 (lengths [m], masses [kg], inertias [kg·m²], friction [N·m·s/rad])."""

    l1_m: float
    l2_m: float
    lc1_m: float
    lc2_m: float
    m1_kg: float
    m2_kg: float
    m3_kg: float
    m4_kg: float
    i1_kgm2: float
    i2_kgm2: float
    i3_kgm2: float
    i4_kgm2: float
    j1_kgm2: float
    j2_kgm2: float
    mu1_nms_per_rad: float
    mu2_nms_per_rad: float
    kr: float
    coulomb_friction_nm: tuple[float, float]
    coulomb_velocity_scale_rad_s: float

    def coefficients(self) -> TwoLinkCoefficients:
        """The lumped two-link coefficients of Eq. (4)–(5)."""
        m34 = self.m3_kg + self.m4_kg
        b2 = self.i2_kgm2 + self.i3_kgm2 + self.i4_kgm2 + self.m2_kg * self.lc2_m**2 + m34 * self.l2_m**2
        b1 = (
            b2
            + self.i1_kgm2
            + (self.m2_kg + m34) * self.l1_m**2
            + self.m1_kg * self.lc1_m**2
            + self.j1_kgm2 * self.kr**2
        )
        b3 = self.m2_kg * self.l1_m * self.lc2_m + m34 * self.l2_m * self.l1_m
        return TwoLinkCoefficients(
            link_length_m=(self.l1_m, self.l2_m),
            base_angle_rad=0.0,
            inertia_a_kgm2=b1,
            inertia_b_kgm2=b2,
            inertia_c_kgm2=b3,
            inertia_d_kgm2=b2 + self.j2_kgm2 * self.kr**2,
            gravity_1_nm=0.0,
            gravity_2_nm=0.0,
            viscous_friction_nms_per_rad=(self.mu1_nms_per_rad, self.mu2_nms_per_rad),
            coulomb_friction_nm=self.coulomb_friction_nm,
            coulomb_velocity_scale_rad_s=self.coulomb_velocity_scale_rad_s,
        )


def build(params: ScaraParams, elbow_sign: int) -> TwoLinkArm:
    """The SCARA as a :class:`TwoLinkArm`."""
    return TwoLinkArm(params.coefficients(), elbow_sign)
