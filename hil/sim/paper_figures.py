"""The papers' published figures, to print next to ours.

Paper 000 (SCARA): simulated maximum position error and control-signal magnitude (Sec. 6.2),
experimental quadratic error and variance (Sec. 7). Paper 001 (CICESE): experimental RMS
joint errors of Table 2 in degrees, overall and for t ≥ 5 s.
"""

from __future__ import annotations

from typing import Any

#: controller → figures (None where the paper gives none)
PAPER: dict[str, dict[str, Any]] = {
    "pd": {"max_error_m": 2.0e-2, "torque_nm": 30.0, "exp_rms_error_m": 6.01e-3, "exp_var_error_m2": 15.05e-6},
    "pd-mbt": {"max_error_m": 6.0e-3, "torque_nm": 15.0, "exp_rms_error_m": 3.77e-3, "exp_var_error_m2": 3.48e-6},
    "pd-fm-accurate": {"max_error_m": 6.0e-3, "torque_nm": 15.0, "exp_rms_error_m": None, "exp_var_error_m2": None},
    "pd-fm-lowcost": {
        "max_error_m": 6.0e-3,
        "torque_nm": 15.0,
        "exp_rms_error_m": 3.85e-3,
        "exp_var_error_m2": 3.40e-6,
    },
    "pd-ff": {"rms_joint_error_deg": [17.1754, 17.1683], "rms_joint_error_ss_deg": [1.4021, 5.3036]},
    "sfc-ff": {"rms_joint_error_deg": [15.218, 15.9701], "rms_joint_error_ss_deg": [1.1867, 0.6256]},
}
