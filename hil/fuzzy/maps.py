"""Fuzzy maps of a 2×2 matrix over the end-effector's polar position (paper 000, Sec. 5).

A *map file* (TOML) describes one matrix — ``JT`` for Jᵀ or ``BJinv`` for B·J⁻¹ — whose four
elements are each a Takagi–Sugeno system (:mod:`hil.fuzzy.takagi_sugeno`) of the polar
coordinates of the **measured** end-effector position, ``angle = atan2(y, x)`` [rad] and
``radius = |x|`` [m] (SEED_NOTES 000-4)::

    matrix = "BJinv"                # "JT" or "BJinv"
    robot = "scara"                 # the robot it was made for (name of a configs/robots/ file)
    source = "paper 000, Table 7"   # free text
    [workspace]                     # optional; defaults are paper 000's workspace
    angle_min_rad = 0.0
    angle_max_rad = 1.5707963267948966
    radius_min_m = 0.295
    radius_max_m = 0.495
    [elements.11]                   # also 12, 21, 22 (row, column; 1-based)
    inputs = ["angle", "radius"]    # or ["angle"]; the first input varies slowest in the rules
    order = 1                       # 0: rows [r]; 1: rows [p_angle, p_radius, r]
    consequents = [[-7.2222, -33.4583, 5.1862], ...]   # one row per rule
    [elements.11.mf.angle]
    type = "gbellmf"                # trimf | trapmf | gbellmf (MATLAB definitions)
    params = [[0.3975, 1.9997, 0.0036], ...]           # one row per membership function
    [elements.11.mf.radius]
    ...

:func:`load_map` validates every key (unknown, missing, wrong type, MF parameters out of order
or too extreme for the generated evaluator, wrong number or width of consequent rows) and raises
:class:`~hil_common.config.ConfigError` naming the file and the dotted key. :func:`write_map` writes the
same format (round trip exact). A map is only valid for the arm it was fitted on: whoever pairs
it with a robot checks :attr:`FuzzyMatrixMap.robot`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Mapping

import numpy as np
import tomli_w
from numpy.typing import ArrayLike, NDArray

from hil.fuzzy.membership import KINDS, MembershipParamError, validate_params
from hil.fuzzy.takagi_sugeno import FuzzyInput, GenerationError, MembershipFunction, TakagiSugeno, compile_systems
from hil_common.config import ConfigError, Table, load_toml

__all__ = [
    "ELEMENTS",
    "ELEMENT_NAMES",
    "FuzzyMatrixMap",
    "MAP_INPUTS",
    "MATRIX_KINDS",
    "Matrix2",
    "Workspace",
    "dumps_map",
    "load_map",
    "to_polar",
    "write_map",
]

MATRIX_KINDS = ("JT", "BJinv")
"""The mapped matrices (paper 000): ``JT`` = Jᵀ [m/rad], ``BJinv`` = B·J⁻¹ [kg·m/rad]."""

MAP_INPUTS = ("angle", "radius")
"""Names of the map inputs: angle [rad] and radius [m] of the measured end-effector position."""

ELEMENTS: tuple[tuple[int, int], ...] = ((1, 1), (1, 2), (2, 1), (2, 2))
"""Element keys (row, column), 1-based, in file and output order."""

ELEMENT_NAMES: tuple[str, ...] = tuple(f"{i}{j}" for i, j in ELEMENTS)
"""The same elements as strings ``"11"``, ``"12"``, ``"21"``, ``"22"``: the tables of a map file,
and the element names of :mod:`hil.fitting` (index 0..3 of a flattened 2×2 matrix)."""

Matrix2 = tuple[tuple[float, float], tuple[float, float]]
"""A 2×2 matrix as nested tuples ``((m11, m12), (m21, m22))``."""


#: Distance [rad or m] within which a point on the workspace boundary counts as inside.
BOUNDARY_TOLERANCE = 1e-9


@dataclass(frozen=True)
class Workspace:
    """The annulus sector the map was fitted on (paper 000, Fig. 4).

    Attributes
    ----------
    angle_min_rad, angle_max_rad
        Angular range [rad].
    radius_min_m, radius_max_m
        Radial range [m].
    """

    angle_min_rad: float = 0.0
    angle_max_rad: float = math.pi / 2
    radius_min_m: float = 0.295
    radius_max_m: float = 0.495

    def __post_init__(self) -> None:
        if not self.angle_min_rad < self.angle_max_rad:
            raise ValueError(f"angle range [{self.angle_min_rad}, {self.angle_max_rad}] is empty")
        if not 0.0 <= self.radius_min_m < self.radius_max_m:
            raise ValueError(f"radius range [{self.radius_min_m}, {self.radius_max_m}] is empty or negative")

    def contains(self, angle_rad: ArrayLike, radius_m: ArrayLike) -> NDArray[np.bool_]:
        """Whether points lie in the closed workspace; broadcast shape.

        Points within 1e-9 (rad or m) of the boundary count as inside, so that lattice points
        exactly on it (e.g. (0.495, 0) m) do not fall out by rounding.
        """
        angle = np.asarray(angle_rad, dtype=float)
        radius = np.asarray(radius_m, dtype=float)
        tol = BOUNDARY_TOLERANCE
        return (
            (angle >= self.angle_min_rad - tol)
            & (angle <= self.angle_max_rad + tol)
            & (radius >= self.radius_min_m - tol)
            & (radius <= self.radius_max_m + tol)
        )

    def cartesian_grid(self, step_m: float = 0.005) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The points of the lattice (i·h, j·h), i, j integers, inside the closed workspace.

        With h = 5 mm (the default) this is the grid on which the transcribed Tables 6 and 11–14
        reproduce the "quadratic errors" of Tables 2 and 4 to their three printed digits
        (SEED_NOTES 000-7; 5003 points for paper 000's workspace).

        Parameters
        ----------
        step_m
            Grid spacing h [m], > 0.

        Returns
        -------
        x_m, y_m
            Coordinates [m] of the N grid points in the workspace, shape (N,) each.
        """
        if not step_m > 0.0:
            raise ValueError(f"grid spacing must be positive, got {step_m!r}")
        n = math.ceil(self.radius_max_m / step_m - 1e-9)
        if n > 4000:
            raise ValueError(f"grid spacing {step_m} m is too fine for radius {self.radius_max_m} m")
        axis = step_m * np.arange(-n, n + 1)
        x, y = (g.ravel() for g in np.meshgrid(axis, axis))
        angle, radius = to_polar(x, y)
        keep = self.contains(angle, radius)
        return x[keep], y[keep]


