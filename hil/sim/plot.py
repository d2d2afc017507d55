"""PNG figures like the papers': path in the workspace (desired vs actual), errors over time,
torques over time. Several runs of one robot are drawn over each other. matplotlib's Agg
backend: no display needed.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import numpy as np

from hil.run.record import Run
from hil.trajectories.base import OPERATIONAL


def plot_runs(runs: Sequence[tuple[str, Run]], space: str, path: str | Path, title: str) -> Path:
    """Write one PNG with three panels for the labelled runs; return its path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_path, ax_err, ax_tau) = plt.subplots(1, 3, figsize=(16, 5))
    first = runs[0][1]
    operational = space == OPERATIONAL
    if operational:
        ax_path.plot(first.reference[:, 0], first.reference[:, 1], "k--", lw=1.5, label="desired")
        ax_path.set(xlabel="x [m]", ylabel="y [m]", title="path in the workspace")
        ax_path.set_aspect("equal", adjustable="datalim")
    else:
        ax_path.plot(first.time_s, np.degrees(first.reference), "k--", lw=1.2, label=["desired q1", "desired q2"])
        ax_path.set(xlabel="t [s]", ylabel="q [deg]", title="joint positions")
    for label, run in runs:
        if operational:
            ax_path.plot(run.position[:, 0], run.position[:, 1], lw=1, label=label)
            error = np.hypot(*(run.reference - run.position).T)
            ax_err.plot(run.time_s, error * 1e3, lw=1, label=label)
        else:
            ax_path.plot(run.time_s, np.degrees(run.position), lw=1, label=[f"{label} q1", f"{label} q2"])
            error = np.degrees(run.reference - run.position)
            ax_err.plot(run.time_s, error, lw=1, label=[f"{label} q̃1", f"{label} q̃2"])
        ax_tau.plot(run.time_s, run.torque_nm, lw=0.8, label=[f"{label} τ1", f"{label} τ2"])
    ax_err.set(
        xlabel="t [s]",
        ylabel="‖x_d − x‖ [mm]" if operational else "q̃ [deg]",
        title="tracking error",
    )
    ax_tau.set(xlabel="t [s]", ylabel="τ [N·m]", title="joint torques")
    for axis in (ax_path, ax_err, ax_tau):
        axis.grid(True, alpha=0.3)
        axis.legend(fontsize=7)
    return save_figure(fig, path, title)


def save_figure(fig: Any, path: str | Path, title: str) -> Path:
    """Title ``fig``, write it as a PNG at ``path`` (directories made) and close it."""
    import matplotlib.pyplot as plt

    fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
