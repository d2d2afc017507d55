"""The genetic search: pymoo's GA (one objective) or NSGA-II (several: a Pareto front), driven by
ask-and-tell so that each generation's whole population is evaluated as one batch by an
:class:`~hil.tune.executors.Executor`.

Why pymoo (not DEAP): its ask-and-tell interface hands out a generation as one array, which is
what a vectorised simulator and a Dask cluster want; NSGA-II and a real-coded GA (SBX crossover,
polynomial mutation, bounds kept) come ready; the random state is a numpy ``Generator`` held by
the algorithm object, so a seed gives the same run and a pickled algorithm resumes it exactly.

Checkpoint: after every generation, the algorithm (with its random state), the history and the
run's setup go to one file (cloudpickle, replaced atomically). Resuming checks that the setup is
the same and carries on; the result equals that of an uninterrupted run. A checkpoint is a
pickle: resume only from files this tool wrote.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from hil.tune.evaluate import EvalSpec
from hil.tune.executors import Executor
from hil.tune.objectives import PENALTY, objective_values

#: Format of the checkpoint's dict (bumped when its content changes).
CHECKPOINT_FORMAT = 1
#: Failures kept for the report (values and reason), of all generations together.
KEPT_FAILURES = 10


class CheckpointError(ValueError):
    """A checkpoint that cannot be resumed (unreadable, or of another setup)."""


@dataclass
class Generation:
    """One generation of the history.

    Attributes
    ----------
    index
        1 for the initial population.
    evaluations
        Runs so far, this generation included.
    best
        Best value so far of each objective (each minimised on its own).
    median
        Median of each objective over this generation's members that ran.
    failed
        Members of this generation that could not be built or whose run stopped.
    """

    index: int
    evaluations: int
    best: list[float]
    median: list[float]
    failed: int


@dataclass
class SearchState:
    """What the checkpoint holds (the algorithm apart)."""

    setup: dict[str, Any]
    history: list[Generation] = field(default_factory=list)
    evaluated_x: list[list[float]] = field(default_factory=list)
    evaluated_f: list[list[float]] = field(default_factory=list)
    failures: list[dict[str, Any]] = field(default_factory=list)


@dataclass
class SearchResult:
    """The outcome.

    Attributes
    ----------
    x, f
        (K, n_var) and (K, n_obj): the best member (K = 1) for one objective, the Pareto front
        for several (sorted by the first objective).
    state
        History, every evaluated member, failures.
    """

    x: np.ndarray
    f: np.ndarray
    state: SearchState


def make_algorithm(n_obj: int, population: int) -> Any:
    """GA for one objective, NSGA-II for more (both pymoo's defaults: SBX crossover, polynomial
    mutation, tournament selection; duplicates eliminated)."""
    if n_obj == 1:
        from pymoo.algorithms.soo.nonconvex.ga import GA

        return GA(pop_size=population, eliminate_duplicates=True)
    from pymoo.algorithms.moo.nsga2 import NSGA2

    return NSGA2(pop_size=population, eliminate_duplicates=True)


def start(spec: EvalSpec, n_obj: int, population: int, seed: int, setup: dict[str, Any]) -> tuple[Any, SearchState]:
    """A fresh algorithm on the space of ``spec``, seeded."""
    from pymoo.core.problem import Problem
    from pymoo.core.termination import NoTermination

    problem = Problem(
        n_var=len(spec.space.parameters), n_obj=n_obj, xl=np.array(spec.space.lower), xu=np.array(spec.space.upper)
    )
    algorithm = make_algorithm(n_obj, population)
    algorithm.setup(problem, termination=NoTermination(), seed=seed, verbose=False)
    return algorithm, SearchState(setup=setup)


def resume(path: Path, setup: dict[str, Any]) -> tuple[Any, SearchState]:
    """The algorithm and state of a checkpoint, after checking it is of ``setup``.

    Raises
    ------
    CheckpointError
        Unreadable file, another format, or a setup that differs (the message names the first
        differing item).
    """
    import cloudpickle

    try:
        with open(path, "rb") as handle:
            saved = cloudpickle.load(handle)
    except (OSError, EOFError, ValueError, TypeError, AttributeError, ImportError) as error:
        raise CheckpointError(f"--resume {path}: not a hil tune checkpoint ({type(error).__name__}: {error})") from None
    except Exception as error:  # noqa: BLE001 - any unpickling failure is a bad file
        raise CheckpointError(f"--resume {path}: not a hil tune checkpoint ({type(error).__name__})") from None
    if not isinstance(saved, dict) or saved.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"--resume {path}: not a hil tune checkpoint of format {CHECKPOINT_FORMAT}")
    state: SearchState = saved["state"]
    for key in setup:
        if state.setup.get(key) != setup[key]:
            raise CheckpointError(
                f"--resume {path}: the checkpoint is of another run: {key} was {state.setup.get(key)!r}, "
                f"now {setup[key]!r}"
            )
    return saved["algorithm"], state


def save(path: Path, algorithm: Any, state: SearchState) -> None:
    """Write the checkpoint (to a temporary file first, then replace: never half a file)."""
    import cloudpickle

    temporary = path.with_name(path.name + ".tmp")
    with open(temporary, "wb") as handle:
        cloudpickle.dump({"format": CHECKPOINT_FORMAT, "algorithm": algorithm, "state": state}, handle)
    os.replace(temporary, path)


def run(
    algorithm: Any,
    state: SearchState,
    spec: EvalSpec,
    objectives: tuple[str, ...],
    executor: Executor,
    generations: int,
    checkpoint: Path | None,
    progress: Callable[[Generation], None],
) -> SearchResult:
    """Advance the search to ``generations`` generations (from where ``state`` is).

    Parameters
    ----------
    algorithm, state
        From :func:`start` or :func:`resume`.
    spec
        The evaluation setting.
    objectives
        Objective names, in order.
    executor
        Evaluates each generation.
    generations
        Total generations (the initial population is the first).
    checkpoint
        Where to save after each generation (None: nowhere).
    progress
        Called after each generation.
    """
    space_kind = _space_kind(spec)
    while len(state.history) < generations:
        population = algorithm.ask()
        x = population.get("X")
        results = executor.evaluate(spec, x.tolist())
        f = np.array([objective_values(r, objectives, space_kind) for r in results], dtype=float)
        population.set("F", f)
        algorithm.tell(infills=population)
        generation = _record(state, x, f, results)
        if checkpoint is not None:
            save(checkpoint, algorithm, state)
        progress(generation)
    return _result(algorithm, state)


def _space_kind(spec: EvalSpec) -> str:
    from hil.control.registry import LAWS

    return LAWS[str(spec.controller_document["law"])][1]


def _record(state: SearchState, x: np.ndarray, f: np.ndarray, results: list[dict[str, Any]]) -> Generation:
    failed = [i for i, r in enumerate(results) if "error" in r]
    for i in failed[: max(0, KEPT_FAILURES - len(state.failures))]:
        state.failures.append(
            {"generation": len(state.history) + 1, "values": x[i].tolist(), "error": results[i]["error"]}
        )
    state.evaluated_x.extend(x.tolist())
    state.evaluated_f.extend(f.tolist())
    everything = np.array(state.evaluated_f)
    ran = f[f[:, 0] < PENALTY] if len(f) else f
    generation = Generation(
        index=len(state.history) + 1,
        evaluations=len(state.evaluated_f),
        best=[float(v) for v in everything.min(axis=0)],
        median=[float(v) for v in np.median(ran, axis=0)] if len(ran) else [math.nan] * f.shape[1],
        failed=len(failed),
    )
    state.history.append(generation)
    return generation


def _result(algorithm: Any, state: SearchState) -> SearchResult:
    found = algorithm.result()
    x = np.atleast_2d(np.asarray(found.X, dtype=float))
    f = np.atleast_2d(np.asarray(found.F, dtype=float))
    order = np.lexsort(f.T[::-1])
    return SearchResult(x=x[order], f=f[order], state=state)


def compromise(f: np.ndarray) -> int:
    """Index of the front member nearest the ideal point, each objective scaled to [0, 1] over the
    front (the one written as the tuned controller when there are several objectives)."""
    low, high = f.min(axis=0), f.max(axis=0)
    span = np.where(high > low, high - low, 1.0)
    return int(np.argmin(np.linalg.norm((f - low) / span, axis=1)))
