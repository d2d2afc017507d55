"""ANFIS hybrid learning of one Takagi–Sugeno system (Jang 1993; MATLAB's ``anfis``).

The systems fitted here are the ones of paper 000 Sec. 5: grid-partitioned inputs (every
combination of the inputs' membership functions is a rule, first input slowest), product AND,
weighted-average output, and constant (order 0) or linear (order 1) consequents::

    w_r  = Π_k μ_{k, j_k(r)}(x_k)                     firing strength of rule r
    y    = Σ_r w_r f_r / Σ_r w_r
    f_r  = r_r                                        (order 0)
    f_r  = Σ_k p_{r,k} x_k + r_r                      (order 1; row [p_1, …, p_n, r])

One epoch of hybrid learning:

1. with the premise (membership-function) parameters fixed, y is linear in the consequents, so
   they are solved for exactly by linear least squares over the training set;
2. with the consequents fixed, the premise parameters take one steepest-descent step on the
   squared error E = Σ (y − t)², using the analytic gradient. As in MATLAB's ``anfis`` the step
   has a fixed length κ (the gradient is normalised) and κ adapts: ×1.1 after four error
   reductions in a row, ×0.9 after two up-down alternations in a row. The step is taken in
   coordinates where each input's range is 1, so that an angle in rad and a radius in m move
   alike.

The parameters of the best epoch are kept. Premises stay valid: trimf ``a < b < c`` and gbellmf
``a > 0``, ``b > 0``; a step that would leave part of the workspace (trimf: each input's range
widened by 5 %) or a training point without any firing rule is refused and the step shortened.

numpy only (plus the fuzzy engine's data classes, for :meth:`TSModel.to_takagi_sugeno`); the
inputs are plain arrays, so this module knows nothing of robots or files.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from hil.fuzzy.takagi_sugeno import FuzzyInput, MembershipFunction, TakagiSugeno

__all__ = [
    "MF_TYPES",
    "AnfisOptions",
    "ElementSpec",
    "FitResult",
    "TSModel",
    "fit",
    "firing_strengths",
    "initial_premises",
    "membership",
    "membership_gradient",
    "solve_consequents",
]

FloatArray = NDArray[np.float64]

#: Membership-function types the fitter trains (MATLAB definitions, SEED_NOTES 000-8).
MF_TYPES = ("trimf", "gbellmf")

# Smallest trimf side and gbellmf half-width, as a fraction of the input's range, and the
# smallest gbellmf slope b. They keep the premises valid; they are far from any useful value.
_MIN_WIDTH_FRACTION = 1e-4
_MIN_GBELL_SLOPE = 1e-2
# A training point whose total firing strength falls below this has lost its rules.
_MIN_FIRING = 1e-12
# trimf supports must cover each input's range widened by this fraction on both sides.
_COVER_MARGIN_FRACTION = 0.05
# Shortenings of one refused premise step before the learning stops.
_MAX_REFUSALS = 30
# Relative eigenvalue cut-off of the consequent least squares (see _solve).
_GRAM_CUTOFF = 1e-13


# -- membership functions, vectorised over several functions at once ----------------------------


def membership(mf_type: str, params: FloatArray, x: FloatArray) -> FloatArray:
    """Grades of several membership functions of one input.

    Parameters
    ----------
    mf_type
        ``"trimf"`` or ``"gbellmf"``.
    params
        Shape (m, 3): one row ``[a, b, c]`` per function, MATLAB's order and unit of ``x``.
    x
        Shape (N,): input values.

    Returns
    -------
    numpy.ndarray
        Shape (m, N): grades in [0, 1].
    """
    return membership_gradient(mf_type, params, x, gradient=False)[0]


def membership_gradient(
    mf_type: str, params: FloatArray, x: FloatArray, *, gradient: bool = True
) -> tuple[FloatArray, FloatArray | None]:
    """Grades and their derivatives with respect to the parameters.

    Parameters
    ----------
    mf_type
        ``"trimf"`` or ``"gbellmf"``.
    params
        Shape (m, 3): rows ``[a, b, c]``.
    x
        Shape (N,): input values.
    gradient
        Whether to compute the derivatives.

    Returns
    -------
    grades : numpy.ndarray
        Shape (m, N).
    derivatives : numpy.ndarray or None
        Shape (m, 3, N): ∂μ/∂a, ∂μ/∂b, ∂μ/∂c (None unless ``gradient``). At the kinks of trimf
        the one-sided derivative of the side the point is counted on is used.
    """
    a, b, c = (params[:, i : i + 1] for i in range(3))
    xx = x[None, :]
    if mf_type == "gbellmf":
        d = (xx - c) / a
        with np.errstate(over="ignore", divide="ignore"):
            s = np.abs(d) ** (2.0 * b)
            mu = 1.0 / (1.0 + s)
        if not gradient:
            return mu, None
        k = mu * (1.0 - mu)  # = μ² s
        with np.errstate(divide="ignore", invalid="ignore"):
            dmu_da = 2.0 * b / a * k
            dmu_db = np.where(d != 0.0, -2.0 * np.log(np.abs(d)) * k, 0.0)
            dmu_dc = np.where(xx != c, 2.0 * b / (xx - c) * k, 0.0)
        return mu, np.stack([dmu_da, dmu_db, dmu_dc], axis=1)
    if mf_type == "trimf":
        # MATLAB trimf: 0 outside (a, c), linear sides, 1 at x == b; a degenerate side is a
        # vertical edge.
        with np.errstate(divide="ignore", invalid="ignore"):
            rise_w = b - a
            fall_w = c - b
            rising = (a < xx) & (xx < b)
            falling = (b < xx) & (xx < c)
            up = np.where(rising, (xx - a) / rise_w, 0.0)
            down = np.where(falling, (c - xx) / fall_w, 0.0)
        mu = up + down + (xx == b)
        if not gradient:
            return mu, None
        with np.errstate(divide="ignore", invalid="ignore"):
            dmu_da = np.where(rising, (xx - b) / rise_w**2, 0.0)
            dmu_db = np.where(rising, -(xx - a) / rise_w**2, 0.0) + np.where(falling, (c - xx) / fall_w**2, 0.0)
            dmu_dc = np.where(falling, (xx - b) / fall_w**2, 0.0)
        return mu, np.stack([dmu_da, dmu_db, dmu_dc], axis=1)
    raise ValueError(f"unknown membership function type {mf_type!r}; expected one of {', '.join(MF_TYPES)}")


def initial_premises(mf_type: str, n_mfs: int, lo: float, hi: float) -> FloatArray:
    """Evenly spread membership functions over [lo, hi], as MATLAB's ``genfis1`` does.

    trimf: apexes at ``linspace(lo, hi, n)``, feet at the neighbouring apexes (the outer feet
    one spacing beyond the range), so the grades sum to 1 everywhere in the range. gbellmf:
    centres at the same points, half-width a = half the spacing, slope b = 2. One function
    covers the range alone: a trimf with feet at lo and hi ± the range, or a wide bell.

    Parameters
    ----------
    mf_type
        ``"trimf"`` or ``"gbellmf"``.
    n_mfs
        Number of functions, ≥ 1.
    lo, hi
        The input's range, lo < hi.

    Returns
    -------
    numpy.ndarray
        Shape (n_mfs, 3): rows ``[a, b, c]``.
    """
    if n_mfs < 1:
        raise ValueError(f"need at least one membership function, got {n_mfs}")
    if not hi > lo:
        raise ValueError(f"empty input range [{lo}, {hi}]")
    span = hi - lo
    if n_mfs == 1:
        centres = np.array([0.5 * (lo + hi)])
        spacing = span
    else:
        centres = np.linspace(lo, hi, n_mfs)
        spacing = span / (n_mfs - 1)
    if mf_type == "trimf":
        return np.column_stack([centres - spacing, centres, centres + spacing])
    if mf_type == "gbellmf":
        return np.column_stack([np.full(n_mfs, spacing / 2.0), np.full(n_mfs, 2.0), centres])
    raise ValueError(f"unknown membership function type {mf_type!r}; expected one of {', '.join(MF_TYPES)}")


# -- the Takagi–Sugeno system ----------------------------------------------------------------------


def firing_strengths(mf_type: str, premises: Sequence[FloatArray], X: FloatArray) -> FloatArray:
    """Firing strengths of all rules (product AND, first input slowest).

    Parameters
    ----------
    mf_type
        ``"trimf"`` or ``"gbellmf"``.
    premises
        One (m_k, 3) parameter array per input.
    X
        Shape (N, n_inputs): input values, columns in the order of ``premises``.

    Returns
    -------
    numpy.ndarray
        Shape (R, N), R = Π m_k.
    """
    grades = [membership(mf_type, p, X[:, k]) for k, p in enumerate(premises)]
    return _outer(grades).reshape(-1, X.shape[0])


def _outer(grades: Sequence[FloatArray]) -> FloatArray:
    """Rule tensor (m_1, …, m_n, N) of the product of the inputs' grades."""
    n = len(grades)
    w = np.ones((1,) * n + (grades[0].shape[1],))
    for k, g in enumerate(grades):
        shape = [1] * n + [g.shape[1]]
        shape[k] = g.shape[0]
        w = w * g.reshape(shape)
    return w


