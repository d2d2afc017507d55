"""A whole rig in one process for the fault scenarios: emulator ↔ fault proxy ↔ controller
service, on a real Zenoh session over loopback, recorded to MCAP.

::

    ControllerService ── virtual "<id>-ctl" ── ProxyPump(FaultProxy) ── virtual "<id>-drv" ── Emulator
          │ (ServiceEndpoint: telemetry, events, cmd/*)
    Zenoh hub tcp/127.0.0.1:<free port>  ◀── Recorder (MCAP) ── and the stand's own event subscriber

Every part is the production code; only the buses are python-can's in-process ``virtual``
(this host has no kernel CAN: the process scenarios, which need one, run over vcan0 in the VM).
The emulator, the proxy and the service each run in a thread of their own, as they would in
their own process, and talk only through frames. Commands go through
:meth:`ControllerService.handle`, the same call the endpoint's queryable makes.
"""

from __future__ import annotations

import json
import tempfile
import threading
import time
import uuid
from dataclasses import replace
from pathlib import Path
from typing import Any, Callable, Sequence

import can
import zenoh

from drivers.frame_roles import FrameRoles, frame_roles
from drivers.rig import Rig, load_rig
from hil.control import load_controller
from hil.control.base import Controller
from hil.faults.proxy import CoHostedProxy, FaultProxy, ProxyPump
from hil.host.ports import free_tcp_port
from hil.loop.realtime import RealtimeChoice, realtime_thread
from hil.recording.reader import Recording, read_recording
from hil.recording.recorder import Recorder, RecorderOptions
from hil.run.start import start_state
from hil.service.controller_service import ControllerService
from hil.service.endpoint import ServiceEndpoint
from hil.telemetry.keys import RigKeys
from hil.telemetry.zenoh_session import CONNECT, LISTEN, close_session, default_config, open_session
from hil.trajectories import load_trajectory
from hil_common.fault_spec import FaultSpec, parse_fault
from hil_common.robots import load_robot
from plant_emulator.cohosted import CoHostedBus, LeanVirtualBus, emulator_turn
from plant_emulator.emulator import Emulator

#: The longest any wait of a scenario may take [s]; each normally ends in milliseconds.
WAIT_S = 15.0


def faults_of(specs: Sequence[str | FaultSpec]) -> list[FaultSpec]:
    """Fault specs given as ``--fault`` text or already parsed."""
    return [parse_fault(spec) if isinstance(spec, str) else spec for spec in specs]


