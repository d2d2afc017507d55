"""The controller service on real Zenoh sessions over loopback (multicast scouting off, a free
port per test): a :class:`ControllerService` over the in-process emulator
(:func:`hil.loop.session.cohosted_bus`) with its :class:`ServiceEndpoint` on the hub session,
``serve()`` on a thread of its own, and a client session that queries and subscribes as a
monitor or ``hil cmd`` would.

Every key expression is checked (state, status, stats, events, the config queryable, the
liveliness token) and every command, refusals included. The rigs run in lockstep (their
files' timing): telemetry is lossless, and a trajectory runs at about 10 cycles per
millisecond of wall clock (the hold after it is paced at the rig's period). Whole runs are
0.5–1 s long. Commands that must land mid-run (stop, estop, a drive fault, a switch) go to a
run of :data:`LONG_S`, stopped once they are checked: a lockstep loop holds the GIL between
cycles, and on a busy host one command took ~2000 cycles to be carried out, a few checks
~10 000. (Realtime runs were tried for these and are worse here: on the shared 2-vCPU host
they miss encoder deadlines, and their torque steps vary with the wake-up jitter.)
"""

from __future__ import annotations

import json
import math
import re
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import can
import numpy as np
import pytest
import zenoh

from drivers.protocol import ControlCommand, NodeCodec
from hil.control import load_controller
from hil.control.base import Controller
from hil.control.gains import gains_of, with_gains
from hil.loop.controller_loop import torque_limits
from hil.loop.session import cohosted_bus, resolve_rig
from hil.run.start import start_state
from hil.service.controller_service import ControllerService
from hil.service.endpoint import ServiceEndpoint
from hil.telemetry import messages, state
from hil.telemetry.keys import RigKeys
from hil.trajectories import load_trajectory
from hil_common.robots import load_robot
from plant_emulator.cohosted import LeanVirtualBus

STATS_NAMES = [name for name, _, _ in messages.STATS_KEYS]
LONG_S = 30.0  # the trajectory of runs that a command must reach mid-run [s]
LONG_CYCLES = 30_000  # its cycles on the SCARA
WAIT_S = 10.0  # longest wait for anything; every wait normally ends in milliseconds


