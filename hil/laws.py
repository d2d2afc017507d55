"""The public interface for writing a control law of your own: the one module a law imports.

Stable: names and signatures here change only with a deprecation period. Everything else
under ``hil`` is internal.

A law is a pure function ``step(q, dq, ref, params, memory) -> (tau, memory)`` with the
contract of the built-in laws (:mod:`hil.control.base`):

- ``q`` [rad], ``dq`` [rad/s]: the measured joint state, two floats each;
- ``ref``: the reference of the law's space (:class:`Reference`: ``pos``, ``vel``, ``acc``,
  two floats each) — x_d [m], ẋ_d [m/s], ẍ_d [m/s²] in ``"operational"`` space, q_d [rad],
  q̇_d [rad/s], q̈_d [rad/s²] in ``"joint"`` space;
- ``params``: :class:`Params`, the declared parameters' values read from the controller
  file (``params.kp``) and the robot's model (``params.robot``, a :class:`RobotModel`);
- ``memory``: what the previous cycle returned (an integrator, a filter's state), starting
  from the law's ``initial_memory`` at each run;
- returns the joint torques (τ1, τ2) [N·m] before saturation (the plant and the drives
  saturate) and the memory for the next cycle.

No I/O, no clock, no hidden state inside a step: the same inputs give the same torque.

A law is declared with :func:`law` (a decorator) or built by a factory, a callable taking a
:class:`RobotModel` and returning a :class:`Law`. A controller file names it::

    name = "computed-torque"
    law = "computed_torque:computed_torque"   # module:attribute (see docs/laws.md)
    robot = "cicese"

    [params]
    kp_per_s2 = [400.0, 400.0]

Example::

    from hil.laws import Parameter, law

    @law(space="joint", parameters=[
        Parameter("kp_nm_per_rad", "N·m/rad", 0.0, 1e4, per_joint=True),
        Parameter("kv_nms_per_rad", "N·m·s/rad", 0.0, 1e3, default=(5.0, 1.0), per_joint=True),
    ])
    def pd_gravity(q, dq, ref, params, memory):
        g1, g2 = params.robot.gravity(q)
        kp, kv = params.kp_nm_per_rad, params.kv_nms_per_rad
        return (kp[0] * (ref.pos[0] - q[0]) - kv[0] * dq[0] + g1,
                kp[1] * (ref.pos[1] - q[1]) - kv[1] * dq[1] + g2), memory
"""

from __future__ import annotations

import keyword
import math
from dataclasses import dataclass
from typing import Any, Callable, Iterator, Sequence

from hil.trajectories.base import JOINT, OPERATIONAL, Reference, Vec2
from hil_common.models.two_link import Mat2, TwoLinkArm

__all__ = [
    "JOINT",
    "OPERATIONAL",
    "Law",
    "LawError",
    "Mat2",
    "Params",
    "Parameter",
    "Reference",
    "RobotModel",
    "Step",
    "Vec2",
    "law",
]

#: step(q, dq, ref, params, memory) -> (tau, memory); see the module docstring.
Step = Callable[[Vec2, Vec2, Reference, "Params", Any], tuple[Sequence[float], Any]]

#: A parameter's value: a number, or one number per joint.
Value = float | tuple[float, float]

#: Names a parameter may not take (attributes of :class:`Params`).
RESERVED_NAMES = frozenset({"robot", "names", "as_dict"})


class LawError(RuntimeError):
    """A user law failed on the loop or in a simulation: it raised, or returned something that
    is not (two joint torques, memory). The message names the law and says what happened, in
    one line."""


def _pair(value: float | Sequence[float], what: str) -> tuple[float, float]:
    """``value`` as two floats (a number is taken for both joints)."""
    if isinstance(value, bool):
        raise ValueError(f"{what}: expected a number, got {value!r}")
    if isinstance(value, (int, float)):
        return (float(value), float(value))
    items = tuple(value)
    if len(items) != 2:
        raise ValueError(f"{what}: expected one number or two (one per joint), got {value!r}")
    return (float(items[0]), float(items[1]))


