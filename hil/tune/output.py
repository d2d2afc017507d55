"""What ``hil tune`` leaves behind: the tuned controller file, the convergence figure and (for
several objectives) the Pareto-front figure."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import numpy as np

from hil.tune.objectives import PENALTY
from hil.tune.search import Generation


def controller_toml(document: dict[str, Any], name: str, provenance: Sequence[str]) -> str:
    """A controller file: ``document`` renamed ``name``, its provenance as a leading comment.

    Parameters
    ----------
    document
        The candidate's controller document (base file with the tuned keys overridden).
    name
        The ``name`` key of the new file.
    provenance
        Comment lines (without ``#``): command line, seed, what was tuned, the figures reached.
    """
    import tomli_w

    renamed = {"name": name, **{k: v for k, v in document.items() if k != "name"}}
    header = "".join(f"# {line}\n" if line else "#\n" for line in provenance)
    return header + "\n" + tomli_w.dumps(renamed)


def plot_convergence(
    history: Sequence[Generation], names: Sequence[str], units: Sequence[str], path: Path, title: str
) -> Path:
    """Best-so-far and generation median of each objective against the generation (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(len(names), 1, figsize=(7, 2.6 * len(names)), squeeze=False, sharex=True)
    generations = [g.index for g in history]
    for k, (name, unit) in enumerate(zip(names, units)):
        axis = axes[k][0]
        best = [g.best[k] if g.best[k] < PENALTY else np.nan for g in history]
        median = [g.median[k] for g in history]
        axis.plot(generations, best, marker="o", label="best so far")
        axis.plot(generations, median, linestyle="--", label="generation median")
        axis.set_ylabel(f"{name} [{unit}]")
        axis.grid(True, alpha=0.3)
        axis.legend(loc="upper right", fontsize=8)
    axes[-1][0].set_xlabel("generation")
    figure.suptitle(title, fontsize=9)
    figure.tight_layout()
    figure.savefig(path, dpi=100)
    plt.close(figure)
    return path


def plot_front(
    evaluated_f: np.ndarray,
    front_f: np.ndarray,
    chosen: int,
    names: Sequence[str],
    units: Sequence[str],
    path: Path,
    title: str,
) -> Path:
    """Every evaluated member and the Pareto front in the plane of the first two objectives (PNG);
    the member written as the tuned controller is marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ran = evaluated_f[np.all(evaluated_f < PENALTY, axis=1)]
    figure, axis = plt.subplots(figsize=(6, 4.5))
    axis.scatter(ran[:, 0], ran[:, 1], s=8, color="0.75", label="evaluated")
    axis.scatter(front_f[:, 0], front_f[:, 1], s=20, color="C0", label="Pareto front")
    axis.scatter(front_f[chosen, 0], front_f[chosen, 1], s=90, marker="*", color="C3", label="written")
    axis.set_xlabel(f"{names[0]} [{units[0]}]")
    axis.set_ylabel(f"{names[1]} [{units[1]}]")
    axis.grid(True, alpha=0.3)
    axis.legend(fontsize=8)
    axis.set_title(title, fontsize=9)
    figure.tight_layout()
    figure.savefig(path, dpi=100)
    plt.close(figure)
    return path