class Service:
    """One rig's controller service with the emulator in this process, on ``hub``, watched
    from ``client``.

    Parameters
    ----------
    hub, client
        Open Zenoh sessions: the service's (listening) and a client's (connected to it).
    rig_name
        ``scara`` or ``cicese``.
    duration_s
        Length of the service's default trajectory [s].
    ideal_sensors
        Replace the rig's encoders and velocity estimate by ideal ones (noise-free torques).
    """

    def __init__(
        self,
        hub: zenoh.Session,
        client: zenoh.Session,
        rig_name: str = "scara",
        duration_s: float = 1.0,
        ideal_sensors: bool = False,
    ) -> None:
        rig = resolve_rig(rig_name)
        self.robot = load_robot(rig.robot)
        self.trajectory = load_trajectory(self.robot.trajectory, duration_s)
        if ideal_sensors:
            rig = rig.with_ideal_sensors(start_state(self.robot.arm, self.trajectory, self.robot.start)[0])
        self.rig, self.bus, self.emulator_bus = cohosted_bus(rig, self.robot, self.trajectory, self.robot.start)
        self.service = ControllerService(self.rig, self.bus, duration_s=duration_s, ideal_sensors=ideal_sensors)
        self.keys = RigKeys(self.rig.name)
        self.client = client
        self.state: list[dict[str, Any]] = []
        self.status: list[dict[str, Any]] = []
        self.stats: list[dict[str, Any]] = []
        self.events: list[dict[str, Any]] = []
        self.other: list[str] = []
        self._sub = client.declare_subscriber(self.keys.all, zenoh.handlers.FifoChannel(1 << 18))
        self._await_subscription(hub)
        self.endpoint = ServiceEndpoint(self.service, hub)
        self.endpoint.start()
        self.shutdown = threading.Event()
        self.thread = threading.Thread(target=self.service.serve, args=(self.shutdown,), name="test-serve", daemon=True)
        self.thread.start()
        self.closed = False

    def _await_subscription(self, hub: zenoh.Session) -> None:
        """Put probes from the hub until the client's subscriber gets one: from then on nothing
        the service publishes is lost to a subscription still on its way."""
        probe = f"{self.keys.prefix}/probe"
        deadline = time.monotonic() + WAIT_S
        while time.monotonic() < deadline:
            hub.put(probe, b"probe")
            time.sleep(0.01)
            while (sample := self._sub.try_recv()) is not None:
                if str(sample.key_expr) == probe:
                    return
        raise AssertionError("the client's subscriber never saw the hub's probe")

    # -- what arrives ------------------------------------------------------------------------

    def drain(self) -> None:
        """Sort everything received so far by key."""
        while (sample := self._sub.try_recv()) is not None:
            key = str(sample.key_expr)
            payload = sample.payload.to_bytes()
            if key == self.keys.state:
                assert str(sample.encoding) == state.BINARY_ENCODING
                self.state.append(state.decode(payload))
            elif key == self.keys.status:
                self.status.append(json.loads(payload))
            elif key == self.keys.stats:
                self.stats.append(json.loads(payload))
            elif key == self.keys.events:
                self.events.append(json.loads(payload))
            elif key != f"{self.keys.prefix}/probe":
                self.other.append(key)

    def wait(self, what: str, ready: Callable[[], Any], timeout_s: float = WAIT_S) -> Any:
        """Drain until ``ready()`` is truthy; returns its value."""
        deadline = time.monotonic() + timeout_s
        while True:
            self.drain()
            value = ready()
            if value:
                return value
            if time.monotonic() > deadline:
                raise AssertionError(f"timed out after {timeout_s:g} s waiting for {what}")
            time.sleep(0.005)

    def events_of(self, kind: str) -> list[dict[str, Any]]:
        return [e for e in self.events if e["kind"] == kind]

    def run_end(self, run: int) -> dict[str, Any]:
        """The ``run-end`` event of run ``run`` (waits for it)."""
        found = lambda: [e for e in self.events_of("run-end") if e["data"]["run"] == run]  # noqa: E731
        return self.wait(f"run-end of run {run}", found)[0]

    def samples(self, run: int, phase: int | None = None) -> list[dict[str, Any]]:
        return [s for s in self.state if s["run"] == run and (phase is None or s["phase"] == phase)]

    def last_status(self) -> dict[str, Any]:
        self.drain()
        return self.status[-1]

    def wait_status(
        self, what: str, ready: Callable[[dict[str, Any]], bool], timeout_s: float = WAIT_S
    ) -> dict[str, Any]:
        """The first status published from now on that satisfies ``ready``."""
        self.drain()
        seen = len(self.status)
        found = lambda: next((s for s in self.status[seen:] if ready(s)), None)  # noqa: E731
        status: dict[str, Any] = self.wait(f"a status with {what}", found, timeout_s)
        return status

    def wait_drives(self, drive_state: str) -> dict[str, Any]:
        """The last status if its drives are all in ``drive_state``, else the next one that says
        so (a change of drive state alone waits for the 1 Hz heartbeat)."""
        wanted = [drive_state] * 2
        if drive_states(self.last_status()) == wanted:
            return self.status[-1]
        return self.wait_status(f"drives {drive_state}", lambda s: drive_states(s) == wanted)

    # -- commands ------------------------------------------------------------------------------

    def cmd(self, verb: str, payload: bytes | str = b"") -> dict[str, Any]:
        """Query ``hil/<rig>/cmd/<verb>``: exactly one reply, ``ok`` replies as replies and
        refusals as error replies, both JSON with ``ok``, ``verb`` and ``mode``."""
        raw = payload.encode() if isinstance(payload, str) else payload
        replies = list(self.client.get(self.keys.command(verb), payload=raw, timeout=15.0))
        assert len(replies) == 1, f"{verb}: {len(replies)} replies"
        reply = replies[0]
        sample = reply.ok if reply.ok is not None else reply.err
        assert str(sample.encoding) == messages.JSON_ENCODING
        body: dict[str, Any] = json.loads(sample.payload.to_bytes())
        assert body["ok"] is (reply.ok is not None), body
        assert body["verb"] == verb and body["mode"] in messages.MODES
        assert ("message" if body["ok"] else "reason") in body
        return body

    def config(self) -> dict[str, Any]:
        replies = list(self.client.get(self.keys.config, timeout=5.0))
        assert len(replies) == 1 and replies[0].ok is not None
        assert str(replies[0].ok.encoding) == messages.JSON_ENCODING
        config: dict[str, Any] = json.loads(replies[0].ok.payload.to_bytes())
        return config

    def alive(self) -> list[str]:
        return sorted(
            str(r.ok.key_expr) for r in self.client.liveliness().get(self.keys.alive, timeout=2.0) if r.ok is not None
        )

    def start_and_wait_running(self, payload: bytes | str = b"") -> dict[str, Any]:
        reply = self.cmd("start", payload)
        assert reply["ok"], reply
        assert reply["mode"] == "running" and re.match(r"run \d+ started: ", reply["message"])
        return reply

    def quick_stop(self, node: int) -> None:
        """A DRIVE_CONTROL quick-stop to drive ``node`` from a third node on the bus (as an
        operator's stop button on the drive would): the drive goes to FAULT."""
        codec = NodeCodec(node)
        bus = LeanVirtualBus(channel=self.rig.bus.channel)
        try:
            bus.send(
                can.Message(
                    arbitration_id=codec.drive_control_id,
                    is_extended_id=False,
                    data=codec.encode_drive_control(ControlCommand.QUICK_STOP),
                )
            )
        finally:
            bus.shutdown()

    def close(self) -> None:
        """Stop ``serve()`` (it stops a run or a hold in progress), withdraw the endpoint, shut
        the buses down."""
        if self.closed:
            return
        self.closed = True
        try:
            self.shutdown.set()
            self.thread.join(WAIT_S)
            assert not self.thread.is_alive(), "serve() did not return after shutdown"
        finally:
            self.endpoint.close()
            self.bus.shutdown()
            self.emulator_bus.shutdown()
        time.sleep(0.05)
        self.drain()
        assert self.other == []


def drive_states(status: dict[str, Any]) -> list[str]:
    return [d["state"] for d in status["drives"]]


def mode_of(status: dict[str, Any]) -> tuple[str, bool]:
    return status["mode"], status["holding"]


@pytest.fixture
def make_service(hub_session: zenoh.Session, client_session: zenoh.Session) -> Iterator[Callable[..., Service]]:
    made: list[Service] = []

    def make(rig_name: str = "scara", duration_s: float = 1.0, ideal_sensors: bool = False) -> Service:
        service = Service(hub_session, client_session, rig_name, duration_s, ideal_sensors)
        made.append(service)
        service.wait("the first status", lambda: service.status)  # up
        return service

    try:
        yield make
    finally:
        for service in made:
            service.close()


# -- the checks every run gets -----------------------------------------------------------------