@dataclass(frozen=True)
class Parameter:
    """One declared parameter of a law: read from the controller file's ``[params]`` table,
    checked against its bounds.

    Attributes
    ----------
    name
        The key in ``[params]`` and the attribute of :class:`Params` (a Python identifier;
        put the unit in it, e.g. ``kp_nm_per_rad``).
    unit
        Its unit, for messages and docs (``"N·m/rad"``, ``"1/s"``; ``""`` for none).
    low, high
        Bounds, inclusive, in ``unit``: one number, or one per joint for a ``per_joint``
        parameter; ``-math.inf`` / ``math.inf`` for none.
    default
        The value when ``[params]`` does not give it (a number, or two for ``per_joint``);
        None: the controller file must give it.
    per_joint
        A vector of two values (joint 1, joint 2) instead of one number.
    description
        One line for docs.
    """

    name: str
    unit: str
    low: float | tuple[float, float]
    high: float | tuple[float, float]
    default: Value | None = None
    per_joint: bool = False
    description: str = ""

    def __post_init__(self) -> None:
        if (
            not self.name.isidentifier()
            or keyword.iskeyword(self.name)
            or self.name in RESERVED_NAMES
            or self.name.startswith("_")
        ):
            raise ValueError(
                f"parameter name {self.name!r} is not usable (a Python identifier, not "
                f"{', '.join(sorted(RESERVED_NAMES))}, not starting with _)"
            )
        for j, (lo, hi) in enumerate(zip(self.lows, self.highs)):
            if math.isnan(lo) or math.isnan(hi) or lo > hi:
                raise ValueError(f"parameter {self.name}: bounds [{lo}, {hi}] (joint {j + 1}) are not an interval")
        if self.default is not None:
            values: tuple[float, ...]
            if self.per_joint:
                values = _pair(self.default, f"parameter {self.name} default")
            elif isinstance(self.default, (int, float)) and not isinstance(self.default, bool):
                values = (float(self.default),)
            else:
                raise ValueError(f"parameter {self.name}: default must be a number, got {self.default!r}")
            if self.outside(values) is not None:
                raise ValueError(f"parameter {self.name}: default {self.default!r} is outside {self.bounds_text()}")

    @property
    def size(self) -> int:
        """Values per parameter: 2 when ``per_joint``, else 1."""
        return 2 if self.per_joint else 1

    @property
    def lows(self) -> tuple[float, ...]:
        """The lower bound of each value."""
        return _pair(self.low, f"parameter {self.name} low") if self.per_joint else (float(self.low),)  # type: ignore[arg-type]

    @property
    def highs(self) -> tuple[float, ...]:
        """The upper bound of each value."""
        return _pair(self.high, f"parameter {self.name} high") if self.per_joint else (float(self.high),)  # type: ignore[arg-type]

    def outside(self, values: Sequence[float]) -> int | None:
        """The index of the first value outside the bounds (or NaN), None when all are inside."""
        for index, (value, lo, hi) in enumerate(zip(values, self.lows, self.highs)):
            if not lo <= value <= hi:
                return index
        return None

    def bounds_text(self, index: int | None = None) -> str:
        """``[low, high] unit`` (of value ``index``, or all joints')."""
        lows, highs = self.lows, self.highs
        if index is None and self.per_joint and lows[0] == lows[1] and highs[0] == highs[1]:
            index = 0
        if index is not None:
            text = f"[{lows[index]:g}, {highs[index]:g}]"
        else:
            text = " / ".join(f"[{lo:g}, {hi:g}]" for lo, hi in zip(lows, highs))
        return f"{text} {self.unit}".rstrip()

    def describe(self) -> str:
        """One line: name, size, bounds, default."""
        kind = "2 numbers (joint 1, joint 2)" if self.per_joint else "a number"
        default = "required" if self.default is None else f"default {self.default!r}"
        return f"{self.name}: {kind} in {self.bounds_text()}, {default}"


