"""How good a fuzzy map is: the paper's "quadratic error" and the stability margins of Sec. 4.

Quadratic error (SEED_NOTES 000-7)
    The RMS error of each mapped element over the uniform Cartesian grid of
    :meth:`hil.fuzzy.maps.Workspace.cartesian_grid`: the lattice (i·h, j·h) anchored at the origin,
    h = 5 mm, clipped to the closed first-quadrant annulus 0.295 m ≤ |x| ≤ 0.495 m (5003 points).
    On that grid the transcribed Tables 6 and 11–14 reproduce Tables 2 and 4 to the printed
    three digits and Tables 7–10 reproduce Table 3 within 5 % (ratios 1.04, 1.05, 1.01, 1.00:
    their 4-digit parameters are too coarse for more, the r_3 rules have coefficients up to
    1164; least-squares consequents on the printed premises give 0.096, 0.070, 0.049, 0.065).
    Uniform polar grids (denser at the inner radius) miss Table 4 by up to 90 %, cell-centred or
    10–20 mm lattices by 5–20 %, which is why this grid is the definition.

Stability margins (Sec. 4, Eqs. (13)–(15))
    A mapped matrix is written exact·(I + Ψ), so Ψ1 = (Jᵀ)⁻¹·mapped(Jᵀ) − I and
    Ψ2 = (B·J⁻¹)⁻¹·mapped(B·J⁻¹) − I. The closed loop is stable if ‖Ψ1‖ < 1 and ‖Ψ2‖ < 1 over
    the workspace (spectral norm). With the printed Jᵀ map ‖Ψ1‖ reaches 1 near the outer radius
    (SEED_NOTES 000-10), so the maximum, where it is reached and the share of the workspace
    with ‖Ψ‖ ≥ 1 are all reported.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from hil.fitting.anfis import ElementSpec
from hil.fitting.workspace import exact_matrices
from hil.fuzzy.maps import ELEMENT_NAMES, MATRIX_KINDS, FuzzyMatrixMap, to_polar
from hil_common.models import TwoLinkArm

__all__ = [
    "PAPER_ERRORS",
    "MapQuality",
    "PaperReference",
    "assess",
    "element_rms",
    "match_paper",
    "psi",
    "psi_norm",
]

FloatArray = NDArray[np.float64]

#: Ψ of each matrix (Eqs. (13)–(14)).
PSI_NAMES = {"JT": "Psi1", "BJinv": "Psi2"}


@dataclass(frozen=True)
class PaperReference:
    """The "quadratic errors" paper 000 prints for one mapping setup.

    Attributes
    ----------
    key
        ``paper-jt``, ``paper-accurate`` or ``paper-lowcost`` (also the CLI preset names).
    table
        Where they are printed, e.g. ``"Table 3"``.
    matrix
        ``"JT"`` or ``"BJinv"``.
    rms
        Element → printed error, in the unit of the element.
    specs
        Element → the mapping setup of Tables 2–4 (inputs, MF type and counts, order).
    note
        Anything to know when comparing.
    """

    key: str
    table: str
    matrix: str
    rms: dict[str, float]
    specs: dict[str, ElementSpec]
    note: str = ""


#: Tables 2–4 of paper 000. Table 2 prints the errors of Jᵀ21 and Jᵀ22 the other way round
#: (SEED_NOTES 000-6): they are stored here under the element each one belongs to.
#: The setups are those of Tables 2–4 and 6–14: Jᵀ from the angle alone with 3 trimf and
#: constant consequents ("continuous" in Table 2 is the constant output of Table 6); B·J⁻¹
#: "accurate" 3×3 gbellmf with linear consequents; "low cost" trimf with constant consequents,
#: 3×2 for element 11 and 2×2 for the others.
_ANGLE_RADIUS = ("angle", "radius")
PAPER_ERRORS: dict[str, PaperReference] = {
    "paper-jt": PaperReference(
        "paper-jt",
        "Table 2",
        "JT",
        {"11": 0.040, "12": 0.040, "21": 0.046, "22": 0.024},
        {e: ElementSpec(("angle",), "trimf", (3,), 0) for e in ELEMENT_NAMES},
        "Table 2 prints the errors of 21 and 22 swapped (SEED_NOTES 000-6)",
    ),
    "paper-accurate": PaperReference(
        "paper-accurate",
        "Table 3",
        "BJinv",
        {"11": 0.098, "12": 0.070, "21": 0.050, "22": 0.066},
        {e: ElementSpec(_ANGLE_RADIUS, "gbellmf", (3, 3), 1) for e in ELEMENT_NAMES},
    ),
    "paper-lowcost": PaperReference(
        "paper-lowcost",
        "Table 4",
        "BJinv",
        {"11": 0.563, "12": 0.575, "21": 0.424, "22": 0.646},
        {e: ElementSpec(_ANGLE_RADIUS, "trimf", (3, 2) if e == "11" else (2, 2), 0) for e in ELEMENT_NAMES},
    ),
}


def match_paper(matrix: str, specs: dict[str, ElementSpec]) -> PaperReference | None:
    """The paper setup with exactly this matrix and element structure, if any."""
    for reference in PAPER_ERRORS.values():
        if reference.matrix == matrix and reference.specs == specs:
            return reference
    return None


def element_rms(mapped: FloatArray, exact: FloatArray) -> dict[str, float]:
    """RMS error of each element.

    Parameters
    ----------
    mapped, exact
        Shape (N, 2, 2): the map's and the exact matrix at N points.

    Returns
    -------
    dict
        ``{"11": …, "12": …, "21": …, "22": …}`` in the unit of the matrix.
    """
    error = (np.asarray(mapped) - np.asarray(exact)).reshape(-1, 4)
    rms = np.sqrt(np.mean(error**2, axis=0))
    return {name: float(value) for name, value in zip(ELEMENT_NAMES, rms)}


def psi(mapped: FloatArray, exact: FloatArray) -> FloatArray:
    """Ψ = exact⁻¹·mapped − I at every point (Eqs. (13)–(14)); shape (N, 2, 2)."""
    return np.linalg.solve(np.asarray(exact), np.asarray(mapped)) - np.eye(2)


def psi_norm(mapped: FloatArray, exact: FloatArray) -> FloatArray:
    """Spectral norm ‖Ψ‖₂ at every point; shape (N,)."""
    return np.asarray(np.linalg.norm(psi(mapped, exact), ord=2, axis=(1, 2)))


@dataclass(frozen=True)
class MapQuality:
    """Errors of one mapped matrix over a point set.

    Attributes
    ----------
    matrix
        ``"JT"`` or ``"BJinv"``.
    rms
        Element → RMS error (the paper's "quadratic error").
    max_abs
        Element → largest absolute error.
    psi_name
        ``"Psi1"`` (Jᵀ) or ``"Psi2"`` (B·J⁻¹).
    psi_max
        max ‖Ψ‖₂ over the points.
    psi_max_at_m
        (x, y) [m] where it is reached.
    psi_unstable_fraction
        Share of the points with ‖Ψ‖₂ ≥ 1 (where Sec. 4's precondition fails).
    n_points
        Number of points.
    """

    matrix: str
    rms: dict[str, float]
    max_abs: dict[str, float]
    psi_name: str
    psi_max: float
    psi_max_at_m: tuple[float, float]
    psi_unstable_fraction: float
    n_points: int
    psi_values: FloatArray = field(repr=False, compare=False)

    def as_dict(self) -> dict[str, object]:
        """JSON-friendly summary (without the per-point values)."""
        return {
            "matrix": self.matrix,
            "rms": self.rms,
            "max_abs": self.max_abs,
            "psi": self.psi_name,
            "psi_max": self.psi_max,
            "psi_max_at_m": list(self.psi_max_at_m),
            "psi_unstable_fraction": self.psi_unstable_fraction,
            "n_points": self.n_points,
        }


def assess(matrix: str, mapped: FloatArray, exact: FloatArray, x: FloatArray, y: FloatArray) -> MapQuality:
    """Quadratic errors and ‖Ψ‖ of one mapped matrix.

    Parameters
    ----------
    matrix
        ``"JT"`` or ``"BJinv"``.
    mapped, exact
        Shape (N, 2, 2): the map's and the exact matrix at the points.
    x, y
        Shape (N,): the points [m] (to report where ‖Ψ‖ peaks).

    Returns
    -------
    MapQuality
    """
    if matrix not in MATRIX_KINDS:
        raise ValueError(f"unknown matrix {matrix!r}; expected one of {', '.join(MATRIX_KINDS)}")
    mapped = np.asarray(mapped, dtype=float)
    exact = np.asarray(exact, dtype=float)
    if mapped.shape != exact.shape or mapped.shape[1:] != (2, 2):
        raise ValueError(f"need (N, 2, 2) arrays of equal shape, got {mapped.shape} and {exact.shape}")
    error = np.abs(mapped - exact).reshape(-1, 4)
    norms = psi_norm(mapped, exact)
    peak = int(np.argmax(norms))
    return MapQuality(
        matrix=matrix,
        rms=element_rms(mapped, exact),
        max_abs={name: float(value) for name, value in zip(ELEMENT_NAMES, error.max(axis=0))},
        psi_name=PSI_NAMES[matrix],
        psi_max=float(norms[peak]),
        psi_max_at_m=(float(x[peak]), float(y[peak])),
        psi_unstable_fraction=float(np.mean(norms >= 1.0)),
        n_points=int(mapped.shape[0]),
        psi_values=norms,
    )


def assess_map(fmap: FuzzyMatrixMap, arm: TwoLinkArm, spacing_m: float = 0.005) -> MapQuality:
    """:func:`assess` of a map against ``arm``'s exact matrix on the Cartesian lattice of the
    map's own workspace (spacing ``spacing_m`` [m])."""
    x, y = fmap.workspace.cartesian_grid(spacing_m)
    mapped = fmap.evaluate_grid(*to_polar(x, y))
    return assess(fmap.matrix, mapped, exact_matrices(arm, x, y)[fmap.matrix], x, y)
