"""What clients see of the controller service: the ``status`` message, the ``config`` reply, and
the description of a run in its ``run-start`` event.

The status is a dataclass (:class:`ServiceStatus`); its JSON form (:meth:`ServiceStatus.as_dict`)
has the keys, order and values the message always had.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from pathlib import PurePath
from typing import TYPE_CHECKING, Any

from hil.control.base import Controller
from hil.control.gains import gains_of
from hil.control.user_laws import law_summary
from hil.supervisor import Mode
from hil.trajectories.base import Trajectory

if TYPE_CHECKING:
    from hil.service.controller_service import ControllerService


def json_ready(value: Any) -> Any:
    """``value`` with every path made a string, recursively (a rig's ``path``, a protocol's EDS
    file), so that the config reply is JSON whatever the protocol's settings hold."""
    if isinstance(value, dict):
        return {key: json_ready(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_ready(item) for item in value]
    return str(value) if isinstance(value, PurePath) else value


@dataclass(frozen=True)
class DriveState:
    """One drive in the status (:class:`drivers.interface.DriveStatus`): its node id, joint name,
    whether it answered, its protocol's state name, its fault as text, and its measured motor
    current [A] (None where it reports none)."""

    node: int
    joint: str
    seen: bool
    state: str
    fault: str
    current_a: float | None


@dataclass(frozen=True)
class ServiceStatus:
    """The ``hil/<rig>/status`` message.

    Attributes
    ----------
    rig, mode, holding
        The rig's name, the service's mode, and whether idle holds the last point.
    controller, space, trajectory
        The law (and its space) and the trajectory of the run, or of the next one.
    run
        Runs started so far.
    cycle, t_s
        The last cycle published, and its time [s] (None before the first).
    end_of_run, timing
        The rig's ``[service] end_of_run`` and its timing (``realtime`` or ``lockstep``).
    stop_reason
        Why the last run stopped, or why the mode is fault or estop.
    drives
        Each drive's state.
    bad_frames
        Rejected frames per kind.
    stamp_ns
        Monotonic [ns] when the status was taken.
    """

    rig: str
    mode: Mode
    holding: bool
    controller: str
    space: str
    trajectory: str
    run: int
    cycle: int | None
    t_s: float | None
    end_of_run: str
    timing: str
    stop_reason: str | None
    drives: list[DriveState]
    bad_frames: dict[str, int]
    stamp_ns: int

    def as_dict(self) -> dict[str, Any]:
        """The JSON form: the fields in their order, the drives as objects."""
        return dataclasses.asdict(self)


def status_of(service: ControllerService) -> ServiceStatus:
    """The service's status now."""
    drives = [
        DriveState(status.node, status.joint, status.seen, status.state, status.fault, status.current_a)
        for status in service.drives.drive_status()
    ]
    cycle = service.publisher.last_cycle if service.publisher else None
    rig = service.rig
    return ServiceStatus(
        rig=rig.name,
        mode=service.mode,
        holding=service.holding,
        controller=service.controller.name,
        space=service.controller.space,
        trajectory=service.trajectory.name,
        run=service.run_number,
        cycle=cycle,
        t_s=None if cycle is None else cycle * rig.period_s,
        end_of_run=rig.service.end_of_run,
        timing=rig.timing,
        stop_reason=service.stop_reason,
        drives=drives,
        bad_frames=dict(service.drives.health.rejected),
        stamp_ns=time.monotonic_ns(),
    )


def config_of(service: ControllerService) -> dict[str, Any]:
    """The ``hil/<rig>/config`` reply: rig, robot, controller, gains, trajectory."""
    rig, controller = service.rig, service.controller
    return {
        "rig": json_ready(dataclasses.asdict(rig)),
        "robot": service.robot.name,
        "controller": controller.name,
        "controller_description": controller.description,
        "space": controller.space,
        "gains": gains_of(controller),
        "trajectory": service.trajectory.name,
        "duration_s": service.trajectory.duration_s,
        "period_s": rig.period_s,
        "timing": rig.timing,
        **law_summary(controller),  # a user law: which, from where, its parameters
    }


def run_description(
    service: ControllerService, run: int, controller: Controller, trajectory: Trajectory
) -> dict[str, Any]:
    """The ``run-start`` event's data: what run ``run`` is."""
    rig = service.rig
    return {
        "run": run,
        "rig": rig.name,
        "robot": service.robot.name,
        "controller": controller.name,
        "space": controller.space,
        "trajectory": trajectory.name,
        "duration_s": trajectory.duration_s,
        "period_s": rig.period_s,
        "timing": rig.timing,
        "gains": gains_of(controller),
        "end_of_run": rig.service.end_of_run,
        **law_summary(controller),
    }