@dataclass(frozen=True)
class Law:
    """A law's definition: what the loader needs to bind it to a controller file.

    Attributes
    ----------
    space
        ``"joint"`` or ``"operational"``: which reference the step receives.
    parameters
        The declared parameters (at least one).
    step
        ``step(q, dq, ref, params, memory) -> (tau, memory)`` (see the module docstring).
    initial_memory
        The memory at the start of every run (deep-copied for each run, so a list or an
        array may be used); None for a memoryless law.
    batch
        The law's population-vectorised form, if it has one (the protocol is
        :mod:`hil.control.vectorised`'s); None: populations of it run as scalar simulations.
    description
        One line for tables (the controller file's ``description`` overrides it).
    """

    space: str
    parameters: tuple[Parameter, ...]
    step: Step
    initial_memory: Any = None
    batch: Any = None
    description: str = ""

    def __post_init__(self) -> None:
        if self.space not in (JOINT, OPERATIONAL):
            raise ValueError(f"space must be {JOINT!r} or {OPERATIONAL!r}, got {self.space!r}")
        object.__setattr__(self, "parameters", tuple(self.parameters))
        for parameter in self.parameters:
            if not isinstance(parameter, Parameter):
                raise ValueError(f"parameters must be hil.laws.Parameter, got {parameter!r}")
        names = [p.name for p in self.parameters]
        if len(set(names)) != len(names):
            raise ValueError(f"parameter names repeat: {names}")
        if not callable(self.step):
            raise ValueError(f"step must be callable, got {self.step!r}")


def law(
    *, space: str, parameters: Sequence[Parameter], initial_memory: Any = None, batch: Any = None, description: str = ""
) -> Callable[[Step], Law]:
    """Decorate a step function into a :class:`Law` (see the module docstring's example).

    Parameters
    ----------
    space, parameters, initial_memory, batch, description
        As the attributes of :class:`Law`.
    """

    def wrap(step: Step) -> Law:
        return Law(
            space=space,
            parameters=tuple(parameters),
            step=step,
            initial_memory=initial_memory,
            batch=batch,
            description=description or (step.__doc__ or "").strip().split("\n")[0],
        )

    return wrap


class Params:
    """The values of a law's parameters, as attributes, and the robot's model.

    ``params.kp`` is a float, or a tuple of two floats (joint 1, joint 2) for a ``per_joint``
    parameter, in the unit the parameter declares. ``params.robot`` is the
    :class:`RobotModel`. Read-only.

    Parameters
    ----------
    robot
        The robot's model.
    values
        Parameter name → value.
    """

    robot: "RobotModel"

    def __init__(self, robot: "RobotModel", values: dict[str, Value]) -> None:
        object.__setattr__(self, "robot", robot)
        for name, value in values.items():
            object.__setattr__(self, name, value)
        object.__setattr__(self, "_names", tuple(values))

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError("law parameters are read-only")

    def __getattr__(self, name: str) -> Any:  # only for names that are not set: a clear error
        raise AttributeError(f"the law declares no parameter {name!r}")

    @property
    def names(self) -> tuple[str, ...]:
        """The parameters' names, in declaration order."""
        return self._names  # type: ignore[no-any-return]

    def as_dict(self) -> dict[str, Value]:
        """Parameter name → value."""
        return {name: getattr(self, name) for name in self.names}

    def __iter__(self) -> Iterator[str]:
        return iter(self.names)

    def __repr__(self) -> str:
        inner = ", ".join(f"{name}={getattr(self, name)!r}" for name in self.names)
        return f"Params({inner}; robot {self.robot.name})"


