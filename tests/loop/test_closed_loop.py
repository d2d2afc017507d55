"""Controller and emulator in one process over python-can's virtual bus, every frame encoded,
sent, received and checked: determinism, agreement with ``hil simulate``, safe stops."""

import time
from dataclasses import replace

import can
import pytest

from drivers.client import CONTROLLER_FILTERS, DriveClient, DriveError, RigMismatchError
from drivers.protocol import ControlCommand, DriveState, FunctionCode
from hil.control.base import Controller
from hil.loop.controller_loop import ControllerLoop
from hil.loop.session import plan_run, resolve_rig, run_in_process, run_plan
from hil.loop.timing import TIMING_KEYS
from hil.run.metrics import RESULT_KEYS
from hil.run.record import summarise
from hil.run.start import start_state
from hil.sim.simulate import simulate
from plant_emulator.cohosted import CoHostedBus, LeanVirtualBus
from plant_emulator.emulator import Emulator

#: Keys that measure the machine rather than the run.
MACHINE_KEYS = {"wall_s", "compute_us_median", "rss_mb_start", "rss_mb_end", "emulator"} | {
    key for key in TIMING_KEYS if "_us_" in key or key.startswith("deadline")
}


def figures(result):
    return {key: value for key, value in result.items() if key not in MACHINE_KEYS}


@pytest.fixture(scope="module")
def scara_plan():
    return plan_run(resolve_rig("scara"), "pd-fm-lowcost", None, 1.0)


def test_lockstep_result_keys_and_completion(scara_plan):
    result, outcome, emulator = run_in_process(scara_plan)
    assert result["stop_reason"] is None
    assert list(result)[: len(RESULT_KEYS)] == list(RESULT_KEYS)
    assert set(TIMING_KEYS) <= set(result)
    assert result["cycles"] == 1000 and emulator["syncs"] == 1000
    assert result["encoder_misses"] == [0, 0]
    assert sum(result["rejected_frames"].values()) == 0
    # the drives were disabled at the end, with zero current
    assert [d["state"] for d in emulator["drives"]] == ["disabled", "disabled"]
    assert [d["current_a"] for d in emulator["drives"]] == [0.0, 0.0]


def test_lockstep_is_deterministic(scara_plan):
    first, _, _ = run_in_process(scara_plan)
    second, _, _ = run_in_process(scara_plan)
    assert figures(first) == figures(second)


@pytest.mark.parametrize(
    ("rig_name", "controller", "duration_s"),
    [
        ("scara", "pd", 1.0),
        ("scara", "pd-mbt", 1.0),
        ("scara", "pd-fm-lowcost", 1.0),
        ("cicese", "sfc-ff", 6.0),
        ("cicese", "pd-ff", 6.0),
    ],
)
def test_ideal_sensors_reproduce_the_simulation(rig_name, controller, duration_s):
    plan = plan_run(resolve_rig(rig_name), controller, None, duration_s, ideal_sensors=True)
    rig = plan.rig
    lockstep, _, _ = run_in_process(plan)
    q0, dq0 = start_state(plan.robot.arm, plan.trajectory, plan.start)
    series = simulate(
        plan.robot, plan.controller, plan.trajectory, q0, dq0, duration_s, rig.period_s, plan.robot.integrator_substeps
    )
    simulated = summarise(plan.robot, plan.controller, series, rig.period_s)
    keys = (
        ["max_error_m", "rms_error_m", "var_error_m2", "peak_torque_nm"]
        if rig_name == "scara"
        else ["rms_joint_error_deg", "rms_joint_error_ss_deg", "peak_torque_nm"]
    )
    assert lockstep["velocity_source"] == "drive" and lockstep["stop_reason"] is None
    for key in keys:
        assert lockstep[key] == pytest.approx(simulated[key], rel=0.01), key


def test_rig_encoders_change_the_figures_but_not_by_much(scara_plan):
    ideal, _, _ = run_in_process(plan_run(scara_plan.rig, "pd-fm-lowcost", None, 1.0, ideal_sensors=True))
    real, _, _ = run_in_process(scara_plan)
    assert real["peak_torque_nm"] != ideal["peak_torque_nm"]  # quantised, differentiated positions
    assert real["max_error_m"] == pytest.approx(ideal["max_error_m"], rel=0.05)


class DroppingBus(can.BusABC):
    """A test double between the controller and the bus: drops the ENCODER frames of one node
    after a given number of them (a drive that stops answering)."""

    def __init__(self, bus, node, after):
        self._bus, self._id, self._left = bus, FunctionCode.ENCODER + node, after
        super().__init__(channel=None)

    def send(self, msg, timeout=None):
        self._bus.send(msg, timeout)

    def _recv_internal(self, timeout):
        msg = self._bus.recv(timeout)
        if msg is not None and msg.arbitration_id == self._id:
            self._left -= 1
            if self._left < 0:
                return None, True
        return msg, True