def check_state(
    svc: Service, run: int, trajectory_cycles: int | None = None
) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Check run ``run``'s state samples; returns its phase-0 and phase-1 samples.

    - cycle indices continuous from 0 (lockstep telemetry is lossless), through the hold;
    - phase 0, then phase 1; ``trajectory_cycles`` phase-0 samples if given;
    - t = k·T, the reference of phase 0 is the trajectory's, of phase 1 constant;
    - x_m is the forward kinematics of q_rad, error = reference − position in the law's space,
      the reference of the other space NaN;
    - torques within the limits, current = torque / (gear · kt · direction).

    Waits for the samples first: events and status overtake the state samples, which a
    lockstep run may queue ~2000 deep.
    """
    if trajectory_cycles is None:
        trajectory_cycles = svc.run_end(run)["data"]["result"]["cycles"]
    svc.wait(
        f"{trajectory_cycles} samples of run {run}",
        lambda: len(svc.samples(run, state.PHASE_TRAJECTORY)) >= trajectory_cycles,
    )
    samples = svc.samples(run)
    assert samples, f"no state samples of run {run}"
    cycles = [s["cycle"] for s in samples]
    assert cycles == list(range(len(samples))), "cycle indices are not continuous from 0"
    phases = [s["phase"] for s in samples]
    # a run that starts where an earlier one left the arm first approaches the trajectory's start
    order = {state.PHASE_APPROACH: 0, state.PHASE_TRAJECTORY: 1, state.PHASE_HOLD: 2}
    assert set(phases) <= set(order) and phases == sorted(phases, key=order.__getitem__)
    approach = phases.count(state.PHASE_APPROACH)
    tracking = [s for s in samples if s["phase"] == state.PHASE_TRAJECTORY]
    holding = [s for s in samples if s["phase"] == state.PHASE_HOLD]
    assert len(tracking) == trajectory_cycles
    period_s = svc.rig.period_s
    fk = svc.robot.arm.forward_kinematics
    operational = svc.service.controller.space == "operational"
    limits = torque_limits(svc.rig, svc.robot)
    joints = svc.rig.joints
    stamps = [s["stamp_ns"] for s in samples]
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
    trajectory = load_trajectory(svc.service.trajectory.name, svc.service.trajectory.duration_s)
    for s in samples:
        assert s["t_s"] == (s["cycle"] - approach) * period_s
        assert s["x_m"] == fk(s["q_rad"])
        if operational:
            assert all(math.isnan(v) for v in s["q_d_rad"]) and all(math.isfinite(v) for v in s["x_d_m"])
            reference, position = s["x_d_m"], s["x_m"]
        else:
            assert all(math.isnan(v) for v in s["x_d_m"]) and all(math.isfinite(v) for v in s["q_d_rad"])
            reference, position = s["q_d_rad"], s["q_rad"]
        assert s["error"] == (reference[0] - position[0], reference[1] - position[1])
        for j in (0, 1):
            assert abs(s["tau_nm"][j]) <= limits[j]
            assert s["current_a"][j] == pytest.approx(joints[j].current_a(s["tau_nm"][j]), rel=1e-12, abs=1e-12)
        assert 0 < s["compute_ns"] < s["latency_ns"]
    for s in tracking:
        if svc.rig.timing == "lockstep":
            assert s["lateness_ns"] == 0  # a cycle is due when the previous one ends
        expected = trajectory.sample(s["t_s"]).pos
        assert (s["x_d_m"] if operational else s["q_d_rad"]) == expected
    if holding:
        held = {(s["x_d_m"] if operational else s["q_d_rad"]) for s in holding}
        assert len(held) == 1, "the hold's reference moved"
    return tracking, holding


def check_result(svc: Service, run: int, tracking: list[dict[str, Any]]) -> dict[str, Any]:
    """The run-end event's result against the samples: its cycles are the phase-0 samples and
    its error figures are the samples' ``error`` field (max of hypot: exact)."""
    event = svc.run_end(run)
    result: dict[str, Any] = event["data"]["result"]
    assert result["run"] == run and result["cycles"] == len(tracking)
    assert result["rig"] == svc.rig.name
    assert result["timing"] == svc.rig.timing and result["period_s"] == svc.rig.period_s
    error = np.array([s["error"] for s in tracking])
    if svc.service.controller.space == "operational":
        assert result["max_error_m"] == float(np.hypot(error[:, 0], error[:, 1]).max())
        assert result["rms_joint_error_deg"] is None
    else:
        assert result["max_error_m"] is None
        rms = np.sqrt(np.mean(np.degrees(error) ** 2, axis=0))
        assert result["rms_joint_error_deg"] == pytest.approx(list(rms), rel=1e-12)
    tau = np.array([s["tau_nm"] for s in tracking])
    assert result["peak_torque_nm"] == [float(v) for v in np.max(np.abs(tau), axis=0)]
    return result


def check_refused(svc: Service, verb: str, payload: bytes | str, reason: str) -> dict[str, Any]:
    """``verb`` refused with ``reason`` in its reply, the mode unchanged, and a ``command``
    event saying so."""
    mode_before = (svc.service.mode, svc.service.holding)

    def settled() -> bool:  # the client has seen the service get into this mode
        last = svc.events_of("mode")[-1]["data"]
        return (last["mode"], last.get("holding", False)) == mode_before and mode_of(svc.status[-1]) == mode_before

    svc.wait(f"the mode event and status of {mode_before}", settled)
    mode_events = len(svc.events_of("mode"))
    reply = svc.cmd(verb, payload)
    assert reply["ok"] is False, reply
    assert reason in reply["reason"], reply["reason"]
    assert reply["mode"] == mode_before[0]
    assert (svc.service.mode, svc.service.holding) == mode_before
    event = svc.wait(
        f"the command event of {verb}",
        lambda: [
            e for e in svc.events_of("command") if e["data"]["verb"] == verb and e["data"]["reason"] == reply["reason"]
        ],
    )[-1]
    assert event["data"]["ok"] is False and event["level"] == messages.LEVELS["warning"]
    assert reply["reason"] in event["message"]
    # events are published in order: had the mode changed, its event would be in by now
    assert len(svc.events_of("mode")) == mode_events and mode_of(svc.last_status()) == mode_before
    return reply


# -- idle: heartbeats, config, liveliness ------------------------------------------------------