def _rule_outputs(consequents: FloatArray, X: FloatArray) -> FloatArray:
    """f_r at every point, shape (R, N)."""
    n_in = X.shape[1]
    if consequents.shape[1] == 1:
        return np.repeat(consequents, X.shape[0], axis=1)
    return consequents[:, :n_in] @ X.T + consequents[:, n_in : n_in + 1]


def _design_matrix(normalized: FloatArray, X: FloatArray, order: int) -> FloatArray:
    """Columns of the consequent least squares, shape (N, R·(n_in + 1)) or (N, R).

    Column block of rule r: ``[w̄_r x_1, …, w̄_r x_n, w̄_r]`` (order 1) or ``[w̄_r]`` (order 0),
    so the solution reshapes row by row into the consequent rows.
    """
    if order == 0:
        return normalized.T.copy()
    regressors = np.column_stack([X, np.ones(X.shape[0])])  # (N, n_in + 1)
    return (normalized.T[:, :, None] * regressors[:, None, :]).reshape(X.shape[0], -1)


def solve_consequents(
    mf_type: str, premises: Sequence[FloatArray], X: FloatArray, t: FloatArray, order: int
) -> FloatArray:
    """Least-squares consequents for fixed premises (step 1 of hybrid learning).

    Parameters
    ----------
    mf_type
        ``"trimf"`` or ``"gbellmf"``.
    premises
        One (m_k, 3) parameter array per input.
    X
        Shape (N, n_inputs): training inputs.
    t
        Shape (N,): training targets.
    order
        0 (constant) or 1 (linear) consequents.

    Returns
    -------
    numpy.ndarray
        Shape (R, 1) for order 0, (R, n_inputs + 1) for order 1: rows ``[p_1, …, p_n, r]``.
    """
    w = firing_strengths(mf_type, premises, X)
    return _solve(w, X, t, order)


