"""What each mode command does: checked against the mode, the law and the trajectory, then
answered at once or handed to the loop or the main thread (:mod:`hil.service.handoff`).

One method per verb (:class:`Dispatcher`); a command that cannot be carried out is refused with
the reason, and the mode is left as it was. Commands are checked one at a time, under the
service's command lock; waiting for the loop's or the main thread's answer releases it.
"""

from __future__ import annotations

import time
from collections import OrderedDict
from typing import TYPE_CHECKING, Any, Callable

from hil.control import PairingError, load_controller
from hil.control.base import Controller
from hil.control.gains import GainError, gains_of, with_gains
from hil.loop.requests import ClearFaultRequest, LoopRequest, StartRequest, StopRequest, SwitchRequest
from hil.run.start import StartError, TrajectoryError, check_reachable
from hil.service.commands import Command
from hil.service.handoff import Handoff
from hil.supervisor import LATCHED, Mode
from hil.telemetry import messages
from hil.telemetry.keys import Verb
from hil.trajectories import load_trajectory
from hil.trajectories.base import Trajectory
from hil_common.config import ConfigError

if TYPE_CHECKING:
    from hil.service.controller_service import ControllerService

#: How many trajectories found reachable are remembered (a start of one is not checked again).
CHECKS_KEPT = 16

#: Errors of a controller or trajectory name that refuse a command (their text is the reason).
SETUP_ERRORS = (ConfigError, PairingError, TrajectoryError, StartError, GainError, ValueError)

Reply = dict[str, Any]


def check_pair(controller: Controller, trajectory: Trajectory) -> None:
    """Refuse a law and a trajectory of different spaces (:class:`TrajectoryError`)."""
    if controller.space != trajectory.space:
        raise TrajectoryError(
            f"controller {controller.name} works in {controller.space} space but trajectory {trajectory.name} "
            f"is in {trajectory.space} space"
        )