def test_an_idle_service_heartbeats_answers_config_and_is_alive(make_service):
    svc = make_service("scara")
    svc.wait_status("the drives seen", lambda s: all(d["seen"] for d in s["drives"]))
    up = svc.events[0]
    assert up["kind"] == "mode" and up["message"] == "controller service of rig scara up, mode idle"
    assert up["name"] == "hil.controller" and set(up) >= set(messages.EVENT_SCHEMA["required"])
    status = svc.last_status()
    assert set(status) >= set(messages.STATUS_SCHEMA["required"])
    assert (status["rig"], status["mode"], status["holding"], status["run"]) == ("scara", "idle", False, 0)
    assert (status["controller"], status["space"], status["trajectory"]) == (
        "pd-fm-lowcost",
        "operational",
        "bertol-wave",
    )
    assert (status["cycle"], status["t_s"], status["stop_reason"]) == (None, None, None)
    assert (status["end_of_run"], status["timing"]) == ("hold", "lockstep")
    assert [(d["node"], d["joint"]) for d in status["drives"]] == [(1, "joint1"), (2, "joint2")]
    assert drive_states(status) == ["disabled", "disabled"]

    # ~2.5 s of idle: status and stats at 1 Hz, nothing else
    svc.drain()
    counts = (len(svc.status), len(svc.stats), len(svc.events))
    time.sleep(2.5)
    svc.drain()
    statuses, stats = svc.status[counts[0] :], svc.stats[counts[1] :]
    assert 2 <= len(statuses) <= 3 and 2 <= len(stats) <= 3
    assert all(mode_of(s) == ("idle", False) for s in statuses)
    for s in stats:
        assert list(s) == STATS_NAMES
        assert 0.9 < s["window_s"] < 1.5 and s["cycles"] == 0 and s["deadline_misses"] == 0
        assert s["lateness_us_p50"] is None and s["compute_us_max"] is None
        assert (s["telemetry_published"], s["telemetry_dropped"], s["telemetry_dropped_total"]) == (0, 0, 0)
        assert s["bus_frames_per_s"] > 0  # the drives' 10 Hz STATUS frames, drained between runs
    gaps = np.diff([s["stamp_ns"] for s in stats]) / 1e9
    assert all(0.9 < g < 1.3 for g in gaps)
    assert svc.state == [] and len(svc.events) == counts[2]

    config = svc.config()
    assert config["rig"]["name"] == "scara" and config["rig"]["bus"]["interface"] == "virtual"
    assert (config["robot"], config["controller"], config["space"]) == ("scara", "pd-fm-lowcost", "operational")
    assert config["gains"] == {"kp_per_s": 100.0, "kd_ns_per_m": 200.0}
    assert (config["trajectory"], config["duration_s"], config["period_s"], config["timing"]) == (
        "bertol-wave",
        1.0,
        0.001,
        "lockstep",
    )
    assert config["controller_description"]

    assert svc.alive() == ["hil/scara/alive/controller"]
    svc.close()
    assert svc.events[-1]["message"] == "controller service of rig scara going down"
    assert svc.alive() == []  # (the queryables go with the session, which the caller closes)


# -- a run, on every key -----------------------------------------------------------------------


def test_a_run_publishes_state_status_stats_and_events(make_service):
    svc = make_service("scara", duration_s=1.0)
    reply = svc.start_and_wait_running()
    assert reply["message"] == "run 1 started: pd-fm-lowcost on bertol-wave" and reply["run"] == 1
    svc.wait_status("holding", lambda s: mode_of(s) == ("idle", True))
    svc.wait("200 hold samples", lambda: len(svc.samples(1, state.PHASE_HOLD)) >= 200)
    tracking, holding = check_state(svc, 1, trajectory_cycles=1000)
    assert holding[0]["x_d_m"] == tracking[-1]["x_d_m"]  # the trajectory's last point, held
    result = check_result(svc, 1, tracking)
    assert result["stop_reason"] is None and result["trajectory"] == "bertol-wave" and result["duration_s"] == 1.0

    # events, in order
    kinds = [(e["kind"], e["message"]) for e in svc.events]
    expected = [
        ("run-start", "run 1: pd-fm-lowcost on bertol-wave (1 s)"),
        ("mode", "mode idle → enabling"),
        ("mode", "mode enabling → running"),
        ("command", "start: run 1 started: pd-fm-lowcost on bertol-wave"),
        ("mode", "mode running → idle (holding)"),
    ]
    positions = [kinds.index(e) for e in expected]
    assert positions == sorted(positions)
    start = svc.events_of("run-start")[0]["data"]
    assert start == {
        "run": 1,
        "rig": "scara",
        "robot": "scara",
        "controller": "pd-fm-lowcost",
        "space": "operational",
        "trajectory": "bertol-wave",
        "duration_s": 1.0,
        "period_s": 0.001,
        "timing": "lockstep",
        "gains": {"kp_per_s": 100.0, "kd_ns_per_m": 200.0},
        "end_of_run": "hold",
    }
    command = [e for e in svc.events_of("command") if e["data"]["verb"] == "start"][0]
    assert command["data"]["ok"] is True and command["data"]["reason"] is None
    run_end = svc.run_end(1)
    assert run_end["message"] == "run 1 completed: 1000 cycles" and run_end["level"] == messages.LEVELS["info"]

    # status on a change shows the mode when it goes out (a lockstep run may be over by then:
    # the mode events are the record of every change), and while holding at 1 Hz
    modes = [mode_of(s) for s in svc.status]
    assert modes[0] == ("idle", False) and ("idle", True) in modes
    assert set(modes) <= {("idle", False), ("enabling", False), ("running", False), ("idle", True)}
    assert [(e["data"]["mode"], e["data"].get("holding")) for e in svc.events_of("mode")][1:] == [
        ("enabling", False),
        ("running", False),
        ("idle", True),
    ]
    holding_status = svc.last_status()
    assert holding_status["run"] == 1 and holding_status["cycle"] is not None  # the last sample published
    assert holding_status["t_s"] == pytest.approx(holding_status["cycle"] * 0.001)
    assert drive_states(holding_status) == ["enabled", "enabled"]

    # stats of a window with cycles in it (the hold is paced at 1 kHz)
    stats = svc.wait("stats with cycles", lambda: [s for s in svc.stats if s["cycles"] > 0])[-1]
    assert list(stats) == STATS_NAMES
    assert stats["telemetry_published"] == stats["cycles"] and stats["telemetry_dropped_total"] == 0
    assert stats["lateness_us_p50"] <= stats["lateness_us_p99"] <= stats["lateness_us_max"]
    assert 0 < stats["compute_us_p50"] <= stats["compute_us_max"]
    assert 0 < stats["bus_load_fraction"] < 1 and stats["bus_frames_per_s"] > 1000

    # stop while holding: drives disabled, samples end; stop again: nothing to stop
    reply = svc.cmd("stop")
    assert (reply["ok"], reply["message"], reply["mode"]) == (True, "stopped, drives disabled", "idle")
    status = svc.wait_status("idle, not holding", lambda s: mode_of(s) == ("idle", False))
    assert status["stop_reason"] is None
    svc.wait_drives("disabled")
    time.sleep(0.05)
    svc.drain()
    count = len(svc.state)
    time.sleep(0.1)
    svc.drain()
    assert len(svc.state) == count, "state samples after the drives were disabled"
    check_state(svc, 1, trajectory_cycles=1000)  # the whole hold was delivered, gapless
    reply = svc.cmd("stop")
    assert (reply["ok"], reply["message"]) == (True, "nothing to stop (mode idle, drives disabled)")
    assert svc.service.results[0]["cycles"] == 1000


