"""The controller service: a long-lived controller for one rig, steered by mode commands.

Modes (``status.mode``) are those of the supervisor's one state machine
(:mod:`hil.supervisor`): idle → enabling → running → stopping → idle, with fault and
estop reachable from every mode and left only by ``clear-fault``. ``enabling`` is the time
between a start and the drives confirming ENABLE; ``stopping`` the time between a stop or
estop and the drives confirming DISABLE. Any limit of the rig's ``[safety]`` the loop sees
broken ends the run within the cycle (:mod:`hil.loop.limits`) and puts the service in fault,
with a ``fault`` event that names the limit and the time to safe.
After a trajectory's end or a ``stop`` the rig's ``[service] end_of_run`` decides: ``hold``
keeps the loop running on the last point (status: idle, holding) until ``stop`` disables the
drives or ``start`` begins the next run with the drives still enabled; ``disable`` zeroes
the current and disables the drives at once. There is no automatic resume from fault or
estop: ``clear-fault``, then ``start``.

Threads: the caller's thread owns the bus and runs :meth:`ControllerService.serve` (the
control loop while running; between runs it drains the bus and waits for work). Commands
arrive from the Zenoh endpoint's threads through :meth:`ControllerService.handle`, which checks
them one at a time (``command_lock``), and queues for the main thread or the loop what must happen
on the bus; it answers once it happened. A command has a deadline (its sender's timeout): one
not carried out by then is withdrawn and never carried out later, and a start whose deadline
passed before the drives answered does not enable them.

The **estop** has a path of its own (:meth:`ControllerService.estop`) that takes no lock a
command holds while it is checked: it latches the mode at once, and puts the estop first in
the running loop's requests (taken at its next cycle boundary) or, between runs, on the main
thread's queue; whatever is being checked or queued, its reply says when the zero current
went out. Telemetry goes through the :class:`hil.telemetry.publisher.TelemetryPublisher`.

This module holds the entry points, the main thread and the mode; the rest is split by job:
:mod:`hil.service.dispatch` (what each command does), :mod:`hil.service.handoff` (requests
between the threads), :mod:`hil.service.runs` (a run's start, hooks, end and summary) and
:mod:`hil.service.status` (the status, config and run-start messages).
"""

from __future__ import annotations

import queue
import threading
import time
from contextlib import nullcontext
from typing import Any

import can

from drivers.interface import DriveError
from drivers.registry import open_drives
from drivers.rig import Rig
from hil.control import load_controller
from hil.control.base import Controller
from hil.loop.outcome import LoopOutcome, StopKind
from hil.loop.realtime import short_switch_interval
from hil.loop.requests import ClearFaultRequest, EstopRequest, LoopRequest, StartRequest, StopCause, StopRequest
from hil.service.commands import CommandError, estop_reason, parse_command, printable
from hil.service.dispatch import Dispatcher, check_pair
from hil.service.handoff import COMMITTED_WAIT_S, Handoff
from hil.service.runs import RunLifecycle
from hil.service.status import config_of, json_ready, status_of
from hil.supervisor import LATCHED, Mode, Supervisor, TransitionRefused
from hil.telemetry import messages
from hil.telemetry.keys import Verb
from hil.telemetry.publisher import TelemetryPublisher
from hil.trajectories import load_trajectory
from hil.trajectories.base import Trajectory
from hil_common.robots import Robot, load_robot

__all__ = ["COMMAND_TIMEOUT_S", "COMMITTED_WAIT_S", "ControllerService", "json_ready"]

#: A command's deadline when its sender gives none: this long after it arrived [s].
COMMAND_TIMEOUT_S = 10.0
#: Between runs, the main thread drains the bus in slices this long [s]; an estop waits at
#: most one slice for it.
IDLE_SLICE_S = 0.001
#: How long an estop's reply waits for the zero current to go out [s]; the mode is latched
#: at once, so a later reply says so instead.
ESTOP_REPLY_S = 1.0