class ScenarioStand:
    """One rig, its emulator, a fault proxy, the controller service, a recorder.

    Parameters
    ----------
    rig
        Rig name or file, or a loaded rig (its bus is replaced by the stand's virtual buses).
    emulator_faults, bus_faults
        Faults of the emulator (:mod:`plant_emulator.faults`) and of the proxy
        (:mod:`hil.faults.proxy`), as ``--fault`` text or specs.
    controller
        The law (name, file or a loaded :class:`Controller`, e.g. a misbehaving one); default
        the rig's.
    duration_s
        Length of the robot's task for a start [s].
    start
        Where the arm starts (``on-trajectory``, ``hanging``, ``Q1,Q2``).
    record
        Record ``hil/<rig>/**`` to an MCAP file in ``workdir``.
    workdir
        Where the recording goes (default: a fresh temporary directory).
    seed
        Seed of the proxy's random choices.
    router
        A Zenoh router's endpoint for every session (default: the service's session listens
        on a free loopback port and the others connect to it).
    tap
        Keep every current command seen on the drives' side (:attr:`commands_seen`; off for a
        long run: it grows by 2000 entries a second).
    cohosted
        No emulator or proxy threads: the controller's reads turn the proxy and the emulator
        (:class:`hil.faults.proxy.CoHostedProxy`), as ``hil serve --in-process`` does; what a
        realtime loop needs in one process.
    rt_priority
        SCHED_FIFO priority of the service's thread (its loop), as ``hil serve`` takes it in
        realtime where permitted; 0: normal priority.
    """

    def __init__(
        self,
        rig: str | Rig = "scara",
        *,
        emulator_faults: Sequence[str | FaultSpec] = (),
        bus_faults: Sequence[str | FaultSpec] = (),
        controller: str | Controller | None = None,
        duration_s: float = 2.0,
        start: str = "on-trajectory",
        record: bool = True,
        workdir: Path | None = None,
        seed: int = 1,
        router: str | None = None,
        tap: bool = True,
        cohosted: bool = False,
        rt_priority: int = 0,
    ) -> None:
        self.rt_priority = rt_priority
        base = rig if isinstance(rig, Rig) else load_rig(rig)
        name = f"faults-{uuid.uuid4().hex[:8]}"
        self.rig = replace(base, bus=replace(base.bus, interface="virtual", channel=f"{name}-ctl"))
        self.robot = load_robot(self.rig.robot)
        self.trajectory = load_trajectory(self.robot.trajectory, duration_s)
        law = (
            controller
            if isinstance(controller, Controller)
            else load_controller(controller or self.rig.controller, self.robot)
        )
        self.keys = RigKeys(self.rig.name)
        self.workdir = workdir or Path(tempfile.mkdtemp(prefix="hil-faults-"))
        self.recording_path = self.workdir / f"{name}.mcap" if record else None
        #: The recording read back by :meth:`close` (None before, or without one).
        self.recording: Recording | None = None
        self._closed = False
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._service_thread: threading.Thread | None = None
        self._recorder_thread: threading.Thread | None = None
        self._build_buses(name, start, faults_of(emulator_faults), faults_of(bus_faults), seed, tap, cohosted)
        self.service = ControllerService(
            self.rig, self._controller_bus, controller=law, trajectory=self.trajectory, start=start
        )
        self._open_zenoh(router)
        self.recorder: Recorder | None = None
        self.recorder_summary: dict[str, Any] | None = None
        self._service_shutdown = threading.Event()

    def _build_buses(
        self,
        name: str,
        start: str,
        emulator_faults: list[FaultSpec],
        bus_faults: list[FaultSpec],
        seed: int,
        tap: bool,
        cohosted: bool,
    ) -> None:
        """The emulator on the drives' channel ``<name>-drv``, the fault proxy between it and the
        controller's channel ``<name>-ctl`` (a pump thread, or turned by the controller's reads
        when ``cohosted``), and the tap on the drives' side."""
        q0, dq0 = start_state(self.robot.arm, self.trajectory, start)
        # the drive side
        self._drive_bus = LeanVirtualBus(channel=f"{name}-drv")
        self._proxy_drive_bus = LeanVirtualBus(channel=f"{name}-drv")
        self.emulator = Emulator(self.rig, self.robot, self._drive_bus, q0, dq0, faults=emulator_faults)
        # the proxy, and the controller's side of it
        self._proxy_controller_bus = LeanVirtualBus(channel=f"{name}-ctl")
        #: The rig protocol's frames by role (what the proxy's faults and the tap act on).
        self.roles: FrameRoles = frame_roles(self.rig)
        self.proxy = FaultProxy(bus_faults, seed=seed, roles=self.roles)
        self.pump: ProxyPump | None = None
        # No receive filters here: python-can filters a virtual bus in software and would drop
        # the error frames that SocketCAN delivers past the id filters (CAN_RAW_ERR_FILTER).
        # Only the proxy sends on this channel, and only what the drives' side would.
        self._controller_bus: can.BusABC
        if cohosted:
            turn = CoHostedProxy(
                self.proxy,
                self._proxy_controller_bus,
                self._proxy_drive_bus,
                emulator_turn(self.emulator, self._drive_bus, self.rig.period_s),
            )
            self._controller_bus = CoHostedBus(LeanVirtualBus(channel=f"{name}-ctl"), turn.turn)
        else:
            self.pump = ProxyPump(self._proxy_controller_bus, self._proxy_drive_bus, self.proxy)
            self._controller_bus = LeanVirtualBus(channel=f"{name}-ctl")
        # a passive listener on the drives' side: every current command that reached the drives
        self._tap_bus = LeanVirtualBus(channel=f"{name}-drv") if tap else None  # unread, its queue would grow
        #: (monotonic [s], node, current [A]) of every valid command (CURRENT_CMD, RPDO1,
        #: Set_Input_Torque) seen on the drives' side, as the motor current it amounts to.
        self.commands_seen: list[tuple[float, int, float]] = []

    def _open_zenoh(self, router: str | None) -> None:
        """The service's session listens, the stand and the recorder connect (or all three
        connect to ``router``); the stand subscribes to the rig's events."""
        endpoint = router or f"tcp/127.0.0.1:{free_tcp_port()}"
        #: Where the other sessions connect (the hub's listening endpoint, or the router).
        self.endpoint_address = endpoint
        self.hub = open_session(default_config(endpoint, CONNECT if router else LISTEN), "scenario stand hub")
        self.client = open_session(default_config(endpoint, CONNECT), "scenario stand client")
        self._zenoh_config = default_config(endpoint, CONNECT)
        self.events: list[dict[str, Any]] = []
        self._events_lock = threading.Lock()
        self._subscriber: Any = self.client.declare_subscriber(self.keys.events, self._on_event)
        self.endpoint = ServiceEndpoint(self.service, self.hub, estop_priority=self.rt_priority)

    # -- life cycle ------------------------------------------------------------------------

    def __enter__(self) -> "ScenarioStand":
        try:
            self.start()
        except BaseException:
            self.close()  # what did start is stopped; the error goes on
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _thread(self, target: Callable[[], Any], name: str) -> None:
        thread = threading.Thread(target=target, name=name, daemon=True)
        thread.start()
        self._threads.append(thread)

    def start(self) -> None:
        """Start the emulator, the proxy, the service and the recorder; returns once the
        recorder is ready and the drives' STATUS has reached the service."""
        self.emulator.poll(0.0)
        if self.pump is not None:
            pump = self.pump
            self._thread(lambda: self.emulator.serve(self._stop.is_set), "stand-emulator")
            self._thread(lambda: pump.serve(self._stop.is_set), "stand-proxy")
        if self._tap_bus is not None:
            self._thread(self._tap, "stand-tap")
        self.endpoint.start()
        self._service_thread = threading.Thread(target=self._serve, name="stand-service", daemon=True)
        self._service_thread.start()
        if self.recording_path is not None:
            ready = threading.Event()
            self.recorder = Recorder(RecorderOptions(self.recording_path, rig=self.rig.name), self._zenoh_config)
            recorder = self.recorder

            def record() -> None:
                self.recorder_summary = recorder.run(on_ready=ready.set)

            self._recorder_thread = threading.Thread(target=record, name="stand-recorder", daemon=True)
            self._recorder_thread.start()
            if not ready.wait(WAIT_S):
                raise RuntimeError("the recorder did not get ready")
        self.wait("every drive's STATUS", lambda: all(s.seen for s in self.service.drives.drive_status()))
        time.sleep(0.3)  # Zenoh reaches a new subscriber about 0.3 s after it is declared

    def _serve(self) -> None:
        with realtime_thread(RealtimeChoice(self.rt_priority, lock_memory=False)) as taken:
            self.service_realtime_line = taken.line
            self.service.serve(self._service_shutdown)

    def close(self) -> Recording | None:
        """Stop everything (the service first: its drives end disabled); returns the recording
        read back (also kept as :attr:`recording`), or None without one. A second call only
        returns it again."""
        if self._closed:
            return self.recording
        self._closed = True
        self._service_shutdown.set()
        if self._service_thread is not None:
            self._service_thread.join(WAIT_S)
        self.endpoint.close()
        if self.recorder is not None:
            time.sleep(0.2)  # the last events on their way
            self.recorder.request_stop("stand closed")
            if self._recorder_thread is not None:
                self._recorder_thread.join(WAIT_S)
            self.recorder = None
            assert self.recording_path is not None
            self.recording = read_recording(self.recording_path)
        self._stop.set()
        for thread in self._threads:
            thread.join(WAIT_S)
        self._subscriber.undeclare()
        close_session(self.client)
        close_session(self.hub)
        for bus in (
            self._controller_bus,
            self._proxy_controller_bus,
            self._proxy_drive_bus,
            self._drive_bus,
            self._tap_bus,
        ):
            if bus is not None:
                bus.shutdown()
        return self.recording

    # -- observing -------------------------------------------------------------------------

    def _tap(self) -> None:
        assert self._tap_bus is not None
        decode = self.roles.decode_command
        while not self._stop.is_set():
            msg = self._tap_bus.recv(0.05)
            if msg is None or msg.is_error_frame:
                continue
            command = decode(msg)  # None: not a command, or a corrupted one the drive rejects too
            if command is not None:
                self.commands_seen.append((msg.timestamp, command[0], command[1]))

    def _on_event(self, sample: zenoh.Sample) -> None:
        with self._events_lock:
            self.events.append(json.loads(sample.payload.to_bytes()))

    def clear_events(self) -> None:
        """Forget the events received so far."""
        with self._events_lock:
            self.events.clear()

    def events_of(self, kind: str) -> list[dict[str, Any]]:
        """The events of ``kind`` received so far."""
        with self._events_lock:
            return [event for event in self.events if event.get("kind") == kind]

    def wait(self, what: str, ready: Callable[[], Any], timeout_s: float = WAIT_S) -> Any:
        """Poll ``ready()`` every millisecond until truthy; returns its value.

        Raises
        ------
        TimeoutError
            Naming ``what``.
        """
        deadline = time.monotonic() + timeout_s
        while not (value := ready()):
            if time.monotonic() > deadline:
                raise TimeoutError(f"timed out after {timeout_s:g} s waiting for {what}")
            time.sleep(0.001)
        return value

    def command(self, verb: str, payload: dict[str, Any] | None = None) -> dict[str, Any]:
        """Carry out a mode command as the endpoint would; returns the reply."""
        return self.service.handle(verb, json.dumps(payload).encode() if payload is not None else b"")

    def start_run(self, payload: dict[str, Any] | None = None) -> dict[str, Any]:
        """``start`` and wait until running (or refused)."""
        reply = self.command("start", payload)
        if not reply["ok"]:
            raise RuntimeError(f"start refused: {reply.get('reason')}")
        return reply

    def wait_mode(self, modes: Sequence[str], timeout_s: float = WAIT_S) -> str:
        """Wait until the service's mode is one of ``modes``."""
        return str(
            self.wait(
                f"mode in {list(modes)}", lambda: self.service.mode if self.service.mode in modes else "", timeout_s
            )
        )

    def place_arm_at_start(self) -> None:
        """Put the arm back at the task's start, at rest, by hand (drives not enabled)."""
        self.emulator.place_arm(*start_state(self.robot.arm, self.trajectory, "on-trajectory"))

    def drives_safe(self) -> bool:
        """Every emulated drive is out of its enabled state and applies zero torque."""
        return all(not drive.enabled and drive.torque_nm == 0.0 for drive in self.emulator.drives)

    def drive_states(self) -> list[str]:
        """Each emulated drive's state and fault as its protocol names them, e.g. ``disabled/none``
        (hil-drive), ``fault/…`` (CiA 402), ``idle/watchdog_timer_expired`` (ODrive)."""
        return [f"{summary['state']}/{summary['fault']}" for summary in (d.summary() for d in self.emulator.drives)]