def stop_to_hold(svc: Service, run: int = 1) -> int:
    """``stop`` mid-run: the arm held where it is, under control; returns the cycle it stopped at."""
    reply = svc.cmd("stop")
    assert reply["ok"] and re.fullmatch(
        r"stopped at t = [0-9.]+ s, holding the position under control", reply["message"]
    )
    assert reply["mode"] == "idle"  # (holding)
    svc.wait_status("holding", lambda s: mode_of(s) == ("idle", True))
    stopped_at = round(float(re.search(r"t = ([0-9.]+) s", reply["message"]).group(1)) / svc.rig.period_s)
    assert 0 < stopped_at < LONG_CYCLES, "the stop came after the trajectory's end"
    return stopped_at


def test_stop_mid_run_holds_where_the_arm_is_then_disables(make_service):
    svc = make_service("scara", duration_s=LONG_S)
    svc.start_and_wait_running()
    svc.wait("the first sample", lambda: svc.state)
    stopped_at = stop_to_hold(svc)
    svc.wait("100 hold samples", lambda: len(svc.samples(1, state.PHASE_HOLD)) >= 100)
    tracking, holding = check_state(svc, 1, trajectory_cycles=stopped_at)
    assert holding[0]["x_d_m"] == tracking[-1]["x_m"]  # held where the arm was when stopped
    result = check_result(svc, 1, tracking)
    assert result["stop_reason"] == f"stopped by command at t = {stopped_at * 0.001:.4f} s"
    assert svc.run_end(1)["message"].startswith(f"run 1 stopped by command at t = {stopped_at * 0.001:.4f} s")
    assert drive_states(svc.last_status()) == ["enabled", "enabled"]
    # the phase-1 samples go on until the second stop
    count = len(svc.samples(1, state.PHASE_HOLD))
    svc.wait("more hold samples", lambda: len(svc.samples(1, state.PHASE_HOLD)) > count + 50)
    reply = svc.cmd("stop")
    assert (reply["ok"], reply["message"]) == (True, "stopped, drives disabled")
    svc.wait_status("idle, not holding", lambda s: mode_of(s) == ("idle", False))
    svc.wait_drives("disabled")
    check_state(svc, 1, trajectory_cycles=stopped_at)


def test_start_and_set_trajectory_are_refused_while_running(make_service):
    svc = make_service("scara", duration_s=LONG_S)
    svc.start_and_wait_running()
    check_refused(svc, "start", b"", "already running run 1: stop first")
    check_refused(svc, "start", b'{"controller": "pd"}', "already running run 1: stop first")
    check_refused(
        svc,
        "set-trajectory",
        b'{"trajectory": "bertol-wave", "duration_s": 1}',
        "cannot change the trajectory of a run: stop first",
    )
    assert svc.config()["duration_s"] == LONG_S
    stopped_at = stop_to_hold(svc)
    # holding counts as a run too: no new trajectory until the drives are disabled
    check_refused(svc, "set-trajectory", b'{"trajectory": "bertol-wave"}', "cannot change the trajectory of a run")
    tracking, _ = check_state(svc, 1, trajectory_cycles=stopped_at)
    check_result(svc, 1, tracking)
    assert svc.service.run_number == 1


@pytest.mark.parametrize("holding", [False, True])
def test_shutdown_ends_a_run_or_a_hold_and_disables_the_drives(make_service, holding):
    """``serve()`` returns when its shutdown event is set, whatever the loop is doing (it only
    sees the event between runs, so the service queues a disabling stop for the loop)."""
    svc = make_service("scara", duration_s=LONG_S)
    svc.start_and_wait_running()
    svc.wait("the first sample", lambda: svc.state)
    stopped_at = stop_to_hold(svc) if holding else None
    if holding:
        svc.run_end(1)  # summarised on a thread of its own while the loop holds
    begun = time.monotonic()
    svc.shutdown.set()
    svc.thread.join(WAIT_S)
    assert not svc.thread.is_alive() and time.monotonic() - begun < 2.0
    assert (svc.service.mode, svc.service.holding) == ("idle", False)
    assert [s.state for s in svc.service.drives.drive_status()] == ["disabled", "disabled"]
    svc.close()
    end = svc.run_end(1)
    if holding:
        assert end["data"]["result"]["stop_reason"] == f"stopped by command at t = {stopped_at * 0.001:.4f} s"
    else:
        assert re.fullmatch(r"run 1 stopped by command at t = [0-9.]+ s: \d+ cycles", end["message"])
    tracking, _ = check_state(svc, 1)
    assert 0 < len(tracking) < LONG_CYCLES and check_result(svc, 1, tracking)["stop_reason"].startswith(
        "stopped by command"
    )
    assert mode_of(svc.status[-1]) == ("idle", False)  # the last status, at close


# -- refusals while idle -----------------------------------------------------------------------

