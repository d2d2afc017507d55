"""Control laws of the two papers as pure functions, and the controller files that bind them.

``load_controller(name, robot)`` gives a :class:`Controller` whose ``torque(q, dq, ref, memory)``
is one evaluation of its law. No module here does I/O other than reading configs at load time.
"""

from hil.control.base import Controller, NonFiniteInputError
from hil.control.registry import PAPER_CONTROLLERS, PairingError, available_controllers, load_controller

__all__ = [
    "Controller",
    "NonFiniteInputError",
    "PAPER_CONTROLLERS",
    "PairingError",
    "available_controllers",
    "load_controller",
]