def _solve(w: FloatArray, X: FloatArray, t: FloatArray, order: int) -> FloatArray:
    total = w.sum(axis=0)
    normalized = w / np.maximum(total, _MIN_FIRING)
    A = _design_matrix(normalized, X, order)
    # Columns scaled to unit norm: rules that barely fire in the workspace have tiny columns (and,
    # as in Tables 7–10, huge coefficients). The normal equations of the scaled problem are
    # solved by eigendecomposition, dropping directions below 1e-13 of the largest eigenvalue
    # (singular values below ~3e-7 of the largest: a rule that never fires, or collinear ones);
    # a hundred times faster than an SVD of A, and the scaled problems here have condition
    # numbers of 1e3–1e4.
    norms = np.linalg.norm(A, axis=0)
    norms[norms == 0.0] = 1.0
    A /= norms
    eigenvalues, vectors = np.linalg.eigh(A.T @ A)
    keep = eigenvalues > _GRAM_CUTOFF * eigenvalues[-1]
    basis = vectors[:, keep]
    solution = basis @ ((basis.T @ (A.T @ t)) / eigenvalues[keep])
    width = 1 if order == 0 else X.shape[1] + 1
    return np.asarray(solution / norms).reshape(w.shape[0], width)


@dataclass(frozen=True, eq=False)
class TSModel:
    """A fitted Takagi–Sugeno system of one matrix element.

    Attributes
    ----------
    inputs
        Input names, e.g. ``("angle", "radius")``; columns of the input arrays in this order.
    mf_type
        ``"trimf"`` or ``"gbellmf"`` (all inputs alike).
    premises
        One (m_k, 3) array of ``[a, b, c]`` rows per input.
    consequents
        Shape (R, 1) (order 0) or (R, n_inputs + 1) (order 1, rows ``[p_1, …, p_n, r]``); rules
        in grid order, first input slowest.
    """

    inputs: tuple[str, ...]
    mf_type: str
    premises: tuple[FloatArray, ...]
    consequents: FloatArray

    @property
    def order(self) -> int:
        """0 for constant, 1 for linear consequents."""
        return 0 if self.consequents.shape[1] == 1 else 1

    @property
    def n_mfs(self) -> tuple[int, ...]:
        """Number of membership functions per input."""
        return tuple(p.shape[0] for p in self.premises)

    @property
    def spec(self) -> "ElementSpec":
        """The structure of this system."""
        return ElementSpec(self.inputs, self.mf_type, self.n_mfs, self.order)

    def evaluate(self, X: FloatArray) -> FloatArray:
        """Output at each row of ``X`` (shape (N, n_inputs)); returns shape (N,).

        Points where no rule fires give NaN.
        """
        X = np.atleast_2d(np.asarray(X, dtype=float))
        w = firing_strengths(self.mf_type, self.premises, X)
        total = w.sum(axis=0)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.asarray((w * _rule_outputs(self.consequents, X)).sum(axis=0) / total)

    def to_takagi_sugeno(self) -> TakagiSugeno:
        """The same system as a :class:`hil.fuzzy.takagi_sugeno.TakagiSugeno` (what map files hold)."""
        inputs = tuple(
            FuzzyInput(name, tuple(MembershipFunction(self.mf_type, tuple(map(float, row))) for row in params))
            for name, params in zip(self.inputs, self.premises)
        )
        return TakagiSugeno(inputs, self.order, tuple(tuple(map(float, row)) for row in self.consequents))

    @classmethod
    def from_takagi_sugeno(cls, ts: TakagiSugeno) -> "TSModel":
        """A fitter-side copy of a loaded system (all inputs must share one trimf/gbellmf type)."""
        kinds = {mf.kind for inp in ts.inputs for mf in inp.mfs}
        if len(kinds) != 1 or not kinds <= set(MF_TYPES):
            raise ValueError(f"the fitter handles one MF type of {', '.join(MF_TYPES)} per system, got {sorted(kinds)}")
        return cls(
            tuple(inp.name for inp in ts.inputs),
            kinds.pop(),
            tuple(np.array([mf.params for mf in inp.mfs], dtype=float) for inp in ts.inputs),
            np.array(ts.consequents, dtype=float),
        )


