"""ANFIS hybrid learning: membership gradients, the least-squares step, recovery, constraints."""

from __future__ import annotations

import numpy as np
import pytest

from hil.fitting import anfis
from hil.fitting.anfis import AnfisOptions, ElementSpec, TSModel, fit, initial_premises, membership_gradient
from hil.fuzzy.membership import KINDS

RANGES = [(0.0, 1.0), (-1.0, 2.0)]


def _inputs(n_u: int = 31, n_v: int = 23) -> np.ndarray:
    u, v = np.meshgrid(np.linspace(*RANGES[0], n_u), np.linspace(*RANGES[1], n_v), indexing="ij")
    return np.column_stack([u.ravel(), v.ravel()])


def _random_system(mf: str, order: int, seed: int, n_mfs: tuple[int, int] = (2, 3)) -> TSModel:
    """A small TS system whose premises are the evenly spread ones, perturbed."""
    rng = np.random.default_rng(seed)
    premises = []
    for n, (lo, hi) in zip(n_mfs, RANGES):
        p = initial_premises(mf, n, lo, hi)
        span = hi - lo
        if mf == "gbellmf":
            p[:, 0] *= 1.0 + 0.2 * rng.uniform(-1, 1, n)
            p[:, 1] += rng.uniform(-0.3, 0.3, n)
            p[:, 2] += 0.1 * span * rng.uniform(-1, 1, n)
        else:
            p = np.sort(p + 0.05 * span * rng.uniform(-1, 1, p.shape), axis=1)
        premises.append(p)
    n_rules = n_mfs[0] * n_mfs[1]
    consequents = rng.normal(size=(n_rules, 3 if order else 1))
    return TSModel(("u", "v"), mf, tuple(premises), consequents)


@pytest.mark.parametrize("mf", ["trimf", "gbellmf"])
def test_membership_values_match_the_fuzzy_engine(mf: str) -> None:
    params = initial_premises(mf, 3, 0.0, 1.0) + np.array([0.01, 0.1, -0.02])
    x = np.linspace(-0.7, 1.7, 301)
    grades = anfis.membership(mf, params, x)
    for row, g in zip(params, grades):
        np.testing.assert_allclose(g, KINDS[mf].array(x, row), rtol=0, atol=1e-15)


@pytest.mark.parametrize("mf", ["trimf", "gbellmf"])
def test_membership_gradient_matches_finite_differences(mf: str) -> None:
    params = (
        np.array([[0.2, 0.45, 0.9], [0.1, 0.5, 0.7]]) if mf == "trimf" else np.array([[0.3, 1.7, 0.4], [0.2, 2.5, 0.8]])
    )
    x = np.linspace(0.0123, 0.9871, 53)
    assert np.min(np.abs(x[:, None] - params.ravel()[None, :])) > 1e-4  # away from the trimf kinks
    _, derivative = membership_gradient(mf, params, x)
    assert derivative is not None
    h = 1e-6
    for j in range(params.shape[0]):
        for p in range(3):
            plus, minus = params.copy(), params.copy()
            plus[j, p] += h
            minus[j, p] -= h
            numeric = (anfis.membership(mf, plus, x)[j] - anfis.membership(mf, minus, x)[j]) / (2 * h)
            np.testing.assert_allclose(derivative[j, p], numeric, atol=1e-6)


def test_initial_premises_are_genfis1s() -> None:
    tri = initial_premises("trimf", 3, 0.0, np.pi / 2)
    np.testing.assert_allclose(
        tri, [[-np.pi / 4, 0, np.pi / 4], [0, np.pi / 4, np.pi / 2], [np.pi / 4, np.pi / 2, 3 * np.pi / 4]]
    )
    x = np.linspace(0.0, np.pi / 2, 101)
    np.testing.assert_allclose(anfis.membership("trimf", tri, x).sum(axis=0), 1.0)
    bell = initial_premises("gbellmf", 3, 0.295, 0.495)
    np.testing.assert_allclose(bell, [[0.05, 2, 0.295], [0.05, 2, 0.395], [0.05, 2, 0.495]])


@pytest.mark.parametrize("mf", ["trimf", "gbellmf"])
@pytest.mark.parametrize("order", [0, 1])
def test_least_squares_step_is_exact_for_the_right_premises(mf: str, order: int) -> None:
    truth = _random_system(mf, order, seed=3)
    X = _inputs()
    t = truth.evaluate(X)
    consequents = anfis.solve_consequents(mf, truth.premises, X, t, order)
    np.testing.assert_allclose(consequents, truth.consequents, atol=1e-8)
    fitted = TSModel(truth.inputs, mf, truth.premises, consequents)
    assert float(np.sqrt(np.mean((fitted.evaluate(X) - t) ** 2))) < 1e-10


@pytest.mark.parametrize("mf", ["trimf", "gbellmf"])
def test_least_squares_one_input_linear(mf: str) -> None:
    x = np.linspace(0.0, 1.0, 50)[:, None]
    premises = (initial_premises(mf, 3, 0.0, 1.0),)
    truth = TSModel(("u",), mf, premises, np.array([[1.0, -2.0], [0.5, 0.0], [-3.0, 1.0]]))
    consequents = anfis.solve_consequents(mf, premises, x, truth.evaluate(x), 1)
    fitted = TSModel(("u",), mf, premises, consequents)
    # Evenly spread trimf sum to 1, so with linear consequents one direction of the consequents
    # is invisible in the output (rank 5 of 6): the outputs are exact, the coefficients need not be.
    np.testing.assert_allclose(fitted.evaluate(x), truth.evaluate(x), atol=1e-10)
    if mf == "gbellmf":
        np.testing.assert_allclose(consequents, truth.consequents, atol=1e-8)


