"""Controller files whose ``law`` is a user law (:mod:`hil.laws`): find it, read its declared
parameters from the file, and bind it like a built-in law.

``law`` names the law in one of two ways:

- ``"module:attribute"`` (``module`` may be dotted, ``attribute`` too): the attribute is a
  :class:`hil.laws.Law` (made with ``@law``) or a factory ``f(robot: RobotModel) -> Law``.
  The module is looked for **first next to the controller file** (``<dir>/module.py`` or a
  package ``<dir>/module/``; the directory is on ``sys.path`` only while it is imported), then
  on ``sys.path`` (installed packages, ``PYTHONPATH``).
- a name without ``:`` that is no built-in law: an entry point of the group ``hil.laws``
  (``importlib.metadata``), whose object is again a ``Law`` or a factory. An installed package
  gives its laws names this way (``[project.entry-points."hil.laws"] my-law = "pkg.mod:f"``).

The parameters come from the file's ``[params]`` table and are checked against the
declaration: an unknown key, a missing key without a default, a number outside the bounds, a
wrong count of per-joint values — each a :class:`hil_common.config.ConfigError` naming the file and
the key. The optional top-level ``budget_s`` is the law's time budget per evaluation on the
loop (default: half the rig's period); see :func:`budget_ns`.

On the loop and in a simulation the step runs inside a guard (:func:`guarded_step`): an
exception, or a result that is not (two torques, memory), becomes a :class:`hil.laws.LawError`
naming the law, which the loop turns into a safe stop and ``hil simulate`` into an error line.
"""

from __future__ import annotations

import copy
import importlib
import importlib.metadata
import sys
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

from hil.control.base import Controller, LawFunction, check_finite
from hil.laws import Law, LawError, Parameter, Params, RobotModel, Step, Value
from hil.trajectories.base import Reference, Vec2
from hil_common.config import Table, one_line
from hil_common.robots import Robot

#: The entry-point group of installed laws.
ENTRY_POINT_GROUP = "hil.laws"

#: The law's time budget per evaluation when the controller file gives none, as a fraction of
#: the rig's period (the rest of the period is the bus's: SYNC, frames in, commands out).
DEFAULT_BUDGET_FRACTION = 0.5

#: Evaluations in a row over the budget that stop the run. One is a preempted thread on a
#: shared host; a law too slow for the period overruns every cycle.
OVERRUN_CYCLES = 3


@dataclass(frozen=True)
class UserController(Controller):
    """A controller whose law is a user law.

    Attributes
    ----------
    law_ref
        The controller file's ``law``: ``module:attribute`` or an entry-point name.
    origin
        Where the law was found (the module's file, or the entry point's distribution).
    definition
        The :class:`hil.laws.Law` (its declared parameters and bounds, for a tuner).
    memory0
        The law's initial memory (each run starts from a deep copy).
    budget_s
        The time budget per evaluation on the loop [s]; None: :data:`DEFAULT_BUDGET_FRACTION`
        of the rig's period.
    """

    law_ref: str = ""
    origin: str = ""
    definition: Law | None = None
    memory0: Any = None
    budget_s: float | None = None

    def initial_memory(self) -> Any:
        """A fresh copy of the law's initial memory."""
        return copy.deepcopy(self.memory0)


def budget_ns(controller: Controller, period_s: float) -> int | None:
    """The time budget [ns] of one evaluation of ``controller``'s law on a loop of period
    ``period_s`` [s]: the controller file's ``budget_s``, else half the period; None for the
    built-in laws (not guarded: their cost is measured, see ``hil bench controllers``)."""
    if not isinstance(controller, UserController):
        return None
    budget_s = controller.budget_s if controller.budget_s is not None else DEFAULT_BUDGET_FRACTION * period_s
    return max(1, int(round(budget_s * 1e9)))


def law_summary(controller: Controller) -> dict[str, Any]:
    """What telemetry says of a user law (the service's ``run-start`` event and config reply):
    ``law`` (the file's ``law``), ``law_origin`` (where it was found) and ``params`` (name →
    value); empty for a built-in law, whose gains are in ``gains``."""
    if not isinstance(controller, UserController):
        return {}
    values = controller.params.as_dict()
    return {
        "law": controller.law_ref,
        "law_origin": controller.origin,
        "params": {name: list(v) if isinstance(v, tuple) else v for name, v in values.items()},
    }


# -- finding the law --------------------------------------------------------------------------


def _module_next_to(name: str, directory: Path) -> bool:
    """Whether the top-level package or module of ``name`` is a file in ``directory``."""
    top = name.split(".")[0]
    return (directory / f"{top}.py").is_file() or (directory / top / "__init__.py").is_file()