# -- hybrid learning ----------------------------------------------------------------------------


@dataclass(frozen=True)
class ElementSpec:
    """Structure of the system to fit for one matrix element.

    Attributes
    ----------
    inputs
        Input names (columns of the training inputs), e.g. ``("angle",)``.
    mf_type
        ``"trimf"`` or ``"gbellmf"``.
    n_mfs
        Number of membership functions per input.
    order
        Consequent order, 0 or 1.
    """

    inputs: tuple[str, ...]
    mf_type: str
    n_mfs: tuple[int, ...]
    order: int

    def __post_init__(self) -> None:
        object.__setattr__(self, "inputs", tuple(self.inputs))
        object.__setattr__(self, "n_mfs", tuple(int(n) for n in self.n_mfs))
        if self.mf_type not in MF_TYPES:
            raise ValueError(
                f"unknown membership function type {self.mf_type!r}; expected one of {', '.join(MF_TYPES)}"
            )
        if len(self.n_mfs) != len(self.inputs) or not self.inputs:
            raise ValueError(f"need one membership-function count per input, got {self.n_mfs} for {self.inputs}")
        if any(n < 1 for n in self.n_mfs):
            raise ValueError(f"membership-function counts must be at least 1, got {self.n_mfs}")
        if self.order not in (0, 1):
            raise ValueError(f"consequent order must be 0 or 1, got {self.order}")


@dataclass(frozen=True)
class AnfisOptions:
    """Settings of the hybrid learning (defaults: MATLAB ``anfis``'s step-size rules).

    Attributes
    ----------
    epochs
        Gradient steps on the premises; 0 gives the least-squares fit on the initial premises.
    initial_step
        Initial step length κ, in units of the inputs' ranges.
    step_increase
        Factor on κ after four error reductions in a row.
    step_decrease
        Factor on κ after two up-down alternations in a row (and after a refused step).
    target_rms
        Stop early once the training RMS error falls to this value (0: never).
    """

    epochs: int = 200
    initial_step: float = 0.01
    step_increase: float = 1.1
    step_decrease: float = 0.9
    target_rms: float = 0.0

    def __post_init__(self) -> None:
        if self.epochs < 0:
            raise ValueError(f"epochs must not be negative, got {self.epochs}")
        if not self.initial_step > 0.0:
            raise ValueError(f"initial step must be positive, got {self.initial_step}")
        if not (self.step_increase >= 1.0 and 0.0 < self.step_decrease < 1.0):
            raise ValueError("need step_increase >= 1 and 0 < step_decrease < 1")