def cohosted(plan, wrap=lambda bus: bus, emulator_rig=None):
    channel = f"test-{id(plan)}-{id(wrap)}"
    rig = replace(plan.rig, bus=replace(plan.rig.bus, interface="virtual", channel=channel))
    plan = replace(plan, rig=rig)
    q0, dq0 = start_state(plan.robot.arm, plan.trajectory, plan.start)
    emulator = Emulator(emulator_rig or rig, plan.robot, LeanVirtualBus(channel=channel), q0, dq0)
    bus = wrap(
        CoHostedBus(LeanVirtualBus(channel=channel), lambda: emulator.poll(0.0), can_filters=list(CONTROLLER_FILTERS))
    )
    return plan, emulator, bus


def test_missing_encoder_frames_stop_the_run_safely(scara_plan):
    plan = replace(
        scara_plan, rig=replace(scara_plan.rig, loop=replace(scara_plan.rig.loop, lockstep_deadline_s=0.002))
    )
    plan, emulator, bus = cohosted(plan, lambda bus: DroppingBus(bus, node=2, after=300))
    result, outcome = run_plan(plan, bus)
    assert "5 ENCODER frames in a row missing from drive node 2 (joint2)" in result["stop_reason"]
    assert result["cycles"] == 300 + 4  # four held cycles, the fifth miss stops
    assert outcome.encoder_misses == [0, 5]
    assert [d.state for d in emulator.drives] == [DriveState.DISABLED, DriveState.DISABLED]
    assert [d.current_a for d in emulator.drives] == [0.0, 0.0]


def test_no_emulator_gives_up_after_the_startup_timeout(scara_plan):
    rig = replace(scara_plan.rig, loop=replace(scara_plan.rig.loop, startup_timeout_s=0.2))
    bus = LeanVirtualBus(channel="nobody-here")
    try:
        with pytest.raises(DriveError, match=r"no STATUS from drive node 1 \(joint1\), node 2 \(joint2\) within 0.2 s"):
            ControllerLoop(rig, scara_plan.robot, scara_plan.controller, scara_plan.trajectory, bus, 1.0, False).run()
    finally:
        bus.shutdown()


def test_a_rig_that_disagrees_is_refused_before_enabling(scara_plan):
    other = replace(scara_plan.rig.joints[1], counts_per_motor_rev=2048)
    emulator_rig = replace(scara_plan.rig, joints=(scara_plan.rig.joints[0], other))
    plan, emulator, bus = cohosted(scara_plan, emulator_rig=emulator_rig)
    with pytest.raises(
        RigMismatchError, match=r"drive node 2 \(joint2\) reports configuration CRC 0x[0-9A-F]{4} but rig"
    ):
        run_plan(plan, bus)
    assert emulator.syncs == 0 and [d.state for d in emulator.drives] == [DriveState.DISABLED] * 2


def test_a_drive_in_fault_is_not_started(scara_plan):
    plan, emulator, bus = cohosted(scara_plan)
    client = DriveClient(bus, plan.rig)
    client.command_all(ControlCommand.QUICK_STOP)  # both drives into fault
    emulator.poll(0.0)
    with pytest.raises(DriveError, match=r"drive node 1 \(joint1\) is in fault \(quick_stop\)"):
        run_plan(plan, bus)
    assert emulator.syncs == 0


def test_a_non_finite_torque_never_reaches_the_bus(scara_plan):
    def broken(q, dq, ref, params, memory):
        return (float("nan"), 0.0), memory

    law = Controller("broken", broken, None, "operational", "scara", "returns NaN")
    plan, emulator, bus = cohosted(replace(scara_plan, controller=law))
    result, _ = run_plan(plan, bus)
    assert result["stop_reason"].startswith("control law returned torque (nan, 0.0) at t = 0.0000 s")
    assert result["cycles"] == 0
    assert list(result)[: len(RESULT_KEYS)] == list(RESULT_KEYS) and result["max_error_m"] is None
    assert [d.current_a for d in emulator.drives] == [0.0, 0.0]
    assert [d.state for d in emulator.drives] == [DriveState.DISABLED] * 2


def test_drives_that_report_velocity_send_a_velocity_frame_per_sync(scara_plan):
    rig = replace(scara_plan.rig, velocity_source="drive")
    plan, emulator, bus = cohosted(replace(scara_plan, rig=rig))
    result, outcome = run_plan(plan, bus)
    assert result["stop_reason"] is None and result["velocity_source"] == "drive"
    # the controller's q̇ is the plant's velocity at the SYNC (lockstep: no integration after
    # the last SYNC), to the frame's 1 µrad/s of motor velocity, i.e. 0.01 µrad/s at the joint
    assert tuple(outcome.run.dq_rad_s[-1]) == pytest.approx(emulator.dq_rad_s, abs=1e-8)
    assert outcome.run.dq_rad_s[-1][0] != 0.0