def _import(top: Table, name: str) -> ModuleType:
    """Import module ``name``: from the controller file's directory if it is there, else from
    ``sys.path``. Errors are the ``law`` key's."""
    directory = top.path.parent.resolve()
    local = _module_next_to(name, directory)
    if local:
        loaded = sys.modules.get(name)
        where = getattr(loaded, "__file__", None)
        if loaded is not None and where is not None and Path(where).resolve().is_relative_to(directory):
            return loaded
        if loaded is not None:
            raise top.error(
                "law",
                f"module {name!r} next to the file cannot be imported: a module of that name is "
                f"already imported from {where} (rename one of them)",
            )
        sys.path.insert(0, str(directory))
    try:
        importlib.invalidate_caches()  # a file written since the last import is found
        return importlib.import_module(name)
    except ModuleNotFoundError as error:
        if error.name is not None and name.startswith(error.name):
            raise top.error(
                "law", f"no module {name!r} (not next to the controller file in {directory}, not on sys.path)"
            ) from None
        raise top.error("law", f"importing module {name!r} failed: {type(error).__name__}: {error}") from None
    except Exception as error:  # noqa: BLE001 - whatever the module raises at import is the file's problem
        raise top.error(
            "law", f"importing module {name!r} failed: {type(error).__name__}: {one_line(str(error))}"
        ) from None
    finally:
        if local:
            sys.path.remove(str(directory))


def _attribute(top: Table, module: ModuleType, dotted: str, ref: str) -> Any:
    value: Any = module
    for part in dotted.split("."):
        try:
            value = getattr(value, part)
        except AttributeError:
            raise top.error(
                "law",
                f"module {module.__name__!r} ({getattr(module, '__file__', '?')}) has no "
                f"attribute {dotted!r} (law {ref!r})",
            ) from None
    return value


def _entry_point(top: Table, name: str) -> tuple[Any, str]:
    """The object of entry point ``name`` of :data:`ENTRY_POINT_GROUP`, and its origin."""
    from hil.control.registry import LAWS

    found = [ep for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP) if ep.name == name]
    if not found:
        raise top.error(
            "law",
            f"no built-in law and no {ENTRY_POINT_GROUP!r} entry point named {name!r} "
            f"(built-in: {', '.join(sorted(LAWS))}; or give module:factory)",
        )
    values = {ep.value for ep in found}
    if len(values) > 1:
        raise top.error(
            "law", f"entry point {name!r} of {ENTRY_POINT_GROUP!r} is ambiguous: {', '.join(sorted(values))}"
        )
    entry = found[0]
    try:
        return entry.load(), f"entry point {name} = {entry.value}"
    except Exception as error:  # noqa: BLE001 - a broken installed package
        raise top.error(
            "law", f"entry point {name!r} ({entry.value}) does not load: {type(error).__name__}: {one_line(str(error))}"
        ) from None


def find_law(top: Table, ref: str, robot: RobotModel) -> tuple[Law, str]:
    """The :class:`Law` that ``law = ref`` names, and where it came from.

    Raises
    ------
    ConfigError
        Naming the file and ``law``: no such module, attribute or entry point, a factory
        that fails or returns no ``Law``, a law that declares no parameters.
    """
    if ":" in ref:
        module_name, _, dotted = ref.partition(":")
        if not all(part.isidentifier() for part in module_name.split(".") + dotted.split(".")):
            raise top.error("law", f"expected module:attribute (dotted Python names), got {ref!r}")
        module = _import(top, module_name)
        value, origin = _attribute(top, module, dotted, ref), str(getattr(module, "__file__", module_name))
    else:
        value, origin = _entry_point(top, ref)
    if not isinstance(value, Law):
        if not callable(value):
            raise top.error("law", f"{ref!r} is a {type(value).__name__}, not a hil.laws.Law or a factory")
        try:
            value = value(robot)
        except Exception as error:  # noqa: BLE001 - the factory's failure is the file's problem
            raise top.error("law", f"factory {ref!r} failed: {type(error).__name__}: {one_line(str(error))}") from None
        if not isinstance(value, Law):
            raise top.error("law", f"factory {ref!r} returned a {type(value).__name__}, not a hil.laws.Law")
    if not value.parameters:
        raise top.error("law", f"law {ref!r} declares no parameters (hil.laws.Parameter): nothing to configure or tune")
    return value, origin


# -- its parameters ---------------------------------------------------------------------------


