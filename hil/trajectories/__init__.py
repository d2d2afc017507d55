"""Desired trajectories of the two papers, with analytic derivatives, loaded from TOML.

A trajectory file of ``configs/trajectories/`` has ``kind = "bertol-wave"`` (paper 000,
operational space) or ``kind = "kelly-joint"`` (paper 001, joint space) and optional overrides
of the paper's parameters.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Callable

from hil.trajectories.base import JOINT, OPERATIONAL, Reference, Trajectory
from hil.trajectories.bertol_wave import BertolWave
from hil.trajectories.kelly_joint import KellyJoint
from hil_common.config import Table, config_file, load_toml

KINDS: dict[str, Callable[[Table], BertolWave | KellyJoint]] = {
    "bertol-wave": BertolWave.from_table,
    "kelly-joint": KellyJoint.from_table,
}

__all__ = ["BertolWave", "JOINT", "KellyJoint", "OPERATIONAL", "Reference", "Trajectory", "load_trajectory"]


def trajectory_path(name_or_path: str | Path) -> Path:
    """Resolve a trajectory name to ``configs/trajectories/<name>.toml``; paths pass through."""
    return config_file("trajectories", name_or_path)


def load_trajectory(name_or_path: str | Path, duration_s: float | None = None) -> Trajectory:
    """Read a trajectory file; ``duration_s`` overrides its length."""
    top = load_toml(trajectory_path(name_or_path))
    kind = top.string("kind", choices=sorted(KINDS))
    params = top.table("parameters", optional=True)
    top.finish()
    trajectory = KINDS[kind](params)
    if duration_s is not None:
        trajectory = dataclasses.replace(trajectory, duration_s=duration_s)
    return trajectory