def test_premise_gradient_matches_finite_differences_of_the_error() -> None:
    spec = ElementSpec(("u", "v"), "gbellmf", (2, 3), 1)
    X = _inputs()
    t = np.sin(3 * X[:, 0]) * X[:, 1] ** 2
    premises = [initial_premises("gbellmf", n, lo, hi) for n, (lo, hi) in zip(spec.n_mfs, RANGES)]
    _, consequents, gradient = anfis._epoch(spec, premises, X, t)

    def error(ps: list[np.ndarray]) -> float:
        model = TSModel(spec.inputs, spec.mf_type, tuple(ps), consequents)
        return float(np.sum((model.evaluate(X) - t) ** 2))

    h = 1e-6
    for k in range(2):
        for j in range(spec.n_mfs[k]):
            for p in range(3):
                plus = [q.copy() for q in premises]
                minus = [q.copy() for q in premises]
                plus[k][j, p] += h
                minus[k][j, p] -= h
                numeric = (error(plus) - error(minus)) / (2 * h)
                assert gradient[k][j, p] == pytest.approx(numeric, rel=1e-5, abs=1e-6)


@pytest.mark.parametrize(("mf", "order"), [("trimf", 0), ("trimf", 1), ("gbellmf", 0), ("gbellmf", 1)])
def test_fit_recovers_a_random_ts_system(mf: str, order: int) -> None:
    truth = _random_system(mf, order, seed=1)
    X = _inputs()
    t = truth.evaluate(X)
    result = fit(ElementSpec(("u", "v"), mf, (2, 3), order), X, t, RANGES, AnfisOptions(epochs=300))
    assert result.rms_history[0] > 5e-3 * t.std()  # the evenly spread start is not the answer …
    assert result.rms < 1e-2 * t.std()  # … but learning gets close to zero error
    assert result.rms < 0.1 * result.rms_history[0]


def test_best_epoch_is_kept() -> None:
    truth = _random_system("gbellmf", 1, seed=2)
    X = _inputs()
    t = truth.evaluate(X)
    # A far too large step makes the error jump about; the best epoch must still be returned.
    result = fit(ElementSpec(("u", "v"), "gbellmf", (2, 3), 1), X, t, RANGES, AnfisOptions(epochs=30, initial_step=0.5))
    assert result.best_epoch == int(np.argmin(result.rms_history))
    assert result.rms == pytest.approx(float(np.sqrt(np.mean((result.model.evaluate(X) - t) ** 2))), rel=1e-9)


@pytest.mark.parametrize("mf", ["trimf", "gbellmf"])
@pytest.mark.parametrize("seed", range(4))
def test_premise_constraints_hold_after_training(mf: str, seed: int) -> None:
    rng = np.random.default_rng(seed)
    X = _inputs(17, 13)
    t = rng.normal(size=X.shape[0])  # noise: the premises get pushed around hard
    result = fit(ElementSpec(("u", "v"), mf, (3, 2), 1), X, t, RANGES, AnfisOptions(epochs=60, initial_step=0.3))
    for params in result.model.premises:
        a, b, c = params.T
        if mf == "trimf":
            assert np.all(a < b) and np.all(b < c)
        else:
            assert np.all(a > 0) and np.all(b > 0)
        for row in params:
            KINDS[mf].validate(list(row))
    w = anfis.firing_strengths(mf, result.model.premises, X)
    assert w.sum(axis=0).min() > 0.0
    assert np.all(np.isfinite(result.model.evaluate(X)))


def test_step_size_rules() -> None:
    options = AnfisOptions()
    assert anfis._adapt_step([5, 4, 3, 2, 1], 1.0, options) == pytest.approx(1.1)
    assert anfis._adapt_step([5, 4, 5, 4, 5], 1.0, options) == pytest.approx(0.9)
    assert anfis._adapt_step([5, 4, 3, 3.5, 3], 1.0, options) == 1.0


@pytest.mark.parametrize(
    "kwargs",
    [
        {"inputs": ("u",), "mf_type": "trapmf", "n_mfs": (2,), "order": 0},
        {"inputs": ("u", "v"), "mf_type": "trimf", "n_mfs": (2,), "order": 0},
        {"inputs": ("u",), "mf_type": "trimf", "n_mfs": (0,), "order": 0},
        {"inputs": ("u",), "mf_type": "trimf", "n_mfs": (2,), "order": 2},
    ],
)
def test_bad_specs_are_refused(kwargs: dict[str, object]) -> None:
    with pytest.raises(ValueError):
        ElementSpec(**kwargs)  # type: ignore[arg-type]


def test_round_trip_through_the_fuzzy_engine() -> None:
    model = _random_system("gbellmf", 1, seed=5)
    ts = model.to_takagi_sugeno()
    X = _inputs()
    np.testing.assert_allclose(ts.evaluate_many([X[:, 0], X[:, 1]]), model.evaluate(X), rtol=1e-13, atol=1e-13)
    back = TSModel.from_takagi_sugeno(ts)
    assert back.spec == model.spec
    np.testing.assert_array_equal(back.consequents, model.consequents)