def read_params(table: Table, definition: Law, ref: str) -> dict[str, Value]:
    """The declared parameters' values from ``table`` (``[params]``), checked.

    Raises
    ------
    ConfigError
        Naming the key: unknown, missing without a default, not a number or not two, NaN,
        ±inf, outside the bounds.
    """
    values: dict[str, Value] = {}
    for parameter in definition.parameters:
        name = parameter.name
        if not table.has(name):
            if parameter.default is None:
                raise table.error(name, f"missing key: law {ref!r} needs {parameter.describe()}")
            values[name] = _default(parameter)
            continue
        numbers = table.numbers(name, 2) if parameter.per_joint else (table.number(name),)
        index = parameter.outside(numbers)
        if index is not None:
            key = f"{name}[{index}]" if parameter.per_joint else name
            raise table.error(key, f"must be in {parameter.bounds_text(index)}, got {numbers[index]!r}")
        values[name] = (numbers[0], numbers[1]) if parameter.per_joint else numbers[0]
    table.finish()
    return values


def _default(parameter: Parameter) -> Value:
    """A parameter's default as its value type (a float, or two for a per-joint one)."""
    default = parameter.default
    assert default is not None
    if isinstance(default, (int, float)):
        return (float(default), float(default)) if parameter.per_joint else float(default)
    return (float(default[0]), float(default[1]))


# -- the guard around the step ------------------------------------------------------------------


def guarded_step(step: Step, name: str) -> LawFunction:
    """``step`` as a :data:`hil.control.base.LawFunction` that checks its inputs like the built-in
    laws (:class:`hil.control.base.NonFiniteInputError`) and turns whatever goes wrong inside
    into a :class:`LawError` naming the law ``name``: an exception (its one line), or a result
    that is not ``(tau, memory)`` with two torques. Torques come back as two floats; a NaN or
    ±inf among them is left to the caller's non-finite-torque check."""

    def law(q: Vec2, dq: Vec2, ref: Reference, params: Any, memory: Any) -> tuple[Vec2, Any]:
        check_finite(q, dq, ref)
        try:
            result = step(q, dq, ref, params, memory)
        except Exception as error:  # noqa: BLE001 - the guard's purpose: any failure of the law stops the run
            raise LawError(f"law {name} raised {type(error).__name__}: {one_line(str(error))}") from error
        try:
            tau, memory = result
            tau1, tau2 = tau
            return (float(tau1), float(tau2)), memory
        except (TypeError, ValueError):
            raise LawError(
                f"law {name} returned {_shape(result)}; expected (tau, memory) with tau two joint torques [N·m]"
            ) from None

    law.__name__ = law.__qualname__ = f"guarded {name}"
    return law


def _shape(result: Any) -> str:
    """A short description of what a step returned."""
    try:
        tau = result[0]
        shape = getattr(tau, "shape", None)
        size = f"shape {shape}" if shape is not None else f"{len(tau)} values"
        return f"tau of {size} ({type(tau).__name__})"
    except Exception:  # noqa: BLE001 - describing, not checking
        text = repr(result)
        return f"{type(result).__name__} {text[:60]}{'…' if len(text) > 60 else ''}"


# -- the controller ----------------------------------------------------------------------------


def user_controller(top: Table, robot: Robot, ref: str) -> UserController:
    """Bind the controller file ``top`` whose ``law`` is ``ref`` (not a built-in) to ``robot``.

    The caller has read ``name``, ``law``, ``robot`` and ``description`` and checked the pairing;
    this reads ``[params]`` and ``budget_s`` and finishes ``top``.
    """
    model = RobotModel.of(robot)
    definition, origin = find_law(top, ref, model)
    values = read_params(top.table("params", optional=True), definition, ref)
    budget = top.number("budget_s", positive=True) if top.has("budget_s") else None
    top.finish()
    name = top.string("name")
    return UserController(
        name=name,
        law=guarded_step(definition.step, f"{ref!r} of controller {name!r}"),
        params=Params(model, values),
        space=definition.space,
        robot=robot.name,
        description=top.string("description", "") or definition.description,
        batch=definition.batch,
        law_ref=ref,
        origin=origin,
        definition=definition,
        memory0=definition.initial_memory,
        budget_s=budget,
    )


__all__ = [
    "DEFAULT_BUDGET_FRACTION",
    "ENTRY_POINT_GROUP",
    "LawError",
    "OVERRUN_CYCLES",
    "UserController",
    "budget_ns",
    "find_law",
    "guarded_step",
    "law_summary",
    "read_params",
    "user_controller",
]