IDLE_REFUSALS = [
    ("bogus", b"", "unknown command 'bogus'"),
    ("start", b"{", "start: payload is not JSON"),
    ("start", b"[1, 2]", "payload must be a JSON object, got list"),
    ("start", b'{"speed": 2}', "start: unknown key 'speed'"),
    ("start", b'{"duration_s": -1}', "duration_s must be a positive number of seconds, got -1"),
    ("start", b'{"duration_s": NaN}', "duration_s must be a positive number of seconds, got nan"),
    ("start", b'{"controller": 3}', "controller must be a non-empty string, got 3"),
    ("set-controller", b"{}", "set-controller: missing key 'controller'"),
    ("set-gains", b'{"kp_per_s": NaN}', "gain kp_per_s must be finite, got nan"),
    ("set-gains", b'{"kp_per_s": -5}', "gain kp_per_s must be positive, got -5"),
    ("set-gains", b'{"kd_ns_per_m": 0}', "gain kd_ns_per_m must be positive, got 0"),
    ("set-gains", b'{"kp_per_s": "fast"}', "gain kp_per_s must be a number, got 'fast'"),
    ("set-gains", b'{"kp_per_s": true}', "gain kp_per_s must be a number, got True"),
    ("set-gains", b'{"kp_per_s": [1, 2]}', "gain kp_per_s takes one number"),
    ("set-gains", b'{"kp_n_per_m": 100}', "controller pd-fm-lowcost has no gain 'kp_n_per_m'"),
    # a controller there is no file of for this robot
    ("set-controller", b'{"controller": "pd-ff"}', "has gains for robot 'cicese', not 'scara'"),
    ("start", b'{"controller": "pd-ff"}', "has gains for robot 'cicese', not 'scara'"),
    ("set-controller", b'{"controller": "no-such-law"}', "no-such-law"),
    ("set-trajectory", b'{"trajectory": "no-such-trajectory"}', "no-such-trajectory"),
    # a joint-space trajectory for an operational-space law
    (
        "set-trajectory",
        b'{"trajectory": "kelly-joint"}',
        "controller pd-fm-lowcost works in operational space but trajectory kelly-joint is in joint space",
    ),
    (
        "start",
        b'{"trajectory": "kelly-joint"}',
        "works in operational space but trajectory kelly-joint is in joint space",
    ),
]


def test_refused_commands_leave_the_mode_as_it_was_and_say_why(make_service):
    svc = make_service("scara", duration_s=1.0)
    config = svc.config()
    for verb, payload, reason in IDLE_REFUSALS:
        reply = check_refused(svc, verb, payload, reason)
        assert reply["mode"] == "idle"
    assert svc.config() == config  # nothing changed
    assert svc.state == [] and svc.events_of("run-start") == []
    assert mode_of(svc.last_status()) == ("idle", False)
    # clear-fault and stop with nothing to clear or stop are fine, and change nothing
    assert svc.cmd("clear-fault")["message"] == "no fault to clear (mode idle)"
    assert svc.cmd("stop")["message"] == "nothing to stop (mode idle, drives disabled)"

    # while idle, the next run's trajectory, controller and gains can be changed
    reply = svc.cmd("set-trajectory", b'{"trajectory": "bertol-wave", "duration_s": 0.5}')
    assert reply["ok"] and reply["message"] == "trajectory bertol-wave (0.5 s) for the next start"
    reply = svc.cmd("set-controller", b'{"controller": "pd-mbt"}')
    assert reply["ok"] and reply["message"] == "pd-mbt for the next start"
    assert reply["gains"] == {"kp_per_s": 100.0, "kd_ns_per_m": 200.0}
    reply = svc.cmd("set-gains", b'{"kp_per_s": 80}')
    assert reply["ok"] and reply["gains"] == {"kp_per_s": 80.0, "kd_ns_per_m": 200.0}
    controller_events = svc.wait(
        "controller events", lambda: len(svc.events_of("controller")) >= 2 and svc.events_of("controller")
    )
    assert controller_events[-1]["data"] == {"controller": "pd-mbt", "gains": {"kp_per_s": 80.0, "kd_ns_per_m": 200.0}}
    config = svc.config()
    assert (config["controller"], config["gains"], config["trajectory"], config["duration_s"]) == (
        "pd-mbt",
        {"kp_per_s": 80.0, "kd_ns_per_m": 200.0},
        "bertol-wave",
        0.5,
    )
    status = svc.wait_status("pd-mbt", lambda s: s["controller"] == "pd-mbt")
    assert mode_of(status) == ("idle", False)
    svc.start_and_wait_running()
    svc.run_end(1)
    result = check_result(svc, 1, check_state(svc, 1, trajectory_cycles=500)[0])
    assert result["controller"] == "pd-mbt" and result["duration_s"] == 0.5
    assert svc.events_of("run-start")[0]["data"]["gains"] == {"kp_per_s": 80.0, "kd_ns_per_m": 200.0}


# -- fault and estop ---------------------------------------------------------------------------


def test_a_drive_fault_refuses_start_until_cleared(make_service):
    svc = make_service("scara", duration_s=LONG_S)
    svc.start_and_wait_running()
    svc.wait("the first sample", lambda: svc.state)
    svc.quick_stop(node=2)
    status = svc.wait_status("fault", lambda s: s["mode"] == "fault")
    assert "drive node 2 (joint2) fault: quick_stop" in status["stop_reason"]
    assert drive_states(svc.wait_status("drive 2 in fault", lambda s: drive_states(s)[1] == "fault"))[1] == "fault"
    fault = svc.wait("a fault event", lambda: svc.events_of("fault"))[0]
    assert fault["level"] == messages.LEVELS["error"] and "quick_stop" in fault["data"]["reason"]
    tracking, holding = check_state(svc, 1)
    assert holding == [] and 0 < len(tracking) < LONG_CYCLES
    result = check_result(svc, 1, tracking)
    assert "quick_stop" in result["stop_reason"]

    reason = check_refused(svc, "start", b"", "in fault (")["reason"]
    assert reason.endswith("clear-fault first") and "quick_stop" in reason
    check_refused(svc, "start", b'{"duration_s": 0.5}', "clear-fault first")
    assert svc.last_status()["mode"] == "fault"

    reply = svc.cmd("clear-fault")
    assert (reply["ok"], reply["message"], reply["mode"]) == (
        True,
        "fault cleared, drives disabled; start when ready",
        "idle",
    )
    svc.wait_status("idle", lambda s: mode_of(s) == ("idle", False) and s["stop_reason"] is None)
    svc.wait_drives("disabled")
    svc.start_and_wait_running(b'{"duration_s": 0.5}')
    svc.run_end(2)
    tracking, _ = check_state(svc, 2, trajectory_cycles=500)
    assert check_result(svc, 2, tracking)["stop_reason"] is None