@dataclass(frozen=True)
class FitResult:
    """Outcome of :func:`fit`.

    Attributes
    ----------
    model
        The system of the best epoch.
    rms_history
        Shape (epochs_run + 1,): training RMS error after the least-squares step of each epoch
        (entry 0: the initial premises), in the unit of the targets.
    best_epoch
        Index into ``rms_history`` of the kept model.
    """

    model: TSModel
    rms_history: FloatArray = field(repr=False)
    best_epoch: int

    @property
    def rms(self) -> float:
        """Training RMS error of the kept model."""
        return float(self.rms_history[self.best_epoch])


ProgressCallback = Callable[[int, float, float], None]
"""``progress(epoch, training_rms, step)`` called after every epoch."""


def fit(
    spec: ElementSpec,
    X: FloatArray,
    t: FloatArray,
    ranges: Sequence[tuple[float, float]],
    options: AnfisOptions = AnfisOptions(),
    progress: ProgressCallback | None = None,
) -> FitResult:
    """Fit one Takagi–Sugeno system by hybrid learning.

    Parameters
    ----------
    spec
        Structure: inputs, membership-function type and counts, consequent order.
    X
        Shape (N, n_inputs): training inputs, columns in the order of ``spec.inputs``.
    t
        Shape (N,): targets.
    ranges
        (lo, hi) of each input: where the initial membership functions are spread and the unit
        of the premise step.
    options
        Epochs and step-size rules.
    progress
        Called after every epoch with (epoch, training RMS, step length).

    Returns
    -------
    FitResult
        The best epoch's system and the error history.
    """
    X = np.asarray(X, dtype=float)
    t = np.asarray(t, dtype=float)
    if X.ndim != 2 or X.shape[1] != len(spec.inputs) or t.shape != (X.shape[0],):
        raise ValueError(f"need X of shape (N, {len(spec.inputs)}) and t of shape (N,), got {X.shape} and {t.shape}")
    if len(ranges) != len(spec.inputs):
        raise ValueError(f"need one range per input, got {len(ranges)}")
    spans = np.array([hi - lo for lo, hi in ranges], dtype=float)
    premises = [initial_premises(spec.mf_type, n, lo, hi) for n, (lo, hi) in zip(spec.n_mfs, ranges)]
    # Unit of each parameter for the step: the input's range, except the dimensionless bell slope.
    units = [np.tile([s, 1.0 if spec.mf_type == "gbellmf" else s, s], (n, 1)) for s, n in zip(spans, spec.n_mfs)]

    step = options.initial_step
    history: list[float] = []
    best: tuple[float, list[FloatArray], FloatArray] | None = None
    for epoch in range(options.epochs + 1):
        rms, consequents, gradient = _epoch(spec, premises, X, t)
        history.append(rms)
        if best is None or rms < best[0]:
            best = (rms, [p.copy() for p in premises], consequents)
        if epoch > 0:
            step = _adapt_step(history, step, options)
        if progress is not None:
            progress(epoch, rms, step)
        if epoch == options.epochs or rms <= options.target_rms:
            break
        # The step in range-normalised coordinates θ' = θ / unit, of length κ along −∇E.
        scaled = [g * u for g, u in zip(gradient, units)]
        norm = float(np.sqrt(sum(np.sum(g**2) for g in scaled)))
        if not np.isfinite(norm) or norm == 0.0:
            break
        # A step that would leave part of the workspace without a firing rule is refused and
        # shortened (see _covered).
        for _ in range(_MAX_REFUSALS):
            candidate = [
                _constrain(spec.mf_type, p - step * g / norm * u, s)
                for p, g, u, s in zip(premises, scaled, units, spans)
            ]
            if _covered(spec.mf_type, candidate, ranges, X):
                premises = candidate
                break
            step *= options.step_decrease
        else:
            break
    assert best is not None
    model = TSModel(tuple(spec.inputs), spec.mf_type, tuple(best[1]), best[2])
    history_array = np.array(history)
    return FitResult(model, history_array, int(np.argmin(history_array)))


