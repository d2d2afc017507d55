"""Robot files of ``configs/robots/``: which model, its parameters, limits and paper defaults.

The models themselves (``hil_common.models``) are pure dataclasses and dynamics; reading
and validating their files happens here, at the edge.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from hil_common.config import ConfigError, Table, config_file, exists, load_toml
from hil_common.models import cicese, scara
from hil_common.models.two_link import TwoLinkArm

ELBOW_SIGNS = {"right": -1, "left": 1}


def read_scara_params(table: Table) -> scara.ScaraParams:
    """Read the ``[parameters]`` table of a SCARA robot file (every key required)."""
    positive = [
        "l1_m",
        "l2_m",
        "lc1_m",
        "lc2_m",
        "m1_kg",
        "m2_kg",
        "i1_kgm2",
        "i2_kgm2",
        "j1_kgm2",
        "j2_kgm2",
        "kr",
        "coulomb_velocity_scale_rad_s",
    ]
    non_negative = ["m3_kg", "m4_kg", "i3_kgm2", "i4_kgm2", "mu1_nms_per_rad", "mu2_nms_per_rad"]
    values: dict[str, Any] = {key: table.number(key, positive=True) for key in positive}
    values.update({key: table.number(key, non_negative=True) for key in non_negative})
    values["coulomb_friction_nm"] = table.numbers("coulomb_friction_nm", 2, non_negative=True)
    table.finish()
    return scara.ScaraParams(**values)


def read_cicese_params(table: Table) -> cicese.CiceseParams:
    """Read the ``[parameters]`` table of a CICESE robot file (every key required)."""
    positive = [
        "l1_m",
        "l2_m",
        "lc1_m",
        "lc2_m",
        "m1_kg",
        "m2_kg",
        "i1_kgm2",
        "i2_kgm2",
        "coulomb_velocity_scale_rad_s",
    ]
    non_negative = ["fv1_nms_per_rad", "fv2_nms_per_rad", "fc1_nm", "fc2_nm", "g_m_s2"]
    values = {key: table.number(key, positive=True) for key in positive}
    values.update({key: table.number(key, non_negative=True) for key in non_negative})
    table.finish()
    return cicese.CiceseParams(**values)


# model name → (parameter reader, builder)
_MODELS: dict[str, tuple[Callable[[Table], Any], Callable[..., TwoLinkArm]]] = {
    "scara": (read_scara_params, scara.build),
    "cicese": (read_cicese_params, cicese.build),
}


@dataclass(frozen=True)
class Robot:
    """A robot as configured.

    Attributes
    ----------
    name
        Short name used on the CLI and in telemetry (``scara``, ``cicese``).
    description
        One line for humans.
    model
        Model module name (a key of the model registry).
    params
        The model's frozen parameter dataclass (``ScaraParams`` or ``CiceseParams``).
    arm
        Kinematics and dynamics built from ``params``.
    elbow
        Inverse-kinematics branch: ``right`` (q2 < 0) or ``left`` (q2 > 0).
    torque_limit_nm
        Symmetric joint torque limits (τ1max, τ2max) [N·m].
    min_abs_sin_q2
        Singularity margin: operational-space trajectories whose inverse kinematics gives
        |sin q2| below this are refused before a run (|det J| = l1 l2 |sin q2|).
    control_period_s
        The paper's control period [s].
    integrator_substeps
        RK4 substeps per control period in simulation and emulation.
    trajectory
        Path of the paper's trajectory file.
    start
        Default start state: ``on-trajectory`` or ``hanging``.
    duration_s
        Default run length [s].
    path
        The file this robot was read from.
    """

    name: str
    description: str
    model: str
    params: object
    arm: TwoLinkArm
    elbow: str
    torque_limit_nm: tuple[float, float]
    min_abs_sin_q2: float
    control_period_s: float
    integrator_substeps: int
    trajectory: Path
    start: str
    duration_s: float
    path: Path


def _all_finite(values: tuple[Any, ...]) -> bool:
    return all(_all_finite(v) if isinstance(v, tuple) else math.isfinite(v) for v in values)


def robot_path(name_or_path: str | Path) -> Path:
    """Resolve ``scara`` / ``cicese`` to ``configs/robots/<name>.toml``; paths pass through."""
    return config_file("robots", name_or_path)


def load_robot(name_or_path: str | Path) -> Robot:
    """Read and validate a robot file.

    Raises
    ------
    ConfigError
        Naming the file and key of the first problem.
    """
    path = robot_path(name_or_path)
    top = load_toml(path)
    name = top.string("name")
    description = top.string("description")
    model = top.string("model", choices=sorted(_MODELS))
    read_params, build = _MODELS[model]
    params = read_params(top.table("parameters"))

    kinematics = top.table("kinematics")
    elbow = kinematics.string("elbow", choices=sorted(ELBOW_SIGNS))
    kinematics.finish()

    limits = top.table("limits")
    torque_limit = limits.numbers("torque_nm", 2, positive=True)
    min_abs_sin_q2 = limits.number("min_abs_sin_q2", positive=True)
    limits.finish()

    defaults = top.table("defaults")
    period = defaults.number("control_period_s", positive=True)
    substeps = defaults.integer("integrator_substeps", minimum=1)
    trajectory = defaults.path_relative("trajectory")
    start = defaults.string("start", choices=["on-trajectory", "hanging"])
    duration = defaults.number("duration_s", positive=True)
    defaults.finish()
    top.finish()
    if not exists(trajectory):
        raise ConfigError(path, "defaults.trajectory", f"no such file {trajectory}")
    try:
        arm = build(params, ELBOW_SIGNS[elbow])
    except OverflowError:  # a parameter so large that its square is beyond the float range
        arm = None
    if arm is None or not _all_finite(dataclasses.astuple(arm.coefficients)):
        raise ConfigError(
            path, "parameters", "the model's lumped coefficients are not finite: a parameter is far too large"
        )
    return Robot(
        name=name,
        description=description,
        model=model,
        params=params,
        arm=arm,
        elbow=elbow,
        torque_limit_nm=(torque_limit[0], torque_limit[1]),
        min_abs_sin_q2=min_abs_sin_q2,
        control_period_s=period,
        integrator_substeps=substeps,
        trajectory=trajectory,
        start=start,
        duration_s=duration,
        path=path,
    )
