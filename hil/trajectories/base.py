"""What every trajectory offers: a reference (position, velocity, acceleration) at time t."""

from __future__ import annotations

from typing import NamedTuple, Protocol

Vec2 = tuple[float, float]

OPERATIONAL = "operational"
JOINT = "joint"


class Reference(NamedTuple):
    """Desired position, velocity and acceleration at one instant.

    In operational space: x_d [m], ẋ_d [m/s], ẍ_d [m/s²]. In joint space: q_d [rad],
    q̇_d [rad/s], q̈_d [rad/s²].
    """

    pos: Vec2
    vel: Vec2
    acc: Vec2


class Trajectory(Protocol):
    """A desired motion with analytic first and second derivatives."""

    @property
    def name(self) -> str:
        """Short name for tables and telemetry."""
        ...

    @property
    def space(self) -> str:
        """:data:`OPERATIONAL` or :data:`JOINT`."""
        ...

    @property
    def duration_s(self) -> float:
        """Length of the motion [s]."""
        ...

    def sample(self, t_s: float) -> Reference:
        """The reference at time ``t_s`` [s] (0 ≤ t_s ≤ duration_s)."""
        ...
