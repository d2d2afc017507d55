"""What ``hil tune`` minimises: one number per objective from a run's result dict.

The result dict is :func:`hil.run.record.summarise`'s (the papers' figures, SEED_NOTES 000-7 and
001-8) plus ``torque_variation_nm`` (total variation Σ|Δτ| per joint [N·m], the torque chatter)
and, for joint-space runs, ``max_joint_error_deg`` (max |q̃| per joint [deg]).

=================  ===============================================  =====================================
objective          joint space (paper 001)                          operational space (paper 000)
=================  ===============================================  =====================================
``rms_error``      RMS over both joints of q̃ [deg]                  RMS of ‖x̃‖ [m]
``max_error``      max |q̃| over both joints [deg]                   max ‖x̃‖ [m]
``ss_rms_error``   RMS over both joints of q̃, t ≥ 5 s [deg]         (not defined: refused)
``peak_torque``    max |τ| over both joints [N·m]                   the same
``torque_variation``  Σ over joints of Σ|Δτ| [N·m]                  the same
=================  ===============================================  =====================================

"RMS over both joints" is sqrt((r1² + r2²)/2) of the per-joint RMS figures, i.e. the RMS of all
joint errors of the run. A member whose run failed gets :data:`PENALTY` on every objective.
"""

from __future__ import annotations

import math
from typing import Any, Callable

from hil.trajectories.base import OPERATIONAL

#: Objective of a member that could not be built or simulated: far worse than any run.
PENALTY = 1e12


def _mean_square(values: list[float]) -> float:
    return math.sqrt(sum(v * v for v in values) / len(values))


def _rms(result: dict[str, Any], space: str) -> float:
    if space == OPERATIONAL:
        return float(result["rms_error_m"])
    return _mean_square(result["rms_joint_error_deg"])


def _max(result: dict[str, Any], space: str) -> float:
    if space == OPERATIONAL:
        return float(result["max_error_m"])
    return float(max(result["max_joint_error_deg"]))


def _ss(result: dict[str, Any], space: str) -> float:
    return _mean_square(result["rms_joint_error_ss_deg"])


def _peak(result: dict[str, Any], space: str) -> float:
    return float(max(result["peak_torque_nm"]))


def _variation(result: dict[str, Any], space: str) -> float:
    return float(sum(result["torque_variation_nm"]))


#: name → (figure, unit in joint space, unit in operational space, one line of help)
OBJECTIVES: dict[str, tuple[Callable[[dict[str, Any], str], float], str, str, str]] = {
    "rms_error": (_rms, "deg", "m", "RMS tracking error (joints together, or ‖x̃‖)"),
    "max_error": (_max, "deg", "m", "largest tracking error"),
    "ss_rms_error": (_ss, "deg", "", "RMS joint error from t = 5 s (paper 001 Table 2 'ss'; joint space only)"),
    "peak_torque": (_peak, "N·m", "N·m", "largest |τ| of any joint"),
    "torque_variation": (_variation, "N·m", "N·m", "total variation Σ|Δτ| summed over joints (chatter)"),
}

#: The objective when neither the command line nor the space file names one.
DEFAULT_OBJECTIVES = ("rms_error",)

#: Result keys that only the tuner's own scalar evaluation provides (not ``summarise``).
SCALAR_ONLY_KEYS = {"max_error": "max_joint_error_deg"}


def unit(name: str, space: str) -> str:
    """The unit of objective ``name`` for a controller of reference ``space``."""
    _, joint_unit, operational_unit, _ = OBJECTIVES[name]
    return operational_unit if space == OPERATIONAL else joint_unit


def check_objectives(names: tuple[str, ...], space: str, duration_s: float) -> str | None:
    """Why ``names`` cannot be the objectives of a run (unknown, not defined in this space, or a
    run too short for a steady state), or None.

    Parameters
    ----------
    names
        The objectives asked for.
    space
        The controller's reference space.
    duration_s
        Simulated time per run [s].
    """
    from hil.run.metrics import STEADY_STATE_FROM_S

    if not names:
        return "no objective"
    for name in names:
        if name not in OBJECTIVES:
            return f"unknown objective {name!r}; one of {', '.join(OBJECTIVES)}"
        if not unit(name, space):
            return f"objective {name!r} is a joint-space figure (paper 001); this controller works in {space} space"
        if name == "ss_rms_error" and duration_s <= STEADY_STATE_FROM_S:
            return f"objective 'ss_rms_error' needs runs longer than {STEADY_STATE_FROM_S:g} s; got {duration_s:g} s"
    if len(set(names)) != len(names):
        return f"an objective is named twice: {', '.join(names)}"
    return None


def objective_values(result: dict[str, Any], names: tuple[str, ...], space: str) -> list[float]:
    """The objectives of one member; :data:`PENALTY` for each when the run failed (``"error"``
    in the result) or a figure is not finite."""
    if "error" in result:
        return [PENALTY] * len(names)
    values = [OBJECTIVES[name][0](result, space) for name in names]
    return [v if math.isfinite(v) else PENALTY for v in values]