def to_polar(x_m: ArrayLike, y_m: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Polar map inputs of Cartesian positions.

    Parameters
    ----------
    x_m, y_m
        End-effector position [m], broadcastable arrays.

    Returns
    -------
    angle_rad, radius_m
        ``atan2(y, x)`` [rad] and ``hypot(x, y)`` [m].
    """
    x = np.asarray(x_m, dtype=float)
    y = np.asarray(y_m, dtype=float)
    return np.arctan2(y, x), np.hypot(x, y)


@dataclass(frozen=True)
class FuzzyMatrixMap:
    """A 2×2 matrix mapped element by element by Takagi–Sugeno systems of (angle, radius).

    Attributes
    ----------
    matrix
        ``"JT"`` or ``"BJinv"``.
    robot
        Name of the robot the map was made for (``"scara"``); the matrices are that arm's.
    source
        Free text: where the map comes from.
    workspace
        The region the map is meant for.
    elements
        ``(row, column)`` (1-based) → the element's system; its input names are a subset of
        :data:`MAP_INPUTS`.

    Notes
    -----
    :meth:`evaluate` uses a function generated once at construction
    (:func:`hil.fuzzy.takagi_sugeno.compile_systems`, strategy ``"auto"``), which evaluates the
    four elements in one call; :meth:`evaluator` returns that function itself.
    """

    matrix: str
    robot: str
    source: str
    workspace: Workspace
    elements: Mapping[tuple[int, int], TakagiSugeno]
    _evaluate: Callable[[float, float], Matrix2] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.matrix not in MATRIX_KINDS:
            raise ValueError(f"matrix must be one of {', '.join(MATRIX_KINDS)}; got {self.matrix!r}")
        if not self.robot.strip():
            raise ValueError("robot must name the robot the map was made for, got an empty string")
        if set(self.elements) != set(ELEMENTS):
            raise ValueError(f"elements must be exactly {ELEMENTS}; got {sorted(self.elements)}")
        object.__setattr__(self, "elements", {key: self.elements[key] for key in ELEMENTS})
        for key, ts in self.elements.items():
            names = [inp.name for inp in ts.inputs]
            if not set(names) <= set(MAP_INPUTS) or len(set(names)) != len(names):
                raise ValueError(f"element {key}: inputs must be distinct names from {MAP_INPUTS}, got {names}")
        object.__setattr__(self, "_evaluate", self.compile())

    def compile(self, strategy: str = "auto") -> Callable[[float, float], Matrix2]:
        """Generate ``f(angle_rad, radius_m) -> ((m11, m12), (m21, m22))``.

        Parameters
        ----------
        strategy
            ``"auto"``, ``"unrolled"`` or ``"piecewise"`` (see :mod:`hil.fuzzy.takagi_sugeno`).
        """
        systems = [self.elements[key] for key in ELEMENTS]  # load_map relies on this order
        variables = [[inp.name for inp in ts.inputs] for ts in systems]
        return compile_systems(
            systems, variables, MAP_INPUTS, "(({0}, {1}), ({2}, {3}))", strategy, ("angle_rad", "radius_m")
        )

    def evaluator(self) -> Callable[[float, float], Matrix2]:
        """The generated function behind :meth:`evaluate` (saves one call layer per cycle)."""
        return self._evaluate

    def evaluate(self, angle_rad: float, radius_m: float) -> Matrix2:
        """The mapped matrix at one position.

        Parameters
        ----------
        angle_rad
            ``atan2(y, x)`` of the measured end-effector position [rad].
        radius_m
            Its distance from the base axis [m].

        Returns
        -------
        ((m11, m12), (m21, m22))
            The matrix, in the units of the mapped quantity.

        Raises
        ------
        FuzzyDomainError
            When an element has no firing rule at this position.
        """
        return self._evaluate(angle_rad, radius_m)

    def evaluate_grid(self, angle_rad: ArrayLike, radius_m: ArrayLike) -> NDArray[np.float64]:
        """Vectorised :meth:`evaluate`.

        Parameters
        ----------
        angle_rad, radius_m
            Positions, broadcastable to a common shape ``S`` ([rad], [m]).

        Returns
        -------
        numpy.ndarray
            Shape ``S + (2, 2)``; ``out[..., i-1, j-1]`` is element (i, j).
        """
        angle, radius = np.broadcast_arrays(np.asarray(angle_rad, dtype=float), np.asarray(radius_m, dtype=float))
        by_name = {"angle": angle, "radius": radius}
        out = np.empty(angle.shape + (2, 2))
        for (i, j), ts in self.elements.items():
            out[..., i - 1, j - 1] = ts.evaluate_many([by_name[inp.name] for inp in ts.inputs])
        return out


# -- reading ----------------------------------------------------------------------------------


def _load_element(table: Table) -> TakagiSugeno:
    names = table.strings("inputs")
    if not names:
        raise table.error("inputs", "expected at least one input")
    for name in names:
        if name not in MAP_INPUTS:
            raise table.error("inputs", f"unknown input {name!r}; expected names from {', '.join(MAP_INPUTS)}")
    if len(set(names)) != len(names):
        raise table.error("inputs", f"inputs repeat: {list(names)}")
    order = table.integer("order")
    if order not in (0, 1):
        raise table.error("order", f"must be 0 or 1, got {order}")
    mf_table = table.table("mf")
    inputs = []
    for name in names:
        mf = mf_table.table(name)
        kind = mf.string("type", choices=tuple(KINDS))
        rows = mf.number_rows("params", width=KINDS[kind].n_params)
        for index, row in enumerate(rows):
            try:
                validate_params(kind, row)
            except MembershipParamError as error:
                raise mf.error(f"params[{index}]", str(error)) from None
        mf.finish()
        inputs.append(FuzzyInput(name, tuple(MembershipFunction(kind, row) for row in rows)))
    mf_table.finish()
    n_rules = math.prod(len(inp.mfs) for inp in inputs)
    width = 1 if order == 0 else len(inputs) + 1
    consequents = table.number_rows("consequents", width=width)
    if len(consequents) != n_rules:
        raise table.error(
            "consequents", f"expected {n_rules} rows (one per rule of the MF grid), got {len(consequents)}"
        )
    table.finish()
    return TakagiSugeno(tuple(inputs), order, consequents)


def load_map(path: str | Path) -> FuzzyMatrixMap:
    """Read and validate a map file.

    Parameters
    ----------
    path
        The TOML file (format in the module docstring).

    Raises
    ------
    ConfigError
        For any unreadable file or unknown, missing, mistyped or invalid key; the message names
        the file and the dotted key.
    """
    top = load_toml(path)
    matrix = top.string("matrix", choices=MATRIX_KINDS)
    robot = top.string("robot")
    if not robot.strip():
        raise top.error("robot", "must name the robot the map was made for, got an empty string")
    source = top.string("source")
    ws = top.table("workspace", optional=True)
    defaults = Workspace()
    bounds = {
        key: ws.number(key, getattr(defaults, key))
        for key in ("angle_min_rad", "angle_max_rad", "radius_min_m", "radius_max_m")
    }
    ws.finish()
    try:
        workspace = Workspace(**bounds)
    except ValueError as error:
        raise ConfigError(top.path, "workspace", str(error)) from None
    elements_table = top.table("elements")
    elements = {key: _load_element(elements_table.table(name)) for key, name in zip(ELEMENTS, ELEMENT_NAMES)}
    elements_table.finish()
    top.finish()
    try:
        return FuzzyMatrixMap(matrix, robot, source, workspace, elements)
    except GenerationError as error:  # validated parameters that still make a non-finite number
        key = elements_table.key_path(ELEMENT_NAMES[error.system])
        raise ConfigError(top.path, key, f"cannot generate the evaluator: {error.detail}") from None


# -- writing ----------------------------------------------------------------------------------


def _map_dict(fmap: FuzzyMatrixMap) -> dict[str, object]:
    ws = fmap.workspace
    elements: dict[str, object] = {}
    for key, name in zip(ELEMENTS, ELEMENT_NAMES):
        ts = fmap.elements[key]
        elements[name] = {
            "inputs": [inp.name for inp in ts.inputs],
            "order": ts.order,
            "consequents": [list(row) for row in ts.consequents],
            "mf": {
                inp.name: {
                    "type": _single_kind(inp, key),
                    "params": [list(mf.params) for mf in inp.mfs],
                }
                for inp in ts.inputs
            },
        }
    return {
        "matrix": fmap.matrix,
        "robot": fmap.robot,
        "source": fmap.source,
        "workspace": {
            "angle_min_rad": ws.angle_min_rad,
            "angle_max_rad": ws.angle_max_rad,
            "radius_min_m": ws.radius_min_m,
            "radius_max_m": ws.radius_max_m,
        },
        "elements": elements,
    }


def _single_kind(inp: FuzzyInput, key: tuple[int, int]) -> str:
    kinds = {mf.kind for mf in inp.mfs}
    if len(kinds) != 1:
        raise ValueError(f"element {key}, input {inp.name!r}: a map file needs one MF type per input, got {kinds}")
    return kinds.pop()


def dumps_map(fmap: FuzzyMatrixMap, comment: str | None = None) -> str:
    """The map file text of ``fmap``, optionally headed by ``comment`` (as ``#`` lines)."""
    header = "".join(f"# {line}".rstrip() + "\n" for line in comment.splitlines()) + "\n" if comment else ""
    return header + tomli_w.dumps(_map_dict(fmap), multiline_strings=False)


def write_map(path: str | Path, fmap: FuzzyMatrixMap, comment: str | None = None) -> None:
    """Write ``fmap`` to ``path`` in the map file format; :func:`load_map` reads it back equal."""
    Path(path).write_text(dumps_map(fmap, comment), encoding="utf-8")
