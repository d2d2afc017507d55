"""Arm models: the two robots of the papers as frozen parameter dataclasses, the two-link
dynamics they share and the integrator. Pure numpy/stdlib: robot files are read by
:mod:`hil_common.robots`.
"""

from hil_common.models.integrator import Rk4Integrator
from hil_common.models.two_link import KinematicsError, TwoLinkArm

__all__ = ["KinematicsError", "Rk4Integrator", "TwoLinkArm"]
