"""A run's life in the controller service: started on the main thread, the loop run with the
service's hooks, its end summarised and published, the mode set from how it ended.

Runs started while holding follow one another with the drives still enabled (a handover). The
start is committed only just before the drives are enabled (:meth:`RunLifecycle.commit_start`):
an estop or fault that came first, or a sender that gave up waiting, leaves them disabled.
"""

from __future__ import annotations

import threading
import time
from typing import TYPE_CHECKING

from drivers.interface import DriveError
from hil.control.base import Controller
from hil.loop.controller_loop import ControllerLoop, ServiceHooks
from hil.loop.outcome import LoopEnd, LoopOutcome, LoopPhase
from hil.loop.requests import EstopRequest, LoopRequest, StartRequest
from hil.loop.session import RunPlan, result_of
from hil.service.handoff import Handoff
from hil.service.status import run_description
from hil.supervisor import LATCHED, Mode
from hil.telemetry.messages import EventKind
from hil.telemetry.publisher import LOCKSTEP_BACKLOG
from hil.trajectories.base import Trajectory

if TYPE_CHECKING:
    from hil.service.controller_service import ControllerService


class RunLifecycle:
    """Starts, follows and ends the runs of one service (the main thread, and the loop thread
    through the hooks).

    Parameters
    ----------
    service
        The service whose drives, mode and results the runs use and set.
    handoff
        Where the loop takes its requests, and what is left there goes when it ends.
    """

    def __init__(self, service: ControllerService, handoff: Handoff) -> None:
        self.service = service
        self.handoff = handoff
        #: The start the loop's first cycle answers (``running``), if not answered yet.
        self._pending_start: LoopRequest | None = None

    def runs(self, request: StartRequest) -> None:
        """Run the requested trajectory, and each one started while holding, back to back."""
        service = self.service
        enabled = False
        next_request: StartRequest | None = request
        while next_request is not None:
            outcome = self._one_run(next_request, next_request.controller, next_request.trajectory, enabled)
            handover = outcome.handover if outcome is not None else None
            next_request = handover if isinstance(handover, StartRequest) else None
            enabled = next_request is not None
            if next_request is not None and service.mode in LATCHED:  # an estop as the run handed over
                service.disable_drives()
                next_request.answer(False, f"in {service.mode} ({service.stop_reason}): clear-fault first")
                next_request = None

    def _one_run(
        self, request: LoopRequest, controller: Controller, trajectory: Trajectory, enabled: bool
    ) -> LoopOutcome | None:
        service = self.service
        with service.state_lock:
            service.run_number += 1
            service.controller, service.trajectory = controller, trajectory
            service.supervisor.stop_reason = None
            run = service.run_number
        plan = RunPlan(
            service.rig,
            service.robot,
            controller,
            trajectory,
            trajectory.duration_s,
            service.realtime,
            service.start if run == 1 else "measured",
            service.ideal_sensors,
        )
        self._pending_start = request
        published_end = threading.Event()
        begun = time.perf_counter()
        hooks = self._hooks(run, plan, request, enabled, begun, published_end)
        loop = ControllerLoop(
            service.rig,
            service.robot,
            controller,
            trajectory,
            service.drives,
            trajectory.duration_s,
            service.realtime,
            hooks,
        )
        service.event(
            EventKind.RUN_START,
            f"run {run}: {controller.name} on {trajectory.name} ({trajectory.duration_s:g} s)",
            **run_description(service, run, controller, trajectory),
        )
        self.handoff.loop_started()
        try:
            outcome = loop.run()
        except DriveError as error:
            self._did_not_start(request, run, error)
            return None
        except Exception as error:  # noqa: BLE001 - a bug must still leave the service in fault, drives off
            self.handoff.loop_ended("not started")
            reason = f"controller error: {type(error).__name__}: {error}"
            service.set_mode(Mode.FAULT, reason)
            request.answer(False, reason)
            self._pending_start = None
            return None
        self.handoff.loop_ended(outcome.ended)
        self._answer_closing_estop(outcome)
        if not request.done.is_set():  # it stopped before its first cycle
            request.answer(outcome.stop_reason is None, outcome.stop_reason or f"run {run} ended at once")
        self._pending_start = None
        if not published_end.is_set():
            self._publish_run_end(plan, outcome, time.perf_counter() - begun, published_end)
        self._after_run(outcome)
        return outcome

    def _hooks(
        self,
        run: int,
        plan: RunPlan,
        request: LoopRequest,
        enabled: bool,
        begun: float,
        published_end: threading.Event,
    ) -> ServiceHooks:
        """What the loop of run ``run`` is given: the publisher, the inbox, the callbacks."""
        service = self.service
        assert service.publisher is not None
        publisher, rig = service.publisher, service.rig
        return ServiceHooks(
            run_number=run,
            samples=publisher.samples,
            inbox=self.handoff.inbox,
            end_of_run=rig.service.end_of_run,
            blend_cycles=max(1, int(round(rig.service.switch_blend_s / rig.period_s))),
            on_trajectory_end=lambda held: self._publish_run_end(
                plan, held, time.perf_counter() - begun, published_end, in_loop=True
            ),
            wait_for_room=None if service.realtime else publisher.wait_for_room,
            backlog=LOCKSTEP_BACKLOG,
            enabled=enabled,
            on_mode=self._on_loop_phase,
            on_pace=publisher.align,
            on_event=service.event,
            before_enable=lambda: self.commit_start(request),
        )

    def _did_not_start(self, request: LoopRequest, run: int, error: DriveError) -> None:
        """The drives could not be started (or the start was not committed): refused, and the
        mode says why (fault when a drive is in fault)."""
        service = self.service
        self.handoff.loop_ended("not started")
        reason = f"cannot start: {error}"
        in_fault = any(status.in_fault for status in service.drives.drive_status())
        if service.mode not in LATCHED:
            service.set_mode(Mode.FAULT if in_fault else Mode.IDLE, reason)
        request.answer(False, reason)
        service.event(
            EventKind.RUN_END, f"run {run} did not start: {error}", "error", run=run, result=None, reason=reason
        )

    @staticmethod
    def _answer_closing_estop(outcome: LoopOutcome) -> None:
        """An estop that ended the run is answered now, not after the run's summary: the mode
        has said estop since it came."""
        closing, stop = outcome.closing, outcome.stop
        if isinstance(closing, EstopRequest) and stop is not None and stop.safe is not None:
            closing.zeroed_ns = stop.safe.zeroed_ns
            closing.answer(True, closing.message)

    def commit_start(self, request: LoopRequest) -> None:
        """Just before the drives are enabled (the loop thread): the start is carried out now,
        unless an estop or fault came first or its sender gave up waiting."""
        service = self.service
        with service.state_lock:
            latched, reason = service.mode in LATCHED, service.stop_reason
        if latched:
            raise DriveError(f"{service.mode} before the drives were enabled ({reason})")
        if not request.claim():
            raise DriveError("its sender gave up waiting (deadline passed) before the drives were enabled")

    def _after_run(self, outcome: LoopOutcome) -> None:
        """The mode from how the run ended, and the stop or estop that ended it answered."""
        service = self.service
        service.last_outcome = outcome
        if service.publisher is not None:
            service.publisher.unalign()
        if outcome.ended == LoopEnd.HANDOVER:
            return
        if outcome.ended == LoopEnd.ESTOP:
            service.set_mode(Mode.ESTOP, outcome.stop_reason)
        elif service.mode in LATCHED:
            pass  # an estop came as the run ended: it stays (the main thread disables again)
        elif outcome.ended == LoopEnd.SAFE_STOP:
            service.set_mode(Mode.FAULT, outcome.stop_reason)
            service.event(
                EventKind.FAULT,
                f"safe stop: {outcome.stop_reason}",
                "error",
                reason=outcome.stop_reason,
                stop_kind=outcome.stop_kind,
                time_to_safe=outcome.time_to_safe,
                notes=outcome.notes,
            )
        else:
            service.set_mode(Mode.IDLE, None)
        if outcome.closing is not None and not outcome.closing.done.is_set():  # answered in its final mode
            outcome.closing.answer(True, outcome.closing.message)

    def _on_loop_phase(self, phase: LoopPhase) -> None:
        """From the loop thread: ``enabling`` before the drives are enabled, ``running`` once
        they are, ``holding`` after the trajectory, ``stopping`` while they are disabled.
        After an estop or a fault the mode stays latched whatever the loop's phase."""
        service = self.service
        if service.mode in LATCHED:
            return
        if phase == LoopPhase.RUNNING:
            if service.set_mode(Mode.RUNNING, None, holding=False):
                self._answer_start()
        elif phase == LoopPhase.HOLDING:
            service.set_mode(Mode.IDLE, service.stop_reason, holding=True)
        elif phase == LoopPhase.ENABLING:
            service.set_mode(Mode.ENABLING, None)
        else:  # stopping: the drives are being disabled
            service.set_mode(Mode.STOPPING, None)

    def _answer_start(self) -> None:
        service = self.service
        request, self._pending_start = self._pending_start, None
        if request is not None and not request.done.is_set():
            request.answer(
                True, f"run {service.run_number} started: {service.controller.name} on {service.trajectory.name}"
            )

    def _publish_run_end(
        self, plan: RunPlan, outcome: LoopOutcome, wall_s: float, published: threading.Event, in_loop: bool = False
    ) -> None:
        """Summarise the trajectory phase and publish ``run-end``: in a thread of its own when
        called from the loop (``in_loop``: the summary takes tens of milliseconds, longer than
        the drives' watchdog), else at once (after the run, before the mode changes)."""
        if published.is_set():
            return
        published.set()
        service = self.service
        service.last_outcome = outcome
        run = service.run_number

        def summarise() -> None:
            result = result_of(plan, outcome, wall_s)
            result["run"] = run
            service.last_result = result
            service.results.append(result)
            ended = outcome.stop_reason or "completed"
            service.event(
                EventKind.RUN_END, f"run {run} {ended}: {result['cycles']} cycles", "info", run=run, result=result
            )

        if in_loop:
            # not a daemon: the interpreter waits for it at exit instead of killing it mid-publish
            threading.Thread(target=summarise, name="hil-run-end").start()
        else:
            summarise()