def test_estop_from_running_and_from_holding_disables_the_drives(make_service):
    svc = make_service("scara", duration_s=LONG_S)
    svc.start_and_wait_running()
    svc.wait("the first sample", lambda: svc.state)
    reply = svc.cmd("estop", b'{"reason": "test"}')
    assert (reply["ok"], reply["message"], reply["mode"]) == (True, "drives zeroed and disabled", "estop")
    # latched at once with the reason given, then the loop's account of where it stopped
    status = svc.wait_status("the loop's estop", lambda s: s["mode"] == "estop" and s["stop_reason"] != "estop: test")
    assert re.fullmatch(r"estop at t = [0-9.]+ s: test", status["stop_reason"]) and status["holding"] is False
    assert drive_states(svc.wait_drives("disabled")) == ["disabled", "disabled"]
    result = check_result(svc, 1, check_state(svc, 1)[0])
    assert result["stop_reason"].startswith("estop at t = ")
    modes = [e["data"]["mode"] for e in svc.events_of("mode") if "mode" in e["data"]][1:]
    assert modes[-1] == "estop" and svc.events_of("mode")[-1]["level"] == messages.LEVELS["error"]

    # in estop: start refused, state unchanged, until clear-fault
    check_refused(svc, "start", b"", "in estop (estop at t = ")
    check_refused(svc, "start", b'{"duration_s": 0.5}', "clear-fault first")
    assert svc.cmd("clear-fault")["mode"] == "idle"

    # from holding
    svc.start_and_wait_running(b'{"duration_s": 0.5}')
    svc.wait_status("holding", lambda s: mode_of(s) == ("idle", True))
    reply = svc.cmd("estop")
    assert (reply["ok"], reply["mode"]) == (True, "estop")
    status = svc.wait_status("estop", lambda s: s["mode"] == "estop")
    assert status["holding"] is False and status["stop_reason"].endswith(": requested")
    svc.wait_drives("disabled")
    tracking, _ = check_state(svc, 2, trajectory_cycles=500)
    check_result(svc, 2, tracking)
    count = len(svc.state)
    time.sleep(0.1)
    svc.drain()
    assert len(svc.state) == count

    # from idle (nothing running): still estop
    assert svc.cmd("clear-fault")["mode"] == "idle"
    reply = svc.cmd("estop")
    assert (reply["ok"], reply["mode"]) == (True, "estop")
    check_refused(svc, "start", b"", "in estop (estop: requested): clear-fault first")


# -- bumpless switches -------------------------------------------------------------------------


def check_bumpless(svc: Service, old: Controller, new: Controller, reply: dict[str, Any]) -> dict[str, float]:
    """The switch's torques, recomputed from the samples: exactly the blend of both laws, and no
    step larger than the bound the blend allows.

    From the samples (q, q̇ as the loop measured them, the reference as the trajectory gives
    it) both laws are evaluated again: N_k (new) and O_k (old). For the B blend cycles from
    the switch cycle s the loop sends τ_k = w_k N_k + (1 − w_k) O_k with w_k = (k − s + 1)/B,
    w_{s−1} = 0 (then saturated); this is checked exactly. Hence

        τ_k − τ_{k−1} = w_k ΔN_k + (1 − w_k) ΔO_k + (w_k − w_{k−1}) (N_{k−1} − O_{k−1}),

    so per joint and cycle, saturation being 1-Lipschitz,

        |Δτ_k| ≤ max(|ΔN_k|, |ΔO_k|) + |N_{k−1} − O_{k−1}| / B        (k = s … s + B − 1),

    the laws' own steps on the cycle plus 1/B of their difference, and |Δτ_k| ≤ |ΔN_k| after
    the blend. The laws' own steps are taken on the same cycles, not from the 100 before the
    switch: a first version bounded them by 1.2 × the largest step in those 100 cycles and
    failed where the path's torque rate grows (by up to 35 % within 60 cycles). A switch
    without blending would step by |N_s − O_s| at once; that is checked to be well over the
    bound, or the test would prove nothing (with ideal sensors the laws' own steps are
    ~0.01 N·m, the jump ~1 N·m).
    """
    blend = round(svc.rig.service.switch_blend_s / svc.rig.period_s)
    match = re.fullmatch(
        rf"switched to {re.escape(new.name)} at t = ([0-9.]+) s \(blended over (\d+) cycles\)", reply["message"]
    )
    assert match, reply["message"]
    assert int(match.group(2)) == blend == 50
    s = round(float(match.group(1)) / svc.rig.period_s)
    after = blend + 10
    svc.wait("the blend's samples", lambda: len(svc.samples(1)) > s + after)
    samples = svc.samples(1)
    assert [x["cycle"] for x in samples] == list(range(len(samples)))
    assert s > 1, "switched before the first cycle"
    assert all(x["phase"] == state.PHASE_TRAJECTORY for x in samples[: s + after + 1]), "switched after the trajectory"
    lim = torque_limits(svc.rig, svc.robot)

    def law(controller: Controller, x: dict[str, Any]) -> tuple[float, float]:
        tau, _ = controller.law(x["q_rad"], x["dq_rad_s"], svc.trajectory.sample(x["t_s"]), controller.params, None)
        return tau

    def weight(k: int) -> float:
        return min(1.0, max(0.0, (k - s + 1) / blend))

    cycles = range(s - 1, s + after)
    new_tau = {k: law(new, samples[k]) for k in cycles}
    old_tau = {k: law(old, samples[k]) for k in cycles}
    worst = {"step": 0.0, "bound": 0.0}
    for k in range(s, s + after):
        w = 1.0 - max(0, blend - (k - s + 1)) / blend  # as the loop computes it
        n, o = new_tau[k], old_tau[k]
        demand = (w * n[0] + (1.0 - w) * o[0], w * n[1] + (1.0 - w) * o[1]) if w < 1.0 else n
        sent = tuple(min(max(demand[j], -lim[j]), lim[j]) for j in (0, 1))
        assert samples[k]["tau_nm"] == sent, f"cycle {k} (w = {w}): sent {samples[k]['tau_nm']}, blend gives {sent}"
        for j in (0, 1):
            step = abs(samples[k]["tau_nm"][j] - samples[k - 1]["tau_nm"][j])
            own = max(abs(n[j] - new_tau[k - 1][j]), abs(o[j] - old_tau[k - 1][j]))
            bound = own + (weight(k) - weight(k - 1)) * abs(new_tau[k - 1][j] - old_tau[k - 1][j])
            assert step <= bound + 1e-9, f"cycle {k}, joint {j + 1}: step {step:.4g} N·m over the bound {bound:.4g} N·m"
            worst = {"step": max(worst["step"], step), "bound": max(worst["bound"], bound)}
    unblended = max(abs(new_tau[s][j] - old_tau[s][j]) for j in (0, 1))
    assert unblended > 2 * worst["bound"], f"an unblended switch ({unblended:.4g} N·m) would pass too: the test is void"
    return {"switch_cycle": s, **worst, "unblended": unblended}