def _epoch(
    spec: ElementSpec, premises: Sequence[FloatArray], X: FloatArray, t: FloatArray
) -> tuple[float, FloatArray, list[FloatArray]]:
    """One forward pass: least-squares consequents, RMS error and ∂E/∂premises (E = Σ (y − t)²).

    The consequents are optimal for these premises, so ∂E/∂premises at fixed consequents is also
    the gradient of the error after the least-squares step.
    """
    grades, derivs = zip(*(membership_gradient(spec.mf_type, p, X[:, k]) for k, p in enumerate(premises)))
    tensor = _outer(grades)
    w = tensor.reshape(-1, X.shape[0])
    consequents = _solve(w, X, t, spec.order)
    total = w.sum(axis=0)
    f = _rule_outputs(consequents, X)
    y = (w * f).sum(axis=0) / total
    error = y - t
    rms = float(np.sqrt(np.mean(error**2)))
    # y = Σ w_r f_r / Σ w_r, so ∂y/∂w_r = (f_r − y) / W, and w_r = Π_k μ_k.
    g_rule = ((f - y) / total * (2.0 * error)).reshape(tensor.shape)
    gradient = [np.einsum("jn,jpn->jp", _partial(g_rule, grades, k), derivs[k]) for k in range(len(premises))]
    return rms, consequents, gradient


def _partial(g_rule: FloatArray, grades: Sequence[FloatArray], k: int) -> FloatArray:
    """Σ over rules using MF j of input k of g_r · Π_{m≠k} μ_m: shape (m_k, N)."""
    n = len(grades)
    acc = g_rule
    for m, g in enumerate(grades):
        if m == k:
            continue
        shape = [1] * n + [g.shape[1]]
        shape[m] = g.shape[0]
        acc = acc * g.reshape(shape)
    axes = tuple(m for m in range(n) if m != k)
    return acc.sum(axis=axes) if axes else acc


def _covered(
    mf_type: str, premises: Sequence[FloatArray], ranges: Sequence[tuple[float, float]], X: FloatArray
) -> bool:
    """Whether some rule fires everywhere the map will be used.

    With grid rules the total firing strength factorises, Σ_r w_r = Π_k Σ_j μ_kj(x_k), so it is
    positive iff every input is covered by the supports of its membership functions. For trimf
    the open supports (a, c) must cover the input's range widened by 5 % on each side (a map is
    evaluated at *measured* positions, which can stray just outside the workspace); gbellmf
    never vanishes, so there only the training points are checked against underflow.
    """
    if mf_type == "trimf":
        for params, (lo, hi) in zip(premises, ranges):
            margin = _COVER_MARGIN_FRACTION * (hi - lo)
            point, end = lo - margin, hi + margin
            while point <= end:  # sweep: jump to the farthest right foot among supports holding point
                feet = params[(params[:, 0] < point) & (point < params[:, 2]), 2]
                if feet.size == 0:
                    return False
                point = float(feet.max())
    return bool(firing_strengths(mf_type, premises, X).sum(axis=0).min() > _MIN_FIRING)


def _constrain(mf_type: str, params: FloatArray, span: float) -> FloatArray:
    """Project premises back to valid ones: trimf a < b < c, gbellmf a > 0 and b > 0."""
    out = params.copy()
    gap = _MIN_WIDTH_FRACTION * span
    if mf_type == "trimf":
        out[:, 0] = np.minimum(out[:, 0], out[:, 1] - gap)
        out[:, 2] = np.maximum(out[:, 2], out[:, 1] + gap)
    else:
        out[:, 0] = np.maximum(np.abs(out[:, 0]), gap)
        out[:, 1] = np.maximum(out[:, 1], _MIN_GBELL_SLOPE)
    return out


def _adapt_step(history: Sequence[float], step: float, options: AnfisOptions) -> float:
    """MATLAB ``anfis`` step-size rules, applied once per epoch from the error history."""
    if len(history) >= 5 and all(history[-i] < history[-i - 1] for i in range(1, 5)):
        return step * options.step_increase
    if len(history) >= 5:
        d = np.diff(history[-5:])
        # down, up, down, up (or up, down, up, down): two alternations in a row
        if all(d[i] * d[i + 1] < 0 for i in range(3)):
            return step * options.step_decrease
    return step
