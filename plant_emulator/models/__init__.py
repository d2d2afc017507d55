"""Arm models: the two robots of the papers, their parameters and the integrator.

``load_robot(path)`` reads a robot file of ``configs/robots/`` into a :class:`Robot`.
"""

from plant_emulator.models.integrator import Rk4Integrator
from plant_emulator.models.robot import Robot, load_robot
from plant_emulator.models.two_link import KinematicsError, TwoLinkArm

__all__ = ["KinematicsError", "Rk4Integrator", "Robot", "TwoLinkArm", "load_robot"]
