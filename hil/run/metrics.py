"""The result keys of a run, defined once (SEED_NOTES 000-7 and 001-8).

Operational space (paper 000): with e(t) = ‖x_d(t) − x(t)‖ the Euclidean tracking-error norm
over the control instants,

- ``max_error_m``   = max e                  (Sec. 6.2 "maximum position error")
- ``rms_error_m``   = sqrt(mean e²)          (Sec. 7 "quadratic error")
- ``var_error_m2``  = mean (e − mean e)²     (Sec. 7 "variance", population variance)

Joint space (paper 001): per joint, ``rms_joint_error_deg`` = sqrt(mean q̃ᵢ²) in degrees over
the whole run and ``rms_joint_error_ss_deg`` over t ≥ 5 s (Table 2 "ss").

Both spaces: ``peak_torque_nm`` = max |τᵢ| and ``torque_variation_nm`` = Σₖ |τᵢ(k) − τᵢ(k−1)|,
the total variation of the applied torque per joint [N·m] (torque chatter; an objective of
``hil tune``).

Keys that do not apply to a run's space are None. Keep these names stable: scripts use them.
"""

from __future__ import annotations

from typing import Any

import numpy as np

#: Keys of ``hil simulate --json``, in order.
RESULT_KEYS = (
    "robot",
    "controller",
    "duration_s",
    "period_s",
    "max_error_m",
    "rms_error_m",
    "var_error_m2",
    "peak_torque_nm",
    "rms_joint_error_deg",
    "rms_joint_error_ss_deg",
    "saturated_fraction",
    "compute_us_median",
    "torque_variation_nm",
)

#: Start of the "steady state" of paper 001's Table 2 [s].
STEADY_STATE_FROM_S = 5.0


def operational_errors(error_xy_m: np.ndarray) -> dict[str, float]:
    """Paper 000's figures from the Cartesian errors.

    Parameters
    ----------
    error_xy_m
        (N, 2) array of x_d − x [m] at the control instants.
    """
    norm = np.hypot(error_xy_m[:, 0], error_xy_m[:, 1])
    return {
        "max_error_m": float(norm.max()),
        "rms_error_m": float(np.sqrt(np.mean(norm**2))),
        "var_error_m2": float(np.var(norm)),
    }


def joint_errors(time_s: np.ndarray, error_q_rad: np.ndarray) -> dict[str, list[float] | None]:
    """Paper 001's Table 2 figures from the joint errors.

    Parameters
    ----------
    time_s
        (N,) control instants [s].
    error_q_rad
        (N, 2) array of q_d − q [rad].

    Returns
    -------
    ``rms_joint_error_deg`` and ``rms_joint_error_ss_deg`` (None when the run ends before the
    steady state begins).
    """
    error_deg = np.degrees(error_q_rad)
    steady = error_deg[time_s >= STEADY_STATE_FROM_S]
    rms = np.sqrt(np.mean(error_deg**2, axis=0))
    rms_ss = [float(v) for v in np.sqrt(np.mean(steady**2, axis=0))] if len(steady) else None
    return {"rms_joint_error_deg": [float(v) for v in rms], "rms_joint_error_ss_deg": rms_ss}


def torque_variation(torque_nm: np.ndarray) -> list[float]:
    """Total variation Σₖ |τᵢ(k) − τᵢ(k−1)| of each joint's torque [N·m] (0 for one sample).

    Parameters
    ----------
    torque_nm
        (N, 2) applied torques [N·m] at the control instants.
    """
    return [float(v) for v in np.sum(np.abs(np.diff(torque_nm, axis=0)), axis=0)]


def empty_result() -> dict[str, Any]:
    """A result dict with every key present and None."""
    return {key: None for key in RESULT_KEYS}