class Dispatcher:
    """Carries out the checked commands of one service (not the estop: it has a path of its own).

    Parameters
    ----------
    service
        The service whose mode, law and trajectory the commands read and change.
    handoff
        Where requests for the loop and the main thread go.
    """

    def __init__(self, service: ControllerService, handoff: Handoff) -> None:
        self.service = service
        self.handoff = handoff
        #: Trajectories (with the map workspaces) found reachable, the latest last.
        self._reachable: OrderedDict[Any, None] = OrderedDict()
        self._verbs: dict[str, Callable[[Command, int, bool], Reply]] = {
            Verb.CLEAR_FAULT: self._clear_fault,
            Verb.START: self._start,
            Verb.STOP: self._stop,
            Verb.SET_TRAJECTORY: self._set_trajectory,
            Verb.SET_CONTROLLER: self._set_controller,
            Verb.SET_GAINS: self._set_controller,
        }

    def dispatch(self, command: Command, deadline_ns: int) -> Reply:
        """The reply to ``command``, carried out by ``deadline_ns`` [monotonic ns] or refused."""
        handler = self._verbs.get(command.verb)
        if handler is None:  # parse_command knows every verb
            return messages.reply_refused(command.verb, f"{command.verb} is not handled")
        service = self.service
        # A loop runs (enabling, running or holding): it takes the command at a cycle boundary.
        # Read before a law or trajectory is loaded: an estop meanwhile refuses the switch.
        running = service.mode in (Mode.ENABLING, Mode.RUNNING) or service.holding
        return handler(command, deadline_ns, running)

    def _clear_fault(self, command: Command, deadline_ns: int, running: bool) -> Reply:
        mode = self.service.mode
        if mode not in LATCHED:
            return messages.reply_ok(command.verb, f"no fault to clear (mode {mode})")
        return self._on_main(ClearFaultRequest(), command.verb, deadline_ns)

    def _start(self, command: Command, deadline_ns: int, running: bool) -> Reply:
        service, verb = self.service, command.verb

        def refuse(reason: str) -> Reply:
            return messages.reply_refused(verb, reason)

        if service.mode in LATCHED:
            return refuse(f"in {service.mode} ({service.stop_reason}): clear-fault first")
        if service.mode in (Mode.ENABLING, Mode.RUNNING):
            return refuse(f"already {service.mode} run {service.run_number}: stop first")
        try:
            controller, trajectory = self._setup(command.args)
        except SETUP_ERRORS as error:
            return refuse(str(error))
        # the check may take seconds (a 10-minute trajectory): what came meanwhile wins
        if service.mode in LATCHED:
            return refuse(
                f"{service.mode} while the start was being checked ({service.stop_reason}): clear-fault first"
            )
        if time.monotonic_ns() > deadline_ns:
            return refuse("not carried out: its deadline passed while the trajectory was being checked")
        request = StartRequest(controller, trajectory, command.args)
        if service.holding:
            return self._on_loop(request, verb, deadline_ns)
        return self._on_main(request, verb, deadline_ns)

    def _stop(self, command: Command, deadline_ns: int, running: bool) -> Reply:
        if not running:
            return messages.reply_ok(command.verb, f"nothing to stop (mode {self.service.mode}, drives disabled)")
        return self._on_loop(StopRequest(), command.verb, deadline_ns)

    def _set_trajectory(self, command: Command, deadline_ns: int, running: bool) -> Reply:
        service, verb, args = self.service, command.verb, command.args
        if running:
            return messages.reply_refused(
                verb, 'cannot change the trajectory of a run: stop first, or start with {"trajectory": …}'
            )
        try:
            trajectory = load_trajectory(args["trajectory"], args.get("duration_s"))
            check_pair(service.controller, trajectory)
        except SETUP_ERRORS as error:
            return messages.reply_refused(verb, str(error))
        service.trajectory_name, service.duration_s, service.trajectory = (
            args["trajectory"],
            args.get("duration_s"),
            trajectory,
        )
        service.changed()
        return messages.reply_ok(verb, f"trajectory {trajectory.name} ({trajectory.duration_s:g} s) for the next start")

    def _set_controller(self, command: Command, deadline_ns: int, running: bool) -> Reply:
        """``set-controller`` and ``set-gains``: the next run's law, or a bumpless switch of the
        running one."""
        service, verb, args = self.service, command.verb, command.args
        try:
            if verb == Verb.SET_CONTROLLER:
                controller = load_controller(args["controller"], service.robot)
            else:
                controller = with_gains(service.controller, args)
            check_pair(controller, service.trajectory)
        except SETUP_ERRORS as error:
            return messages.reply_refused(verb, str(error))
        if running:
            reply = self._on_loop(SwitchRequest(controller), verb, deadline_ns)
        else:
            reply = messages.reply_ok(verb, f"{controller.name} for the next start")
        if reply["ok"]:
            service.controller = controller
            reply["gains"] = gains_of(controller)
            service.event(
                messages.EventKind.CONTROLLER,
                f"controller {controller.name}, gains {gains_of(controller)}",
                controller=controller.name,
                gains=gains_of(controller),
            )
            service.changed()
        return reply

    # -- a start's checks ----------------------------------------------------------------

    def _setup(self, args: dict[str, Any]) -> tuple[Controller, Trajectory]:
        """The controller and trajectory a ``start`` asks for, checked against each other."""
        service = self.service
        controller = load_controller(args["controller"], service.robot) if "controller" in args else service.controller
        if "trajectory" in args or "duration_s" in args:
            trajectory = load_trajectory(
                args.get("trajectory", service.trajectory_name), args.get("duration_s", service.duration_s)
            )
        else:
            trajectory = service.trajectory
        check_pair(controller, trajectory)
        self._check_reachable(controller, trajectory)
        return controller, trajectory

    def _check_reachable(self, controller: Controller, trajectory: Trajectory) -> None:
        """:func:`hil.run.start.check_reachable`, once per trajectory and map workspaces: a
        10-minute trajectory has 600 000 points to check at 1 ms, which took 6–17 s here."""
        key: Any = (trajectory, trajectory.duration_s, tuple(m.workspace for m in controller.maps))
        try:
            known = key in self._reachable
        except TypeError:  # a trajectory that is not a frozen dataclass: check every time
            known, key = False, None
        if known:
            return
        robot = self.service.robot
        check_reachable(robot.arm, trajectory, robot.min_abs_sin_q2, trajectory.duration_s, controller.maps)
        if key is not None:
            self._reachable[key] = None
            while len(self._reachable) > CHECKS_KEPT:
                self._reachable.popitem(last=False)

    # -- waiting for the loop or the main thread -----------------------------------------

    def _on_loop(self, request: LoopRequest, verb: str, deadline_ns: int) -> Reply:
        self.handoff.to_loop_or_main(request)  # the run may have ended since the mode was read
        return self._wait(request, verb, deadline_ns)

    def _on_main(self, request: LoopRequest, verb: str, deadline_ns: int) -> Reply:
        self.handoff.to_main(request)
        return self._wait(request, verb, deadline_ns)

    def _wait(self, request: LoopRequest, verb: str, deadline_ns: int) -> Reply:
        """The answer to ``request`` by its deadline; past it, the request is withdrawn (never
        carried out later) unless it is committed, and then its answer is awaited."""
        service = self.service
        service.command_lock.release()  # the main thread and the loop do not need it, but may be slow
        try:
            answered = self.handoff.wait(request, deadline_ns)
        finally:
            service.command_lock.acquire()
        if not answered:
            return messages.reply_refused(verb, f"not carried out: its deadline passed first (mode {service.mode})")
        if request.ok:
            return messages.reply_ok(verb, request.message, run=service.run_number)
        return messages.reply_refused(verb, request.message)