class RobotModel:
    """The robot of the robot file, as a law sees it: kinematics, dynamics and limits.

    Every vector is a 2-tuple of floats and every matrix a 2×2 tuple of tuples, row-major, in
    SI units. The dynamics are the plant's (``configs/robots/<name>.toml``, the arm the
    emulator and ``hil simulate`` integrate)::

        M(q) q̈ + C(q, q̇) q̇ + f(q̇) + g(q) = τ

    Parameters
    ----------
    name
        The robot's name (``scara``, ``cicese``).
    arm
        Its two-link model.
    torque_limit_nm
        The robot file's symmetric joint torque limits [N·m].
    control_period_s
        The robot file's control period [s].
    """

    def __init__(self, name: str, arm: TwoLinkArm, torque_limit_nm: Vec2, control_period_s: float) -> None:
        self._name = name
        self._arm = arm
        self._torque_limit_nm = (float(torque_limit_nm[0]), float(torque_limit_nm[1]))
        self._period_s = float(control_period_s)

    @classmethod
    def of(cls, robot: Any) -> "RobotModel":
        """The model of a loaded robot file (:class:`hil_common.robots.Robot`)."""
        return cls(robot.name, robot.arm, robot.torque_limit_nm, robot.control_period_s)

    # -- what the robot file says ----------------------------------------------------------
    @property
    def name(self) -> str:
        """The robot's name."""
        return self._name

    @property
    def link_length_m(self) -> Vec2:
        """(l1, l2) [m]."""
        return self._arm.link_length_m

    @property
    def torque_limit_nm(self) -> Vec2:
        """Symmetric joint torque limits (τ1max, τ2max) [N·m]; the plant saturates there."""
        return self._torque_limit_nm

    @property
    def control_period_s(self) -> float:
        """The robot file's control period [s]: the loop's and ``hil simulate``'s unless a run is
        told otherwise (``--period``). A law that integrates or filters over time uses it."""
        return self._period_s

    @property
    def viscous_friction_nms_per_rad(self) -> Vec2:
        """Fv diagonal [N·m·s/rad]."""
        return self._arm.coefficients.viscous_friction_nms_per_rad

    @property
    def coulomb_friction_nm(self) -> Vec2:
        """Fc diagonal [N·m] (smoothed as Fc tanh(q̇ / v_c) in :meth:`friction`)."""
        return self._arm.coefficients.coulomb_friction_nm

    # -- kinematics --------------------------------------------------------------------
    def forward_kinematics(self, q: Vec2) -> Vec2:
        """End-effector position (x, y) [m] for joint angles q [rad]."""
        return self._arm.forward_kinematics(q)

    def inverse_kinematics(self, x: Vec2) -> Vec2:
        """Joint angles q [rad] reaching x [m] on the robot file's elbow branch; raises
        ``ValueError`` out of reach."""
        return self._arm.inverse_kinematics(x)

    def jacobian(self, q: Vec2) -> Mat2:
        """J(q) = ∂x/∂q [m/rad], ((J11, J12), (J21, J22)); ẋ = J q̇."""
        return self._arm.jacobian(q)

    def jacobian_derivative(self, q: Vec2, dq: Vec2) -> Mat2:
        """J̇(q, q̇) [m/(rad·s)]; ẍ = J q̈ + J̇ q̇."""
        return self._arm.jacobian_derivative(q, dq)

    def cartesian_velocity(self, q: Vec2, dq: Vec2) -> Vec2:
        """ẋ = J(q) q̇ [m/s]."""
        return self._arm.cartesian_velocity(q, dq)

    # -- dynamics ----------------------------------------------------------------------
    def inertia(self, q: Vec2) -> Mat2:
        """M(q) [kg·m²], symmetric positive definite."""
        return self._arm.inertia(q)

    def coriolis(self, q: Vec2, dq: Vec2) -> Mat2:
        """C(q, q̇) [kg·m²/s] in the Christoffel form (Ṁ − 2C skew-symmetric)."""
        return self._arm.coriolis(q, dq)

    def gravity(self, q: Vec2) -> Vec2:
        """g(q) [N·m] (zero for the horizontal SCARA)."""
        return self._arm.gravity(q)

    def friction(self, dq: Vec2) -> Vec2:
        """f(q̇) = Fv q̇ + Fc tanh(q̇ / v_c) [N·m]."""
        return self._arm.friction(dq)

    def forward_dynamics(self, q: Vec2, dq: Vec2, tau: Vec2) -> Vec2:
        """q̈ = M⁻¹ (τ − C q̇ − f(q̇) − g(q)) [rad/s²] for torques τ [N·m]."""
        return self._arm.forward_dynamics(q, dq, tau)

    def __repr__(self) -> str:
        return f"RobotModel({self._name!r})"