def test_set_controller_mid_run_switches_at_a_cycle_boundary_without_a_torque_jump(make_service):
    svc = make_service("scara", duration_s=LONG_S, ideal_sensors=True)
    old, new = svc.service.controller, load_controller("pd", svc.robot)
    svc.start_and_wait_running()
    svc.wait("cycle 150", lambda: svc.state and svc.state[-1]["cycle"] >= 150)
    reply = svc.cmd("set-controller", b'{"controller": "pd"}')
    assert reply["ok"] and reply["mode"] == "running", reply
    assert reply["gains"] == {"kp_n_per_m": 20000.0, "kd_ns_per_m": 200.0}
    figures = check_bumpless(svc, old, new, reply)
    event = svc.wait("the controller event", lambda: svc.events_of("controller"))[0]
    assert event["data"] == {"controller": "pd", "gains": {"kp_n_per_m": 20000.0, "kd_ns_per_m": 200.0}}
    svc.wait_status("controller pd", lambda s: s["controller"] == "pd")
    assert svc.config()["controller"] == "pd"
    stopped_at = stop_to_hold(svc)
    assert stopped_at > figures["switch_cycle"] + 50
    tracking, _ = check_state(svc, 1, trajectory_cycles=stopped_at)
    check_result(svc, 1, tracking)


def test_set_gains_mid_run_switches_without_a_torque_jump(make_service):
    svc = make_service("scara", duration_s=LONG_S, ideal_sensors=True)
    old = svc.service.controller
    new = with_gains(old, {"kp_per_s": 50})
    svc.start_and_wait_running()
    svc.wait("cycle 150", lambda: svc.state and svc.state[-1]["cycle"] >= 150)
    reply = svc.cmd("set-gains", b'{"kp_per_s": 50}')
    assert reply["ok"] and reply["mode"] == "running" and reply["gains"] == {"kp_per_s": 50.0, "kd_ns_per_m": 200.0}
    check_bumpless(svc, old, new, reply)
    assert svc.config()["gains"] == gains_of(new)
    check_refused(svc, "set-gains", b'{"kp_per_s": -50}', "gain kp_per_s must be positive, got -50")
    assert svc.config()["gains"] == gains_of(new)


# -- the CICESE arm (joint space) --------------------------------------------------------------


def test_the_cicese_arm_runs_in_joint_space_and_holds(make_service):
    svc = make_service("cicese", duration_s=1.0)
    status = svc.last_status()
    assert (status["rig"], status["controller"], status["space"], status["trajectory"]) == (
        "cicese",
        "sfc-ff",
        "joint",
        "kelly-joint",
    )
    check_refused(svc, "set-gains", b'{"kp_nm_per_rad": [1, 1]}', "controller sfc-ff has no tunable gains")
    check_refused(svc, "start", b'{"controller": "pd-mbt"}', "has gains for robot 'scara', not 'cicese'")
    check_refused(svc, "set-trajectory", b'{"trajectory": "bertol-wave"}', "sfc-ff works in joint space")
    reply = svc.start_and_wait_running()
    assert reply["message"] == "run 1 started: sfc-ff on kelly-joint"
    svc.wait_status("holding", lambda s: mode_of(s) == ("idle", True))
    svc.wait("hold samples", lambda: len(svc.samples(1, state.PHASE_HOLD)) >= 80)  # 400 Hz
    tracking, holding = check_state(svc, 1, trajectory_cycles=400)
    assert holding[0]["q_d_rad"] == tracking[-1]["q_d_rad"]
    result = check_result(svc, 1, tracking)
    assert result["stop_reason"] is None and result["duration_s"] == 1.0 and result["period_s"] == 0.0025
    assert drive_states(svc.last_status()) == ["enabled", "enabled"]
    # switch to pd-ff while holding (blended), then retune it
    reply = svc.cmd("set-controller", b'{"controller": "pd-ff"}')
    assert reply["ok"] and reply["message"].startswith("switched to pd-ff at t = ")
    reply = svc.cmd("set-gains", b'{"kp_nm_per_rad": [100, 50]}')
    assert reply["ok"] and reply["gains"]["kp_nm_per_rad"] == [100.0, 50.0]
    check_refused(svc, "set-gains", b'{"kp_nm_per_rad": 100}', "takes two numbers (one per joint)")
    # estop from holding: drives disabled (the arm falls under gravity, as the rig warns)
    reply = svc.cmd("estop")
    assert (reply["ok"], reply["mode"]) == (True, "estop")
    svc.wait_drives("disabled")
    check_state(svc, 1, trajectory_cycles=400)