def test_drives_under_other_node_ids_are_named_at_start(scara_plan):
    joints = tuple(replace(j, node_id=j.node_id + 2) for j in scara_plan.rig.joints)
    emulator_rig = replace(scara_plan.rig, joints=joints)
    rig = replace(scara_plan.rig, loop=replace(scara_plan.rig.loop, startup_timeout_s=0.3))
    plan, emulator, bus = cohosted(replace(scara_plan, rig=rig), emulator_rig=replace(emulator_rig, loop=rig.loop))
    with pytest.raises(
        DriveError,
        match=r"no STATUS from drive node 1 \(joint1\), node 2 \(joint2\).*"
        r"frames seen from nodes \[3, 4\], which the rig does not have",
    ):
        run_plan(plan, bus)
    assert emulator.syncs == 0


def test_a_rig_with_another_period_is_refused(scara_plan):
    emulator_rig = replace(scara_plan.rig, period_s=0.002)
    plan, emulator, bus = cohosted(scara_plan, emulator_rig=emulator_rig)
    with pytest.raises(RigMismatchError, match=r"drive node 1 \(joint1\) reports configuration CRC"):
        run_plan(plan, bus)
    assert [d.state for d in emulator.drives] == [DriveState.DISABLED] * 2


def test_realtime_in_process_paces_cycles_by_the_clock():
    rig = resolve_rig("scara", realtime=True)
    # a shared host can stall a process for tens of ms; this test is about pacing, not the watchdog
    plan = plan_run(replace(rig, watchdog_s=0.5), "pd", None, 0.3)
    result, outcome, emulator = run_in_process(plan)
    assert result["timing"] == "realtime" and result["stop_reason"] is None
    assert result["cycles"] == 300 and emulator["timing"] == "realtime"
    assert result["wall_s"] >= 0.299  # absolute deadlines: 300 periods of 1 ms cannot finish sooner
    assert 0.299 <= emulator["plant_time_s"] < 1.0  # the plant followed the clock (plus start and stop)
    assert min(outcome.times.lateness_ns[:300]) >= 0  # never woken before the deadline


class SlowSyncBus(can.BusABC):
    """A test double for a thread that loses the processor right after a SYNC went out: the
    drives latch at the send, but the controller's clock reads the time ``stall_s`` later."""

    def __init__(self, bus, slow_syncs, stall_s):
        self._bus, self._slow, self._stall_s, self._syncs = bus, set(slow_syncs), stall_s, 0
        super().__init__(channel=None)

    def send(self, msg, timeout=None):
        self._bus.send(msg, timeout)
        if msg.arbitration_id == FunctionCode.SYNC:
            self._syncs += 1
            if self._syncs in self._slow:
                until = time.perf_counter() + self._stall_s
                while time.perf_counter() < until:
                    pass

    def _recv_internal(self, timeout):
        return self._bus.recv(timeout), True

    def shutdown(self):
        super().shutdown()
        self._bus.shutdown()


def test_realtime_velocity_is_held_over_a_sync_whose_send_was_slow():
    rig = resolve_rig("scara", realtime=True)
    plan = plan_run(replace(rig, watchdog_s=0.5), "pd", None, 1.0)
    slow = (601, 901)  # SYNC n opens cycle n - 1; the arm moves at about 0.5 rad/s there
    plan, emulator, bus = cohosted(plan, lambda bus: SlowSyncBus(bus, slow, stall_s=0.0004))
    try:
        result, outcome = run_plan(plan, bus)
    finally:
        bus.shutdown()
    assert result["stop_reason"] is None
    dq = outcome.run.dq_rad_s
    for k in (600, 900):
        assert tuple(dq[k]) == tuple(dq[k - 1])  # held, not differentiated over a span 0.4 ms off
        # the next sample spans two periods from the last good one: no spike (taken over the
        # SYNC times as read, the two were 0.34 and 0.78 rad/s where the arm moved at 0.48)
        assert abs(dq[k + 1] - dq[k - 1]).max() < 0.05 + 0.1 * abs(dq[k - 1]).max(), dq[k - 2 : k + 3]


def test_run_json_has_every_key_of_simulate_json_in_the_same_order(scara_plan):
    import json
    import subprocess
    import sys

    simulated = json.loads(
        subprocess.run(
            [sys.executable, "-m", "hil", "simulate", "--controller", "pd-fm-lowcost", "--duration", "0.1", "--json"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout
    )
    result, _, _ = run_in_process(plan_run(resolve_rig("scara"), "pd-fm-lowcost", None, 0.1))
    assert list(result)[: len(simulated)] == list(simulated)
    assert result["map_psi_max"] == pytest.approx(simulated["map_psi_max"])
