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
them one at a time (``_lock``), and queues for the main thread or the loop what must happen on
the bus; it answers once it happened. A command has a deadline (its sender's timeout): one
not carried out by then is withdrawn and never carried out later, and a start whose deadline
passed before the drives answered does not enable them.

The **estop** has a path of its own (:meth:`ControllerService.estop`) that takes no lock a
command holds while it is checked: it latches the mode at once, and puts the estop first in
the running loop's requests (taken at its next cycle boundary) or, between runs, on the main
thread's queue; whatever is being checked or queued, its reply says when the zero current
went out. Telemetry goes through the :class:`hil.telemetry.publisher.TelemetryPublisher`.
"""

from __future__ import annotations

import dataclasses
import queue
import threading
import time
from collections import OrderedDict, deque
from contextlib import nullcontext
from pathlib import PurePath
from typing import Any

import can

from drivers.interface import DriveError
from drivers.registry import open_drives
from drivers.rig import Rig
from hil.control import PairingError, load_controller
from hil.control.base import Controller
from hil.control.gains import GainError, gains_of, with_gains
from hil.control.user_laws import law_summary
from hil.loop.controller_loop import ControllerLoop, LoopOutcome, LoopRequest, ServiceHooks
from hil.loop.realtime import short_switch_interval
from hil.loop.session import RunPlan, result_of
from hil.run.start import StartError, TrajectoryError, check_reachable
from hil.service.commands import Command, CommandError, estop_reason, parse_command, printable
from hil.supervisor import LATCHED, Supervisor, TransitionRefused
from hil.telemetry import messages
from hil.telemetry.publisher import LOCKSTEP_BACKLOG, TelemetryPublisher
from hil.trajectories import load_trajectory
from hil.trajectories.base import Trajectory
from hil_common.config import ConfigError
from hil_common.robots import Robot, load_robot

#: A command's deadline when its sender gives none: this long after it arrived [s].
COMMAND_TIMEOUT_S = 10.0
#: How much longer a committed command (under way when its deadline passed) is waited for [s].
COMMITTED_WAIT_S = 10.0
#: Between runs, the main thread drains the bus in slices this long [s]; an estop waits at
#: most one slice for it.
IDLE_SLICE_S = 0.001
#: How long an estop's reply waits for the zero current to go out [s]; the mode is latched
#: at once, so a later reply says so instead.
ESTOP_REPLY_S = 1.0

#: How many trajectories found reachable are remembered (a start of one is not checked again).
CHECKS_KEPT = 16

#: Errors of a controller or trajectory name that refuse a command (their text is the reason).
_SETUP_ERRORS = (ConfigError, PairingError, TrajectoryError, StartError, GainError, ValueError)


def json_ready(value: Any) -> Any:
    """``value`` with every path made a string, recursively (a rig's ``path``, a protocol's EDS
    file), so that the config reply is JSON whatever the protocol's settings hold."""
    if isinstance(value, dict):
        return {key: json_ready(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_ready(item) for item in value]
    return str(value) if isinstance(value, PurePath) else value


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
        self._check_pair(self.controller, self.trajectory)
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
        # Commands are carried out one at a time (_lock, held while one is checked, e.g. a
        # controller file loaded); the loop, the main thread and the estop only ever take
        # _state_lock, for a few assignments, so a slow command never stalls a cycle or an estop.
        self._lock = threading.RLock()
        self._state_lock = threading.Lock()
        #: A loop is running (enabling included) and takes requests from ``_inbox``
        #: (changed under ``_state_lock``, so that a request goes to the loop or the main thread).
        self._loop_active = False
        #: Monotonic [ns] of the main thread's last zero currents (an estop between runs).
        self._zeroed_ns: int | None = None
        #: Trajectories (with the map workspaces) found reachable, the latest last.
        self._reachable: OrderedDict[Any, None] = OrderedDict()
        self._inbox: deque[LoopRequest] = deque()  # for the running loop
        self._main: queue.Queue[LoopRequest] = queue.Queue()  # for the main thread between runs
        self._pending_start: LoopRequest | None = None
        self._run_done = threading.Condition()

    @property
    def mode(self) -> str:
        """The supervisor's mode (:data:`hil.supervisor.MODES`)."""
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
        """The ``hil/<rig>/status`` message now."""
        drives = [
            {
                "node": status.node,
                "joint": status.joint,
                "seen": status.seen,
                "state": status.state,
                "fault": status.fault,
                "current_a": status.current_a,
            }
            for status in self.drives.drive_status()
        ]
        cycle = self.publisher.last_cycle if self.publisher else None
        return {
            "rig": self.rig.name,
            "mode": self.mode,
            "holding": self.holding,
            "controller": self.controller.name,
            "space": self.controller.space,
            "trajectory": self.trajectory.name,
            "run": self.run_number,
            "cycle": cycle,
            "t_s": None if cycle is None else cycle * self.rig.period_s,
            "end_of_run": self.rig.service.end_of_run,
            "timing": self.rig.timing,
            "stop_reason": self.stop_reason,
            "drives": drives,
            "bad_frames": dict(self.drives.health.rejected),
            "stamp_ns": time.monotonic_ns(),
        }

    def config(self) -> dict[str, Any]:
        """The ``hil/<rig>/config`` reply: rig, robot, controller, gains, trajectory."""
        rig = json_ready(dataclasses.asdict(self.rig))
        return {
            "rig": rig,
            "robot": self.robot.name,
            "controller": self.controller.name,
            "controller_description": self.controller.description,
            "space": self.controller.space,
            "gains": gains_of(self.controller),
            "trajectory": self.trajectory.name,
            "duration_s": self.trajectory.duration_s,
            "period_s": self.rig.period_s,
            "timing": self.rig.timing,
            **law_summary(self.controller),  # a user law: which, from where, its parameters
        }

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
        if verb == "estop":
            return self.estop(estop_reason(payload))
        if deadline_ns is None:
            deadline_ns = time.monotonic_ns() + int(COMMAND_TIMEOUT_S * 1e9)
        try:
            command = parse_command(verb, payload)
            with self._lock:
                if time.monotonic_ns() > deadline_ns:  # it waited for the commands before it
                    reply = messages.reply_refused(verb, "not carried out: its deadline passed while it was queued")
                else:
                    reply = self._dispatch(command, deadline_ns)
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
        self._event(
            "command",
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
        request = LoopRequest("estop", payload=reason)
        self._to_loop_or_main(request, first=True)
        self._set_mode("estop", f"estop: {reason}")
        if request.done.wait(ESTOP_REPLY_S):
            reply = messages.reply_ok(
                "estop", request.message, received_ns=received_ns, zeroed_ns=request.zeroed_ns, run=self.run_number
            )
        else:
            reply = messages.reply_ok(
                "estop",
                f"estop latched; zero current and DISABLE not yet confirmed within "
                f"{ESTOP_REPLY_S:g} s (mode estop: nothing can enable the drives)",
                received_ns=received_ns,
                zeroed_ns=None,
                run=self.run_number,
            )
        self._finish_reply("estop", reply, reason.encode())
        return reply

    def _to_loop_or_main(self, request: LoopRequest, first: bool = False) -> None:
        """Queue ``request`` for the running loop's next cycle boundary (``first``: before
        anything queued there), or for the main thread when no loop runs."""
        with self._state_lock:
            if self._loop_active:
                self._inbox.appendleft(request) if first else self._inbox.append(request)
                return
        self._main.put(request)

    def _dispatch(self, command: Command, deadline_ns: int) -> dict[str, Any]:
        verb, args = command.verb, command.args

        def refuse(reason: str) -> dict[str, Any]:
            return messages.reply_refused(verb, reason)

        running = self.mode in ("enabling", "running") or self.holding  # the loop takes it at a cycle boundary
        if verb == "clear-fault":
            if self.mode not in ("fault", "estop"):
                return messages.reply_ok(verb, f"no fault to clear (mode {self.mode})")
            return self._on_main(LoopRequest("clear-fault"), verb, deadline_ns)
        if self.mode in ("fault", "estop") and verb == "start":
            return refuse(f"in {self.mode} ({self.stop_reason}): clear-fault first")
        if verb == "start":
            if self.mode in ("enabling", "running"):
                return refuse(f"already {self.mode} run {self.run_number}: stop first")
            try:
                controller, trajectory = self._setup(args)
            except _SETUP_ERRORS as error:
                return refuse(str(error))
            # the check may take seconds (a 10-minute trajectory): what came meanwhile wins
            if self.mode in LATCHED:
                return refuse(f"{self.mode} while the start was being checked ({self.stop_reason}): clear-fault first")
            if time.monotonic_ns() > deadline_ns:
                return refuse("not carried out: its deadline passed while the trajectory was being checked")
            request = LoopRequest("start", payload=(controller, trajectory, args))
            if self.holding:
                return self._on_loop(request, verb, deadline_ns)
            return self._on_main(request, verb, deadline_ns)
        if verb == "stop":
            if not running:
                return messages.reply_ok(verb, f"nothing to stop (mode {self.mode}, drives disabled)")
            return self._on_loop(LoopRequest("stop"), verb, deadline_ns)
        if verb == "set-trajectory":
            if running:
                return refuse('cannot change the trajectory of a run: stop first, or start with {"trajectory": …}')
            try:
                trajectory = load_trajectory(args["trajectory"], args.get("duration_s"))
                self._check_pair(self.controller, trajectory)
            except _SETUP_ERRORS as error:
                return refuse(str(error))
            self.trajectory_name, self.duration_s, self.trajectory = (
                args["trajectory"],
                args.get("duration_s"),
                trajectory,
            )
            self._changed()
            return messages.reply_ok(
                verb, f"trajectory {trajectory.name} ({trajectory.duration_s:g} s) for the next start"
            )
        if verb in ("set-controller", "set-gains"):
            try:
                if verb == "set-controller":
                    controller = load_controller(args["controller"], self.robot)
                else:
                    controller = with_gains(self.controller, args)
                self._check_pair(controller, self.trajectory)
            except _SETUP_ERRORS as error:
                return refuse(str(error))
            if running:
                reply = self._on_loop(LoopRequest("switch", controller=controller), verb, deadline_ns)
            else:
                reply = messages.reply_ok(verb, f"{controller.name} for the next start")
            if reply["ok"]:
                self.controller = controller
                reply["gains"] = gains_of(controller)
                self._event(
                    "controller",
                    f"controller {controller.name}, gains {gains_of(controller)}",
                    controller=controller.name,
                    gains=gains_of(controller),
                )
                self._changed()
            return reply
        return refuse(f"{verb} is not handled")  # parse_command knows every verb

    def _setup(self, args: dict[str, Any]) -> tuple[Controller, Trajectory]:
        """The controller and trajectory a ``start`` asks for, checked against each other."""
        controller = load_controller(args["controller"], self.robot) if "controller" in args else self.controller
        if "trajectory" in args or "duration_s" in args:
            trajectory = load_trajectory(
                args.get("trajectory", self.trajectory_name), args.get("duration_s", self.duration_s)
            )
        else:
            trajectory = self.trajectory
        self._check_pair(controller, trajectory)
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
        check_reachable(self.robot.arm, trajectory, self.robot.min_abs_sin_q2, trajectory.duration_s, controller.maps)
        if key is not None:
            self._reachable[key] = None
            while len(self._reachable) > CHECKS_KEPT:
                self._reachable.popitem(last=False)

    def _check_pair(self, controller: Controller, trajectory: Trajectory) -> None:
        if controller.space != trajectory.space:
            raise TrajectoryError(
                f"controller {controller.name} works in {controller.space} space but trajectory {trajectory.name} "
                f"is in {trajectory.space} space"
            )

    def _on_loop(self, request: LoopRequest, verb: str, deadline_ns: int) -> dict[str, Any]:
        self._to_loop_or_main(request)  # the run may have ended since the mode was read
        return self._wait(request, verb, deadline_ns)

    def _on_main(self, request: LoopRequest, verb: str, deadline_ns: int) -> dict[str, Any]:
        self._main.put(request)
        return self._wait(request, verb, deadline_ns)

    def _wait(self, request: LoopRequest, verb: str, deadline_ns: int) -> dict[str, Any]:
        """The answer to ``request`` by its deadline; past it, the request is withdrawn (never
        carried out later) unless it is committed, and then its answer is awaited."""
        self._lock.release()  # the main thread and the loop do not need it, but may be slow
        try:
            answered = request.done.wait(max(0.0, (deadline_ns - time.monotonic_ns()) / 1e9))
            if not answered and not request.withdraw():  # under way: it will be answered
                answered = request.done.wait(COMMITTED_WAIT_S)
        finally:
            self._lock.acquire()
        if not answered:
            return messages.reply_refused(verb, f"not carried out: its deadline passed first (mode {self.mode})")
        if request.ok:
            return messages.reply_ok(verb, request.message, run=self.run_number)
        return messages.reply_refused(verb, request.message)

    def on_zenoh_link(self, up: bool) -> None:
        """The Zenoh session lost its last router (``up`` False) or has one again: an event,
        and with the rig's ``zenoh_loss = "stop"`` a running run is stopped as a ``stop``
        command would (commands, estop included, cannot reach the service meanwhile)."""
        policy = self.rig.service.zenoh_loss
        if up:
            self._event("zenoh-link", "Zenoh router reachable", "info", up=True, policy=policy)
            return
        self._event(
            "zenoh-link", f"Zenoh link lost: no router reachable ({policy})", "warning", up=False, policy=policy
        )
        if policy == "stop" and self.mode == "running":  # a hold goes on: its stop would disable
            self._to_loop_or_main(LoopRequest("stop", payload="zenoh-loss"))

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
                    request = self._main.get(timeout=IDLE_SLICE_S)
                except queue.Empty:
                    self._drain()
                    continue
                self._carry_out(request)
        finally:
            self._disable_drives()

    def _stop_on(self, shutdown: threading.Event) -> None:
        # The main thread sees ``shutdown`` only between runs; a run (or a hold, which lasts
        # until a command) must be told. Queued even when idle: a start taken just now still
        # meets it at its first cycle boundary.
        shutdown.wait()
        self._inbox.appendleft(LoopRequest("stop", payload="disable"))

    def run_once(self, request: LoopRequest) -> None:
        """Carry out one main-thread request now (``hil demo`` starts its run this way)."""
        self._carry_out(request)

    def _carry_out(self, request: LoopRequest) -> None:
        if request.verb == "estop":  # never withdrawn; again after a loop took it is harmless
            self._disable_drives()
            self._set_mode("estop", f"estop: {request.payload}")
            if not request.done.is_set():
                request.zeroed_ns = self._zeroed_ns
                request.answer(True, "drives zeroed and disabled")
            return
        if not request.claim(commit=request.verb != "start"):  # its sender gave up
            return
        if request.verb == "start":
            if self.mode in LATCHED:  # an estop or fault came after it was checked
                request.answer(False, f"in {self.mode} ({self.stop_reason}): clear-fault first")
                return
            self._runs(request)
        elif request.verb == "clear-fault":
            self._clear_fault(request)
        elif request.verb == "stop":  # the run it meant ended meanwhile
            request.answer(True, f"nothing to stop (mode {self.mode}, drives disabled)")
        else:
            request.answer(False, f"{request.verb}: the run ended before it was applied")

    def _drain(self) -> None:
        try:
            self.drives.idle(IDLE_SLICE_S)
        except can.CanError as error:
            self._fault(f"bus error between runs: {error}")
        if self.drives.health.bus_off and self.mode not in ("fault", "estop"):
            # seen now rather than at the next start: the operator clears it knowingly
            self._fault("bus-off between runs: the CAN controller reported bus-off (error frame class 0x40)", "bus-off")

    def _runs(self, request: LoopRequest) -> None:
        """Run the requested trajectory, and each one started while holding, back to back."""
        enabled = False
        next_request: LoopRequest | None = request
        while next_request is not None:
            controller, trajectory, _ = next_request.payload
            outcome = self._one_run(next_request, controller, trajectory, enabled)
            next_request, enabled = (outcome.handover, True) if outcome and outcome.handover else (None, False)
            if next_request is not None and self.mode in LATCHED:  # an estop as the run handed over
                self._disable_drives()
                next_request.answer(False, f"in {self.mode} ({self.stop_reason}): clear-fault first")
                next_request = None

    def _one_run(
        self, request: LoopRequest, controller: Controller, trajectory: Trajectory, enabled: bool
    ) -> LoopOutcome | None:
        with self._state_lock:
            self.run_number += 1
            self.controller, self.trajectory = controller, trajectory
            self.supervisor.stop_reason = None
            run = self.run_number
        plan = RunPlan(
            self.rig,
            self.robot,
            controller,
            trajectory,
            trajectory.duration_s,
            self.realtime,
            self.start if run == 1 else "measured",
            self.ideal_sensors,
        )
        self._pending_start = request
        published_end = threading.Event()
        begun = time.perf_counter()
        assert self.publisher is not None
        publisher = self.publisher
        hooks = ServiceHooks(
            run_number=run,
            samples=publisher.samples,
            inbox=self._inbox,
            end_of_run=self.rig.service.end_of_run,
            blend_cycles=max(1, int(round(self.rig.service.switch_blend_s / self.rig.period_s))),
            on_trajectory_end=lambda held: self._publish_run_end(
                plan, held, time.perf_counter() - begun, published_end, in_loop=True
            ),
            wait_for_room=None if self.realtime else publisher.wait_for_room,
            backlog=LOCKSTEP_BACKLOG,
            enabled=enabled,
            on_mode=self._on_loop_mode,
            on_pace=publisher.align,
            on_event=self._event,
            before_enable=lambda: self._commit_start(request),
        )
        loop = ControllerLoop(
            self.rig, self.robot, controller, trajectory, self.drives, trajectory.duration_s, self.realtime, hooks
        )
        self._event(
            "run-start",
            f"run {run}: {controller.name} on {trajectory.name} ({trajectory.duration_s:g} s)",
            **self._run_description(run, controller, trajectory),
        )
        with self._state_lock:
            self._loop_active = True
        try:
            outcome = loop.run()
        except DriveError as error:
            self._loop_ended()
            reason = f"cannot start: {error}"
            in_fault = any(status.in_fault for status in self.drives.drive_status())
            if self.mode not in LATCHED:
                self._set_mode("fault" if in_fault else "idle", reason)
            request.answer(False, reason)
            self._event("run-end", f"run {run} did not start: {error}", "error", run=run, result=None, reason=reason)
            return None
        except Exception as error:  # noqa: BLE001 - a bug must still leave the service in fault, drives off
            self._loop_ended()
            reason = f"controller error: {type(error).__name__}: {error}"
            self._set_mode("fault", reason)
            request.answer(False, reason)
            self._pending_start = None
            return None
        self._loop_ended(outcome)
        closing = outcome.closing
        if closing is not None and closing.verb == "estop" and outcome.time_to_safe is not None:
            # answered now, not after the run's summary: the mode has said estop since it came
            closing.zeroed_ns = outcome.time_to_safe.get("zeroed_ns")
            closing.answer(True, closing.message)
        if not request.done.is_set():  # it stopped before its first cycle
            request.answer(outcome.stop_reason is None, outcome.stop_reason or f"run {run} ended at once")
        self._pending_start = None
        if not published_end.is_set():
            self._publish_run_end(plan, outcome, time.perf_counter() - begun, published_end)
        self._after_run(outcome)
        return outcome

    def _commit_start(self, request: LoopRequest) -> None:
        """Just before the drives are enabled (the loop thread): the start is carried out now,
        unless an estop or fault came first or its sender gave up waiting."""
        with self._state_lock:
            latched, reason = self.mode in LATCHED, self.stop_reason
        if latched:
            raise DriveError(f"{self.mode} before the drives were enabled ({reason})")
        if not request.claim():
            raise DriveError("its sender gave up waiting (deadline passed) before the drives were enabled")

    def _loop_ended(self, outcome: LoopOutcome | None = None) -> None:
        """No loop takes requests from now on: what is left in its inbox goes to the main
        thread (an estop: it zeroes and disables again, and answers) or is refused."""
        with self._state_lock:
            self._loop_active = False
            left = list(self._inbox)
            self._inbox.clear()
        ended = outcome.ended if outcome is not None else "not started"
        for request in left:
            if request.verb == "estop":
                self._main.put(request)
            else:
                request.answer(False, f"run ended ({ended}) before it was applied")

    def _after_run(self, outcome: LoopOutcome) -> None:
        self.last_outcome = outcome
        if self.publisher is not None:
            self.publisher.unalign()
        if outcome.ended == "handover":
            return
        if outcome.ended == "estop":
            self._set_mode("estop", outcome.stop_reason)
        elif self.mode in LATCHED:
            pass  # an estop came as the run ended: it stays (the main thread disables again)
        elif outcome.ended == "safe-stop":
            self._set_mode("fault", outcome.stop_reason)
            self._event(
                "fault",
                f"safe stop: {outcome.stop_reason}",
                "error",
                reason=outcome.stop_reason,
                stop_kind=outcome.stop_kind,
                time_to_safe=outcome.time_to_safe,
                notes=outcome.notes,
            )
        else:
            self._set_mode("idle", None)
        if outcome.closing is not None and not outcome.closing.done.is_set():  # answered in its final mode
            outcome.closing.answer(True, outcome.closing.message)

    def _on_loop_mode(self, mode: str) -> None:
        """From the loop thread: ``enabling`` before the drives are enabled, ``running`` once
        they are, ``holding`` after the trajectory, ``stopping`` while they are disabled.
        After an estop or a fault the mode stays latched whatever the loop's phase."""
        if self.mode in LATCHED:
            return
        if mode == "running":
            if self._set_mode("running", None, holding=False):
                self._answer_start(True)
        elif mode == "holding":
            self._set_mode("idle", self.stop_reason, holding=True)
        else:  # enabling or stopping: the drives are being enabled or disabled
            self._set_mode(mode, None)

    def _answer_start(self, ok: bool) -> None:
        request, self._pending_start = self._pending_start, None
        if request is not None and not request.done.is_set():
            request.answer(ok, f"run {self.run_number} started: {self.controller.name} on {self.trajectory.name}")

    def _publish_run_end(
        self, plan: RunPlan, outcome: LoopOutcome, wall_s: float, published: threading.Event, in_loop: bool = False
    ) -> None:
        """Summarise the trajectory phase and publish ``run-end``: in a thread of its own when
        called from the loop (``in_loop``: the summary takes tens of milliseconds, longer than
        the drives' watchdog), else at once (after the run, before the mode changes)."""
        if published.is_set():
            return
        published.set()
        self.last_outcome = outcome
        run = self.run_number

        def summarise() -> None:
            result = result_of(plan, outcome, wall_s)
            result["run"] = run
            self.last_result = result
            self.results.append(result)
            ended = outcome.stop_reason or "completed"
            self._event("run-end", f"run {run} {ended}: {result['cycles']} cycles", "info", run=run, result=result)

        if in_loop:
            # not a daemon: the interpreter waits for it at exit instead of killing it mid-publish
            threading.Thread(target=summarise, name="hil-run-end").start()
        else:
            summarise()

    def _run_description(self, run: int, controller: Controller, trajectory: Trajectory) -> dict[str, Any]:
        return {
            "run": run,
            "rig": self.rig.name,
            "robot": self.robot.name,
            "controller": controller.name,
            "space": controller.space,
            "trajectory": trajectory.name,
            "duration_s": trajectory.duration_s,
            "period_s": self.rig.period_s,
            "timing": self.rig.timing,
            "gains": gains_of(controller),
            "end_of_run": self.rig.service.end_of_run,
            **law_summary(controller),
        }

    def _clear_fault(self, request: LoopRequest) -> None:
        try:
            self.drives.clear_fault(self.rig.loop.startup_timeout_s)  # also forgets a bus-off the operator saw
        except (DriveError, can.CanError) as error:
            request.answer(False, f"the drives did not clear their fault: {error}")
            return
        self._set_mode("idle", None, clearing=True)
        request.answer(True, "fault cleared, drives disabled; start when ready")

    def _disable_drives(self) -> None:
        try:
            self.drives.zero()
            self._zeroed_ns = time.monotonic_ns()
            self.drives.disable(0.0)  # sent; the drives confirm in their own time
        except (can.CanError, ValueError, DriveError) as error:
            self._event("fault", f"could not send zero current and DISABLE: {error}", "error")

    def _fault(self, reason: str, stop_kind: str = "bus-error") -> None:
        self._set_mode("fault", reason)
        self._event("fault", reason, "error", reason=reason, stop_kind=stop_kind)

    def _set_mode(self, mode: str, reason: str | None, holding: bool = False, clearing: bool = False) -> bool:
        """Change the mode through the supervisor's table; False (and a warning event) when
        the table refuses, the mode then stays as it was."""
        with self._state_lock:
            try:
                before = self.supervisor.change(mode, reason, holding, clearing)
            except TransitionRefused as error:
                refused = str(error)
            else:
                refused = ""
        if refused:
            self._event(
                "mode",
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
            self._event(
                "mode",
                text + (f": {reason}" if reason else ""),
                "error" if mode in ("fault", "estop") else "info",
                mode=mode,
                holding=holding,
                previous=before[0],
                reason=reason,
            )
            self._changed()
        return True

    def _changed(self) -> None:
        if self.publisher is not None:
            self.publisher.status_changed()

    def _event(self, kind: str, message: str, level: str = "info", **data: Any) -> None:
        if self.publisher is not None:
            self.publisher.event(kind, message, level, **data)
