"""Fitting fuzzy maps of Jᵀ and B·J⁻¹ (paper 000 Sec. 5) and measuring how good they are.

:mod:`hil.fitting.anfis`
    ANFIS hybrid learning of one Takagi–Sugeno system (numpy only).
:mod:`hil.fitting.workspace`
    The polar workspace, point sets (the 5 mm Cartesian grid, polar grids, random points) and
    the exact matrices from a robot model.
:mod:`hil.fitting.quality`
    The paper's "quadratic error" (RMS per element on the Cartesian grid), ‖Ψ1‖, ‖Ψ2‖ of Sec. 4
    and the figures of Tables 2–4.

This module ties them together: :func:`fit_matrix` fits the four elements of one matrix and
:func:`to_fuzzy_map` turns the result into the :class:`~hil.fuzzy.maps.FuzzyMatrixMap` the
controllers load.
"""

from __future__ import annotations

from typing import Callable, Mapping

import numpy as np
from numpy.typing import NDArray

from hil.fitting.anfis import AnfisOptions, ElementSpec, FitResult, TSModel, fit
from hil.fitting.workspace import inputs_of, range_of
from hil.fuzzy.maps import ELEMENT_NAMES, ELEMENTS, MATRIX_KINDS, FuzzyMatrixMap, Workspace

__all__ = ["ElementProgress", "fit_matrix", "mapped_values", "to_fuzzy_map"]

ElementProgress = Callable[[str, int, float, float], None]
"""``progress(element, epoch, training_rms, step)``, element ``"11"`` … ``"22"``."""


def fit_matrix(
    specs: Mapping[str, ElementSpec],
    x: NDArray[np.float64],
    y: NDArray[np.float64],
    targets: NDArray[np.float64],
    workspace: Workspace,
    options: AnfisOptions = AnfisOptions(),
    progress: ElementProgress | None = None,
) -> dict[str, FitResult]:
    """Fit every element of a 2×2 matrix over a training set.

    Parameters
    ----------
    specs
        Element (``"11"`` … ``"22"``) → structure of its system.
    x, y
        Shape (N,): training positions [m].
    targets
        Shape (N, 2, 2): the exact matrix at the training positions.
    workspace
        Where the initial membership functions are spread (the inputs' ranges).
    options
        Hybrid-learning settings.
    progress
        Called after every epoch of every element.

    Returns
    -------
    dict
        Element → fit result, in element order.
    """
    targets = np.asarray(targets, dtype=float).reshape(-1, 4)
    results: dict[str, FitResult] = {}
    for index, element in enumerate(ELEMENT_NAMES):
        spec = specs[element]
        X = inputs_of(x, y, spec.inputs)
        ranges = [range_of(workspace, name) for name in spec.inputs]
        callback = None
        if progress is not None:
            callback = (lambda e: lambda epoch, rms, step: progress(e, epoch, rms, step))(element)
        results[element] = fit(spec, X, targets[:, index], ranges, options, callback)
    return results


def mapped_values(models: Mapping[str, TSModel], x: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.float64]:
    """The fitter's own prediction of the matrix at positions [m]; shape (N, 2, 2)."""
    columns = [models[element].evaluate(inputs_of(x, y, models[element].inputs)) for element in ELEMENT_NAMES]
    return np.stack(columns, axis=1).reshape(-1, 2, 2)


def to_fuzzy_map(
    matrix: str, robot: str, models: Mapping[str, TSModel], workspace: Workspace, source: str
) -> FuzzyMatrixMap:
    """The map file content of four fitted element systems.

    Parameters
    ----------
    matrix
        ``"JT"`` or ``"BJinv"``.
    robot
        Name of the robot whose matrices were fitted (the file's ``robot`` key).
    models
        Element → fitted system.
    workspace
        The region fitted on (written as the file's ``[workspace]``).
    source
        Free text for the file's ``source`` key.
    """
    if matrix not in MATRIX_KINDS:
        raise ValueError(f"unknown matrix {matrix!r}; expected one of {', '.join(MATRIX_KINDS)}")
    elements = {key: models[name].to_takagi_sugeno() for key, name in zip(ELEMENTS, ELEMENT_NAMES)}
    return FuzzyMatrixMap(matrix, robot, source, workspace, elements)
