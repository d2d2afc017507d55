"""The Zenoh key expressions of a rig: the service's public interface (docs/zenoh.md, "The public interface").

Everything a rig publishes or answers lives under ``hil/<rig>/``, where ``<rig>`` is the rig
file's ``name`` (``scara``, ``cicese``).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from enum import StrEnum


class Verb(StrEnum):
    """A mode command of ``hil/<rig>/cmd/<verb>`` (the member's value is the key chunk)."""

    START = "start"
    STOP = "stop"
    ESTOP = "estop"
    CLEAR_FAULT = "clear-fault"
    SET_CONTROLLER = "set-controller"
    SET_GAINS = "set-gains"
    SET_TRAJECTORY = "set-trajectory"


#: Mode commands a controller service answers on ``hil/<rig>/cmd/<verb>``.
VERBS: tuple[Verb, ...] = tuple(Verb)

#: What a rig name may be: one key-expression chunk without wildcards or separators.
_RIG_NAME = re.compile(r"^[A-Za-z0-9_.\-]+$")


def check_rig_name(name: str) -> str:
    """``name`` if it can be a key-expression chunk, else ValueError naming it."""
    if not _RIG_NAME.match(name):
        raise ValueError(f"rig name {name!r} cannot be a Zenoh key chunk (letters, digits, '_', '-', '.' only)")
    return name


@dataclass(frozen=True)
class RigKeys:
    """The key expressions of one rig.

    Attributes
    ----------
    rig
        The rig's name.
    """

    rig: str

    @property
    def prefix(self) -> str:
        """``hil/<rig>``."""
        return f"hil/{self.rig}"

    @property
    def all(self) -> str:
        """Everything of this rig: ``hil/<rig>/**`` (what the recorder subscribes to)."""
        return f"{self.prefix}/**"

    @property
    def state(self) -> str:
        """One sample per control cycle (:mod:`hil.telemetry.state`)."""
        return f"{self.prefix}/state"

    @property
    def status(self) -> str:
        """Mode, controller, drives: on every change and at 1 Hz (JSON)."""
        return f"{self.prefix}/status"

    @property
    def stats(self) -> str:
        """Loop timing, bus load, telemetry drops: at 1 Hz (JSON)."""
        return f"{self.prefix}/stats"

    @property
    def events(self) -> str:
        """Faults, mode changes, command results, run results (JSON, foxglove.Log fields)."""
        return f"{self.prefix}/events"

    @property
    def config(self) -> str:
        """A queryable: the service's rig, robot, controller and gains now (JSON)."""
        return f"{self.prefix}/config"

    @property
    def commands(self) -> str:
        """The queryable of every verb: ``hil/<rig>/cmd/*``."""
        return f"{self.prefix}/cmd/*"

    def command(self, verb: str) -> str:
        """``hil/<rig>/cmd/<verb>``."""
        return f"{self.prefix}/cmd/{verb}"

    @property
    def alive(self) -> str:
        """Every liveliness token of this rig: ``hil/<rig>/alive/*``."""
        return f"{self.prefix}/alive/*"

    def alive_token(self, process: str) -> str:
        """``hil/<rig>/alive/<process>`` (``controller``, ``emulator``, ``recorder``)."""
        return f"{self.prefix}/alive/{process}"


def verb_of(key_expr: str) -> str:
    """The last chunk of a ``hil/<rig>/cmd/<verb>`` key expression."""
    return str(key_expr).rsplit("/", 1)[-1]


def rig_of(key_expr: str) -> str | None:
    """The ``<rig>`` chunk of a ``hil/<rig>/...`` key expression, or None."""
    parts = str(key_expr).split("/")
    return parts[1] if len(parts) > 2 and parts[0] == "hil" else None
