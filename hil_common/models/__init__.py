"""Arm models: the two robots of the papers as frozen parameter dataclasses, the two-link
dynamics they share and the integrator. Pure numpy/stdlib: robot files are read by
:mod:`plant_emulator.robots`.
"""

from plant_emulator.models.integrator import Rk4Integrator
from plant_emulator.models.two_link import KinematicsError, TwoLinkArm

__all__ = ["KinematicsError", "Rk4Integrator", "TwoLinkArm"]