class ControllerService:
    """One rig's controller, between and during runs.

    Parameters
    ----------
    rig
        The rig (bus, drives, period, end-of-run behaviour).
    bus
        The drive bus (owned by the caller, used only from the thread that runs :meth:`serve`).
    publisher
        Telemetry out; :meth:`attach` gives it this service's status.
    controller, trajectory
        The first run's law and trajectory: names or files, or loaded ones (default: the
        rig's and the robot's).
    duration_s
        Run length override [s] for a trajectory given by name (default: the trajectory's).
    ideal_sensors
        Whether ``rig`` has ideal sensors (:meth:`drivers.rig.Rig.with_ideal_sensors`), for results.
    start
        Where the arm starts, for results (``measured``: wherever the previous run left it).
    """

    def __init__(
        self,
        rig: Rig,
        bus: can.BusABC,
        controller: str | Controller | None = None,
        trajectory: str | Trajectory | None = None,
        duration_s: float | None = None,
        ideal_sensors: bool = False,
        start: str = "measured",
    ) -> None:
        self.rig = rig
        self.ideal_sensors = ideal_sensors
        self.start = start
        self.robot: Robot = load_robot(rig.robot)
        self.controller: Controller = (
            controller
            if isinstance(controller, Controller)
            else load_controller(controller or rig.controller, self.robot)
        )
        self.duration_s = duration_s
        if trajectory is None or isinstance(trajectory, str):
            self.trajectory_name = trajectory or self.robot.trajectory
            self.trajectory: Trajectory = load_trajectory(self.trajectory_name, duration_s)
        else:
            self.trajectory_name, self.trajectory = trajectory.name, trajectory
            self.duration_s = trajectory.duration_s
        check_pair(self.controller, self.trajectory)
        #: The rig's drives (:class:`drivers.interface.DriveBus` of its protocol), one for all runs.
        self.drives = open_drives(bus, rig)
        self.realtime = rig.timing == "realtime"
        self.supervisor = Supervisor()
        self.run_number = 0
        self.last_result: dict[str, Any] | None = None
        self.results: list[dict[str, Any]] = []
        #: The last run's outcome (its stop kind and time to safe, for the fault scenarios).
        self.last_outcome: LoopOutcome | None = None
        self.publisher: TelemetryPublisher | None = None
        # Commands are carried out one at a time (command_lock, held while one is checked, e.g. a
        # controller file loaded); the loop, the main thread and the estop only ever take
        # state_lock, for a few assignments, so a slow command never stalls a cycle or an estop.
        self.command_lock = threading.RLock()
        self.state_lock = threading.Lock()
        #: Monotonic [ns] of the main thread's last zero currents (an estop between runs).
        self._zeroed_ns: int | None = None
        self._handoff = Handoff(self.state_lock)
        self._dispatcher = Dispatcher(self, self._handoff)
        self._runs = RunLifecycle(self, self._handoff)

    @property
    def mode(self) -> Mode:
        """The supervisor's mode (:class:`hil.supervisor.Mode`)."""
        return self.supervisor.mode

    @property
    def holding(self) -> bool:
        """Idle, with the loop holding the last point under control."""
        return self.supervisor.holding

    @property
    def stop_reason(self) -> str | None:
        """Why the last run stopped, or why the mode is fault or estop."""
        return self.supervisor.stop_reason

    def attach(self, publisher: TelemetryPublisher) -> None:
        """Publish through ``publisher`` (its status callback is :meth:`status`)."""
        self.publisher = publisher

    # -- what clients see ----------------------------------------------------------------

    def status(self) -> dict[str, Any]:
        """The ``hil/<rig>/status`` message now (:class:`hil.service.status.ServiceStatus`)."""
        return status_of(self).as_dict()

    def config(self) -> dict[str, Any]:
        """The ``hil/<rig>/config`` reply: rig, robot, controller, gains, trajectory."""
        return config_of(self)

    # -- commands (any thread) -----------------------------------------------------------

    def handle(self, verb: str, payload: bytes, deadline_ns: int | None = None) -> dict[str, Any]:
        """Carry out one mode command; returns the reply (``ok``, and ``message`` or ``reason``).

        Parameters
        ----------
        verb, payload
            The command (:func:`hil.service.commands.parse_command`); ``estop`` goes to
            :meth:`estop` whatever its payload.
        deadline_ns
            Monotonic [ns] after which its sender no longer waits (default: now +
            :data:`COMMAND_TIMEOUT_S`): a command not carried out by then is refused and
            withdrawn, never carried out later.

        Never raises: a command that cannot be carried out is refused with the reason, the
        mode is left as it was, and an event says so.
        """
        if verb == Verb.ESTOP:
            return self.estop(estop_reason(payload))
        if deadline_ns is None:
            deadline_ns = time.monotonic_ns() + int(COMMAND_TIMEOUT_S * 1e9)
        try:
            command = parse_command(verb, payload)
            with self.command_lock:
                if time.monotonic_ns() > deadline_ns:  # it waited for the commands before it
                    reply = messages.reply_refused(verb, "not carried out: its deadline passed while it was queued")
                else:
                    reply = self._dispatcher.dispatch(command, deadline_ns)
        except CommandError as error:
            reply = messages.reply_refused(verb, str(error))
        except Exception as error:  # noqa: BLE001 - a reply, never a dead endpoint
            reply = messages.reply_refused(verb, f"internal error: {type(error).__name__}: {error}")
        self._finish_reply(verb, reply, payload)
        return reply

    def _finish_reply(self, verb: str, reply: dict[str, Any], payload: bytes) -> None:
        """The mode goes into the reply, the client's text comes out printable, an event says it."""
        reply["mode"] = self.mode
        for key in ("message", "reason"):
            if isinstance(reply.get(key), str):
                reply[key] = printable(reply[key], 1000)
        self.event(
            messages.EventKind.COMMAND,
            f"{verb}: " + (reply.get("message") or f"refused: {reply.get('reason')}"),
            "info" if reply["ok"] else "warning",
            verb=verb,
            ok=reply["ok"],
            reason=reply.get("reason"),
            payload=printable(payload.decode(errors="replace")),
        )

    def estop(self, reason: str) -> dict[str, Any]:
        """Emergency stop, from any thread, whatever else is queued or being checked: never
        refused, and it takes no lock a command holds.

        The mode is latched to ``estop`` at once (nothing started after this can enable the
        drives); the running loop (enabling, running or holding) takes the estop first at its
        next cycle boundary, else the main thread does at once. The reply waits up to
        :data:`ESTOP_REPLY_S` for the zero current to be sent and gives its monotonic time
        (``zeroed_ns``, this host's clock).

        Parameters
        ----------
        reason
            Why (printable: :func:`hil.service.commands.estop_reason`); in the mode's reason.
        """
        received_ns = time.monotonic_ns()
        reason = printable(reason)
        request = EstopRequest(reason)
        self._handoff.to_loop_or_main(request, first=True)
        self.set_mode(Mode.ESTOP, f"estop: {reason}")
        if request.done.wait(ESTOP_REPLY_S):
            reply = messages.reply_ok(
                Verb.ESTOP, request.message, received_ns=received_ns, zeroed_ns=request.zeroed_ns, run=self.run_number
            )
        else:
            reply = messages.reply_ok(
                Verb.ESTOP,
                f"estop latched; zero current and DISABLE not yet confirmed within "
                f"{ESTOP_REPLY_S:g} s (mode estop: nothing can enable the drives)",
                received_ns=received_ns,
                zeroed_ns=None,
                run=self.run_number,
            )
        self._finish_reply(Verb.ESTOP, reply, reason.encode())
        return reply

    def on_zenoh_link(self, up: bool) -> None:
        """The Zenoh session lost its last router (``up`` False) or has one again: an event,
        and with the rig's ``zenoh_loss = "stop"`` a running run is stopped as a ``stop``
        command would (commands, estop included, cannot reach the service meanwhile)."""
        policy = self.rig.service.zenoh_loss
        if up:
            self.event(messages.EventKind.ZENOH_LINK, "Zenoh router reachable", "info", up=True, policy=policy)
            return
        self.event(
            messages.EventKind.ZENOH_LINK,
            f"Zenoh link lost: no router reachable ({policy})",
            "warning",
            up=False,
            policy=policy,
        )
        if policy == "stop" and self.mode == Mode.RUNNING:  # a hold goes on: its stop would disable
            self._handoff.to_loop_or_main(StopRequest(cause=StopCause.ZENOH_LOSS))

    # -- the main thread -----------------------------------------------------------------

    def serve(self, shutdown: threading.Event) -> None:
        """Run until ``shutdown`` is set: runs when started, the bus drained in between.

        On the way out the drives get zero current and DISABLE (whatever the mode): a run or
        a hold in progress when ``shutdown`` is set is stopped at its next cycle boundary.
        """
        threading.Thread(target=self._stop_on, args=(shutdown,), name="hil-shutdown", daemon=True).start()
        # Realtime, between runs too: an estop's thread gets the interpreter lock within 0.5 ms
        # rather than CPython's 5 ms (a run's loop takes the same interval while it is paced).
        with short_switch_interval() if self.realtime else nullcontext():
            self._serve(shutdown)

    def _serve(self, shutdown: threading.Event) -> None:
        try:
            while not shutdown.is_set():
                try:
                    request = self._handoff.main.get(timeout=IDLE_SLICE_S)
                except queue.Empty:
                    self._drain()
                    continue
                self._carry_out(request)
        finally:
            self.disable_drives()

    def _stop_on(self, shutdown: threading.Event) -> None:
        # The main thread sees ``shutdown`` only between runs; a run (or a hold, which lasts
        # until a command) must be told. Queued even when idle: a start taken just now still
        # meets it at its first cycle boundary.
        shutdown.wait()
        self._handoff.stop_first(StopRequest(cause=StopCause.SHUTDOWN))

    def run_once(self, request: LoopRequest) -> None:
        """Carry out one main-thread request now (``hil demo`` starts its run this way)."""
        self._carry_out(request)

    def _carry_out(self, request: LoopRequest) -> None:
        if isinstance(request, EstopRequest):  # never withdrawn; again after a loop took it is harmless
            self.disable_drives()
            self.set_mode(Mode.ESTOP, f"estop: {request.reason}")
            if not request.done.is_set():
                request.zeroed_ns = self._zeroed_ns
                request.answer(True, "drives zeroed and disabled")
            return
        if not request.claim(commit=not isinstance(request, StartRequest)):  # its sender gave up
            return
        if isinstance(request, StartRequest):
            if self.mode in LATCHED:  # an estop or fault came after it was checked
                request.answer(False, f"in {self.mode} ({self.stop_reason}): clear-fault first")
                return
            self._runs.runs(request)
        elif isinstance(request, ClearFaultRequest):
            self._clear_fault(request)
        elif isinstance(request, StopRequest):  # the run it meant ended meanwhile
            request.answer(True, f"nothing to stop (mode {self.mode}, drives disabled)")
        else:
            request.answer(False, f"{request.verb}: the run ended before it was applied")

    def _drain(self) -> None:
        try:
            self.drives.idle(IDLE_SLICE_S)
        except can.CanError as error:
            self._fault(f"bus error between runs: {error}")
        if self.drives.health.bus_off and self.mode not in LATCHED:
            # seen now rather than at the next start: the operator clears it knowingly
            self._fault(
                "bus-off between runs: the CAN controller reported bus-off (error frame class 0x40)", StopKind.BUS_OFF
            )

    def _clear_fault(self, request: LoopRequest) -> None:
        try:
            self.drives.clear_fault(self.rig.loop.startup_timeout_s)  # also forgets a bus-off the operator saw
        except (DriveError, can.CanError) as error:
            request.answer(False, f"the drives did not clear their fault: {error}")
            return
        self.set_mode(Mode.IDLE, None, clearing=True)
        request.answer(True, "fault cleared, drives disabled; start when ready")

    def disable_drives(self) -> None:
        """Zero current and DISABLE, sent (the drives confirm in their own time); never raises."""
        try:
            self.drives.zero()
            self._zeroed_ns = time.monotonic_ns()
            self.drives.disable(0.0)  # sent; the drives confirm in their own time
        except (can.CanError, ValueError, DriveError) as error:
            self.event(messages.EventKind.FAULT, f"could not send zero current and DISABLE: {error}", "error")

    # -- the mode and the events ---------------------------------------------------------

    def _fault(self, reason: str, stop_kind: StopKind = StopKind.BUS_ERROR) -> None:
        self.set_mode(Mode.FAULT, reason)
        self.event(messages.EventKind.FAULT, reason, "error", reason=reason, stop_kind=stop_kind)

    def set_mode(self, mode: Mode, reason: str | None, holding: bool = False, clearing: bool = False) -> bool:
        """Change the mode through the supervisor's table; False (and a warning event) when
        the table refuses, the mode then stays as it was."""
        with self.state_lock:
            try:
                before = self.supervisor.change(mode, reason, holding, clearing)
            except TransitionRefused as error:
                refused = str(error)
            else:
                refused = ""
        if refused:
            self.event(
                messages.EventKind.MODE,
                f"mode {self.mode} kept: {refused}",
                "warning",
                mode=self.mode,
                holding=self.holding,
                refused=mode,
                reason=reason,
            )
            return False
        if before != (mode, holding):
            text = f"mode {before[0]}{' (holding)' if before[1] else ''} → {mode}{' (holding)' if holding else ''}"
            self.event(
                messages.EventKind.MODE,
                text + (f": {reason}" if reason else ""),
                "error" if mode in LATCHED else "info",
                mode=mode,
                holding=holding,
                previous=before[0],
                reason=reason,
            )
            self.changed()
        return True

    def changed(self) -> None:
        """The status changed: the publisher sends it now."""
        if self.publisher is not None:
            self.publisher.status_changed()

    def event(self, kind: str, message: str, level: str = "info", **data: Any) -> None:
        """An event on ``hil/<rig>/events`` (none before a publisher is attached)."""
        if self.publisher is not None:
            self.publisher.event(kind, message, level, **data)
