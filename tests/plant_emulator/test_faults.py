"""Scheduled fault injection in the plant emulator (``plant_emulator.faults``).

The real :class:`Emulator` serves python-can's virtual bus (a fresh channel per emulator); the test
is the controller node, sending SYNC, CURRENT_CMD and DRIVE_CONTROL frames built with the
controller's codecs. Lockstep: plant time is ``k · period`` at the SYNC with counter k (the
first SYNC is plant time 0), and the fake monotonic clock moves one period per cycle, so every
instant below is exact. A fault-free twin emulator fed the same frames gives the counts an
honest sensor would report.
"""

from __future__ import annotations

import itertools
from dataclasses import replace
from typing import Any, Iterator

import can
import pytest
from helpers import T0_S, ControllerEnd

from drivers.hil_drive_device import EmulatedDrive
from drivers.protocol import (
    ENCODER_MODULUS,
    ControlCommand,
    DriveState,
    EncoderFrame,
    EncoderStatus,
    FaultCode,
    FunctionCode,
    NodeCodec,
    StatusFrame,
    count_step,
    encode_sync,
)
from drivers.rig import Rig, load_rig
from hil.cli.emulate import build_parser, fault_schedule, format_summary, main
from hil_common.fault_spec import FaultSpec, FaultSpecError, parse_fault
from hil_common.robots import Robot, load_robot
from plant_emulator.emulator import Emulator
from plant_emulator.faults import KINDS, EmulatorFaults, InjectedFault

_CHANNELS = itertools.count()
Q0 = (0.5, -1.0)
MOVING = (1.0, -0.5)  # [rad/s]: the SCARA moves in the horizontal plane, so it keeps moving
PERIOD_S = 0.001  # the SCARA rig's
WATCHDOG_S = 0.020


class FaultedEmulator(ControllerEnd):
    """One emulator (optionally with faults) and the controller's end of its virtual bus; every
    frame received is kept in :attr:`received`."""

    def __init__(
        self,
        rig: Rig,
        robot: Robot,
        faults: Any = None,
        dq0: tuple[float, float] = MOVING,
        timing: str = "lockstep",
        **kwargs: Any,
    ) -> None:
        # no_keyword: build the emulator as every caller before faults did, without the keyword
        options = {} if faults is None and "no_keyword" in kwargs else {"faults": faults}
        super().__init__(rig, robot, Q0, dq0, timing, **options)
        self.received: list[can.Message] = []
        self.emulator.poll(0.0)  # the first STATUS frames

    def sync(self, counter: int) -> list[can.Message]:
        """One cycle's SYNC (after a period of the fake clock); the frames it brought back."""
        self.clock.advance(PERIOD_S)
        self.send(FunctionCode.SYNC, encode_sync(counter))
        return self.frames()

    def frames(self) -> list[can.Message]:
        out = super().frames()
        self.received += out
        return out

    def encoder(self, frames: list[can.Message], index: int) -> EncoderFrame | None:
        codec = self.codecs[index]
        found = [codec.decode_encoder(m.data) for m in frames if m.arbitration_id == codec.encoder_id]
        assert len(found) <= 1
        return found[0] if found else None

    def statuses(self, frames: list[can.Message], index: int) -> list[StatusFrame]:
        codec = self.codecs[index]
        return [codec.decode_status(m.data) for m in frames if m.arbitration_id == codec.status_id]

    def injected(self) -> list[dict[str, Any]]:
        return list(self.emulator.summary()["injected_faults"])


@pytest.fixture(scope="module")
def scara() -> tuple[Rig, Robot]:
    rig = load_rig("scara")
    assert (rig.period_s, rig.watchdog_s, rig.timing) == (PERIOD_S, WATCHDOG_S, "lockstep")
    return rig, load_robot(rig.robot)


@pytest.fixture
def emulator_end(scara: tuple[Rig, Robot]) -> Iterator[Any]:
    made: list[FaultedEmulator] = []

    def make(*faults: str, rig: Rig | None = None, **kwargs: Any) -> FaultedEmulator:
        specs = [parse_fault(text) for text in faults] if faults else kwargs.pop("faults", None)
        b = FaultedEmulator(rig or scara[0], scara[1], specs, **kwargs)
        made.append(b)
        return b

    yield make
    for b in made:
        b.close()


def _count(b: FaultedEmulator, frames: list[can.Message], index: int) -> int:
    encoder = b.encoder(frames, index)
    assert encoder is not None
    return encoder.count


# -- no faults: nothing changes --------------------------------------------------------------


def test_an_emulator_without_faults_answers_byte_identically(emulator_end, scara):
    # Noise, latency and VELOCITY frames on, so the random stream and every frame kind count.
    rig = replace(
        scara[0],
        velocity_source="drive",
        emulator=replace(scara[0].emulator, encoder_noise_counts=3.0, encoder_latency_cycles=2),
    )
    runs = [
        emulator_end(rig=rig, no_keyword=True),  # as every existing caller builds it
        emulator_end(rig=rig, faults=None),
        emulator_end(rig=rig, faults=[]),
        emulator_end(rig=rig, faults=EmulatorFaults()),
        emulator_end("drive-silent:joint=1,at_s=1000", rig=rig),  # scheduled, never reached
    ]
    for b in runs:
        b.control(ControlCommand.ENABLE)
        for k in range(300):
            b.sync(k % 256)
            b.command((0.5 * (k % 7) - 1.0, 0.25))
        b.frames()
    reference = [(m.arbitration_id, bytes(m.data)) for m in runs[0].received]
    assert len(reference) > 900  # STATUS, ENCODER and VELOCITY of both drives
    for b in runs[1:]:
        assert [(m.arbitration_id, bytes(m.data)) for m in b.received] == reference
        assert b.emulator.q_rad == runs[0].emulator.q_rad
    assert runs[0].emulator.summary()["injected_faults"] == []
    assert runs[-1].injected()[0]["fired_plant_time_s"] is None


# -- encoder-freeze --------------------------------------------------------------------------


def test_encoder_freeze_keeps_the_count_in_valid_frames_then_follows_again(emulator_end):
    faulty = emulator_end("encoder-freeze:joint=1,at_s=0.010,duration_s=0.010")
    twin = emulator_end()
    stuck = -1
    for k in range(30):
        frames, honest = faulty.sync(k), twin.sync(k)
        encoder = faulty.encoder(frames, 0)  # decoded: good length, CRC and reserved bits
        assert encoder is not None and encoder.sync_counter == k  # answers this very SYNC
        assert encoder.status == EncoderStatus.COMMAND_STALE == twin.encoder(honest, 0).status
        if k == 10:  # plant time 0.010 s: the reading it sticks at is that instant's
            stuck = encoder.count
        if 10 <= k < 20:
            assert encoder.count == stuck, k
        else:
            assert encoder.count == _count(twin, honest, 0), k
        assert _count(faulty, frames, 1) == _count(twin, honest, 1)  # the other joint is untouched
    assert stuck != _count(twin, twin.sync(30), 0)  # the arm did move meanwhile
    (record,) = faulty.injected()
    assert record["kind"] == "encoder-freeze" and (record["joint"], record["joint_name"], record["node"]) == (
        1,
        "joint1",
        1,
    )
    assert record["fired_plant_time_s"] == pytest.approx(0.010) and record["ended_plant_time_s"] == pytest.approx(0.020)
    assert record["fired_monotonic_s"] == pytest.approx(T0_S + 0.011)  # the 11th SYNC's
    assert faulty.emulator.summary()["faults"] == []  # a sensor fault is no drive fault


def test_encoder_freeze_at_0_sticks_at_the_first_reading(emulator_end):
    b = emulator_end("encoder-freeze:joint=2")
    counts = {_count(b, b.sync(k), 1) for k in range(20)}
    assert len(counts) == 1 and len({_count(b, b.sync(k), 0) for k in range(20, 25)}) == 5
    assert b.injected()[0]["fired_plant_time_s"] == 0.0 and b.injected()[0]["ended_plant_time_s"] is None


# -- encoder-jump ----------------------------------------------------------------------------


@pytest.mark.parametrize("counts", [1234, -1234, 1])
def test_encoder_jump_offsets_by_exactly_counts_for_its_duration(emulator_end, counts):
    faulty = emulator_end(f"encoder-jump:joint=2,at_s=0.005,counts={counts},duration_s=0.010")
    twin = emulator_end()
    for k in range(25):
        frames, honest = faulty.sync(k), twin.sync(k)
        got, expected = _count(faulty, frames, 1), _count(twin, honest, 1)
        assert count_step(expected, got) == (counts if 5 <= k < 15 else 0), k
        assert _count(faulty, frames, 0) == _count(twin, honest, 0)
    (record,) = faulty.injected()
    assert record["counts"] == counts and record["ended_plant_time_s"] == pytest.approx(0.015)


@pytest.mark.parametrize("counts", [250, -250])
def test_encoder_jump_wraps_modulo_2_24(emulator_end, scara, counts):
    # Joint 1 homed so that it reads 100 counts below the wrap (a jump up crosses it), or 100
    # counts above 0 (a jump down crosses it); at rest in the horizontal plane it stays there.
    target = ENCODER_MODULUS - 100 if counts > 0 else 100
    j1, j2 = scara[0].joints
    home = (target - int(j1.counts_from_home(Q0[0]) // 1)) % ENCODER_MODULUS
    rig = replace(scara[0], joints=(replace(j1, home_count=home), j2))
    faulty = emulator_end(f"encoder-jump:joint=1,counts={counts}", rig=rig, dq0=(0.0, 0.0))
    twin = emulator_end(rig=rig, dq0=(0.0, 0.0))
    got, expected = _count(faulty, faulty.sync(0), 0), _count(twin, twin.sync(0), 0)
    assert expected == target
    assert got == (expected + counts) % ENCODER_MODULUS and count_step(expected, got) == counts
    assert (got < expected) == (counts > 0)  # it did cross the wrap


# -- drive-fault -----------------------------------------------------------------------------


def test_drive_fault_trips_at_its_plant_time_and_clear_fault_then_enable_recovers(emulator_end):
    b = emulator_end("drive-fault:joint=2,at_s=0.005")
    b.frames()
    b.control(ControlCommand.ENABLE)
    assert [s.state for s in b.statuses(b.frames(), 1)] == [DriveState.ENABLED]
    for k in range(5):
        assert b.statuses(b.sync(k), 1) == []
        b.command((1.0, 1.0))
    assert b.emulator.drives[1].current_a == 1.0
    frames = b.sync(5)  # plant time 0.005 s
    (status,) = b.statuses(frames, 1)
    assert (status.state, status.fault, status.current_a) == (DriveState.FAULT, FaultCode.INTERNAL, 0.0)
    assert frames[0].arbitration_id == b.codecs[1].status_id  # STATUS at once, before the ENCODERs
    assert b.encoder(frames, 1).status & EncoderStatus.FAULT
    assert b.emulator.drives[1].torque_nm == 0.0 and b.emulator.drives[0].state is DriveState.ENABLED
    assert b.emulator.summary()["faults"] == [
        {
            "joint": "joint2",
            "node": 2,
            "fault": "internal",
            "watchdog": False,
            "plant_time_s": pytest.approx(0.005),
            "monotonic_s": pytest.approx(T0_S + 0.006),
        }
    ]
    b.command((1.0, 1.0))
    assert b.emulator.drives[1].current_a == 0.0  # a faulted drive applies nothing
    b.control(ControlCommand.ENABLE, 1)  # refused while in fault
    assert [(s.state, s.fault) for s in b.statuses(b.frames(), 1)] == [(DriveState.FAULT, FaultCode.INTERNAL)]
    b.control(ControlCommand.CLEAR_FAULT, 1)
    b.control(ControlCommand.ENABLE, 1)
    assert [(s.state, s.fault) for s in b.statuses(b.frames(), 1)] == [
        (DriveState.DISABLED, FaultCode.NONE),
        (DriveState.ENABLED, FaultCode.NONE),
    ]
    b.command((1.0, 2.0))
    assert b.emulator.drives[1].current_a == 2.0
    for k in range(6, 10):  # a one-shot: it does not come back
        assert b.statuses(b.sync(k), 1) == []
    (record,) = b.injected()
    assert record["fired_plant_time_s"] == pytest.approx(0.005) and record["ended_plant_time_s"] is None


def test_drive_fault_at_0_is_in_the_first_status(emulator_end):
    b = emulator_end("drive-fault:joint=1")
    # The trip's STATUS, then the first periodic one in the same housekeeping: both say so.
    statuses = b.statuses(b.frames(), 0)
    assert statuses and {(s.state, s.fault) for s in statuses} == {(DriveState.FAULT, FaultCode.INTERNAL)}
    assert b.emulator.summary()["faults"][0]["plant_time_s"] == 0.0


def test_drive_fault_in_realtime_trips_at_its_own_instant(emulator_end):
    b = emulator_end("drive-fault:joint=1,at_s=0.05", timing="realtime")
    b.frames()
    b.clock.advance(0.2)
    b.emulator.poll(0.0)
    assert [(s.state, s.fault) for s in b.statuses(b.frames(), 0)][0] == (DriveState.FAULT, FaultCode.INTERNAL)
    (record,) = b.injected()
    assert record["fired_plant_time_s"] == pytest.approx(0.05) and record["fired_monotonic_s"] == pytest.approx(
        T0_S + 0.05
    )
    assert b.emulator.plant_time_s == pytest.approx(0.2)


def test_a_protection_trip_keeps_the_first_fault_code(scara):
    drive = EmulatedDrive(scara[0].joints[0], 0xBEEF, WATCHDOG_S)
    codec = NodeCodec(drive.joint.node_id)
    assert drive.trip(FaultCode.INTERNAL) and (drive.state, drive.fault) == (DriveState.FAULT, FaultCode.INTERNAL)
    drive.on_drive_control(codec.encode_drive_control(ControlCommand.CLEAR_FAULT), 0.0)
    drive.on_drive_control(codec.encode_drive_control(ControlCommand.QUICK_STOP), 0.0)
    assert not drive.trip(FaultCode.INTERNAL) and drive.fault is FaultCode.QUICK_STOP


# -- drive-silent ----------------------------------------------------------------------------


def test_drive_silent_sends_nothing_ignores_commands_and_trips_its_own_watchdog(emulator_end):
    b = emulator_end("drive-silent:joint=1,at_s=0.010,duration_s=0.050")
    b.frames()
    b.control(ControlCommand.ENABLE)
    b.frames()
    node1 = {b.codecs[0].encoder_id, b.codecs[0].status_id, b.codecs[0].velocity_id}
    for k in range(10):
        frames = b.sync(k)
        assert b.encoder(frames, 0) is not None
        b.command((1.0, 1.0))
    for k in range(10, 60):  # plant time 0.010 .. 0.059 s: silent
        frames = b.sync(k)
        assert not [m for m in frames if m.arbitration_id in node1], k
        assert b.encoder(frames, 1) is not None  # the other drive keeps working
        b.command((1.0, 1.0))
        if k == 40:  # a periodic STATUS is due: only the live drive sends it
            b.clock.advance(0.1)
            b.emulator.poll(0.0)
            frames = b.frames()
            assert b.statuses(frames, 0) == [] and len(b.statuses(frames, 1)) == 1
    drive1, drive2 = b.emulator.drives
    assert (drive1.state, drive1.fault, drive1.current_a, drive1.torque_nm) == (
        DriveState.FAULT,
        FaultCode.WATCHDOG,
        0.0,
        0.0,
    )
    assert drive1.rejected_total == 0  # lost, not rejected: the drive never saw them
    assert (drive2.state, drive2.current_a) == (DriveState.ENABLED, 1.0)
    (trip,) = b.emulator.summary()["faults"]
    assert trip["joint"] == "joint1" and trip["fault"] == "watchdog"
    # Last fed by the command after SYNC 9 (plant 0.009 s): trips within watchdog_s + a period of at_s.
    assert 0.010 < trip["plant_time_s"] <= 0.010 + WATCHDOG_S + PERIOD_S + 1e-12
    assert trip["plant_time_s"] == pytest.approx(0.009 + WATCHDOG_S)
    frames = b.sync(60)  # silence over: STATUS at once, then it answers the SYNC again
    (status,) = b.statuses(frames, 0)
    assert (status.state, status.fault, status.current_a) == (DriveState.FAULT, FaultCode.WATCHDOG, 0.0)
    assert frames[0].arbitration_id == b.codecs[0].status_id
    encoder = b.encoder(frames, 0)
    assert encoder is not None and encoder.sync_counter == 60 and encoder.status & EncoderStatus.FAULT
    (record,) = b.injected()
    assert record["fired_plant_time_s"] == pytest.approx(0.010) and record["ended_plant_time_s"] == pytest.approx(0.060)
    assert record["lost_frames"] == 50  # the CURRENT_CMDs after SYNCs 10..59
    b.control(ControlCommand.CLEAR_FAULT, 0)
    b.control(ControlCommand.ENABLE, 0)
    assert b.emulator.drives[0].state is DriveState.ENABLED


def test_a_silent_drive_at_0_never_sends_its_first_status(emulator_end):
    b = emulator_end("drive-silent:joint=2")
    assert b.statuses(b.frames(), 1) == [] and len(b.statuses(b.received, 0)) == 1
    frames = b.sync(0)
    assert b.encoder(frames, 1) is None and b.encoder(frames, 0) is not None
    b.control(ControlCommand.ENABLE, 1)
    assert b.emulator.drives[1].state is DriveState.DISABLED  # it never heard the enable
    assert b.injected()[0]["lost_frames"] == 1  # so far, while still silent


# -- the schedule and its validation ---------------------------------------------------------


def test_every_kind_is_validated_with_its_keys():
    faults = EmulatorFaults(
        [
            parse_fault("encoder-freeze:joint=1,at_s=1.5,duration_s=0.25"),
            parse_fault("encoder-jump:joint=2,counts=-0x10"),
            parse_fault("drive-fault:joint=2,at_s=3"),
            parse_fault("drive-silent:joint=1,at_s=2,duration_s=1"),
        ]
    )
    assert set(KINDS) == {f.kind for f in faults}
    assert list(faults) == [
        InjectedFault("encoder-freeze", 1, 1.5, 0.25, 0, "--fault 'encoder-freeze:joint=1,at_s=1.5,duration_s=0.25'"),
        InjectedFault("encoder-jump", 2, 0.0, None, -16, "--fault 'encoder-jump:joint=2,counts=-0x10'"),
        InjectedFault("drive-fault", 2, 3.0, None, 0, "--fault 'drive-fault:joint=2,at_s=3'"),
        InjectedFault("drive-silent", 1, 2.0, 1.0, 0, "--fault 'drive-silent:joint=1,at_s=2,duration_s=1'"),
    ]
    assert [(e.time_s, e.starts, e.fault) for e in faults.events] == [
        (0.0, True, 1),
        (1.5, True, 0),
        (1.75, False, 0),
        (2.0, True, 3),
        (3.0, False, 3),
        (3.0, True, 2),
    ]


def test_at_the_same_instant_an_end_comes_before_a_start():
    faults = EmulatorFaults(
        [parse_fault("encoder-freeze:joint=1,at_s=1,duration_s=1"), parse_fault("encoder-freeze:joint=1,at_s=2")][::-1]
    )
    assert [(e.time_s, e.starts) for e in faults.events] == [(1.0, True), (2.0, False), (2.0, True)]


@pytest.mark.parametrize(
    "text, key, words",
    [
        ("bogus:joint=1", "", "unknown fault kind 'bogus'"),
        ("encoder-freeze:joint=1,speed=3", "speed", "unknown key"),
        ("encoder-freeze:joint=3", "joint", "at most 2"),
        ("encoder-freeze:joint=0", "joint", "at least 1"),
        ("encoder-freeze", "joint", "required"),
        ("encoder-freeze:joint=1.0", "joint", "integer"),
        ("drive-silent:joint=1,duration_s=-1", "duration_s", "at least 0"),
        ("drive-silent:joint=1,duration_s=0", "duration_s", "positive"),
        ("encoder-freeze:joint=1,at_s=-0.5", "at_s", "at least 0"),
        ("encoder-jump:joint=1", "counts", "required"),
        ("encoder-jump:joint=1,counts=1.5", "counts", "integer"),
        ("drive-fault:joint=1,duration_s=1", "duration_s", "unknown key"),
        ("encoder-jump:joint=2,counts=5,at_s=fast", "at_s", "number"),
    ],
)
def test_a_bad_spec_raises_naming_the_fault_and_the_key(text, key, words):
    with pytest.raises(FaultSpecError) as raised:
        EmulatorFaults([parse_fault(text)])
    message = str(raised.value)
    assert message.startswith(f"--fault {text!r}: ") and words in message
    if key:
        assert f": {key}: " in message


def test_a_bad_table_names_the_file_and_the_fault(tmp_path):
    from hil_common.fault_spec import load_fault_file

    path = tmp_path / "x.toml"
    path.write_text(
        '[[fault]]\nkind = "encoder-freeze"\njoint = 1\n\n[[fault]]\nkind = "drive-silent"\njoint = 2\nduraton_s = 1\n'
    )
    with pytest.raises(FaultSpecError, match=r"x\.toml: fault\[1\]: duraton_s: unknown key"):
        EmulatorFaults(load_fault_file(path))


def test_the_emulator_validates_specs_against_the_rig(scara):
    bus = can.Bus(interface="virtual", channel=f"test-faults-{next(_CHANNELS)}")
    try:
        with pytest.raises(FaultSpecError, match="joint"):
            Emulator(scara[0], scara[1], bus, Q0, (0.0, 0.0), faults=[parse_fault("drive-fault:joint=3")])
        with pytest.raises(ValueError, match="3 joints"):
            Emulator(
                scara[0],
                scara[1],
                bus,
                Q0,
                (0.0, 0.0),
                faults=EmulatorFaults([FaultSpec("drive-fault", {"joint": 3}, "test")], joints=3),
            )
    finally:
        bus.shutdown()


def test_the_example_scenario_file_loads():
    from hil_common import CONFIG_DIR
    from hil_common.fault_spec import load_fault_file

    faults = EmulatorFaults(load_fault_file(CONFIG_DIR / "faults" / "encoder-freeze.toml"))
    assert [f.kind for f in faults] == ["encoder-freeze", "encoder-freeze"]


# -- hil emulate and the co-hosted emulator --------------------------------------------------


def _one_line_error(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "Traceback" not in err and err.startswith("hil emulate: error:")
    return err


@pytest.mark.parametrize(
    "extra, words",
    [
        (["--fault", "bogus"], "unknown fault kind 'bogus'"),
        (["--fault", "encoder-freeze:joint=1", "--fault", "drive-silent:joint=3"], "joint: must be at most 2"),
        (["--fault", "encoder-jump:joint=1,counts"], "'counts' is not key=value"),
        (["--faults", "/nonexistent/faults.toml"], "/nonexistent/faults.toml"),
    ],
)
def test_hil_emulate_refuses_a_bad_fault_with_one_line_exit_2(capsys, extra, words):
    channel = f"virtual:test-faults-cli-{next(_CHANNELS)}"
    assert main(["--rig", "scara", "--can", channel, "--no-zenoh", *extra]) == 2
    assert words in _one_line_error(capsys)


def test_hil_emulate_injects_the_faults_it_is_given(capsys, monkeypatch):
    import json

    monkeypatch.setattr(Emulator, "serve", lambda self, should_stop: None)  # the first poll only
    channel = f"virtual:test-faults-cli-{next(_CHANNELS)}"
    assert (
        main(
            [
                "--rig",
                "scara",
                "--can",
                channel,
                "--no-zenoh",
                "--json",
                "--fault",
                "drive-fault:joint=1",
                "--fault",
                "drive-silent:joint=2,at_s=1",
            ]
        )
        == 0
    )
    captured = capsys.readouterr()
    assert "2 injected faults" in captured.err.splitlines()[0]
    summary = json.loads(captured.out)
    assert [(f["kind"], f["joint"], f["fired_plant_time_s"]) for f in summary["injected_faults"]] == [
        ("drive-fault", 1, 0.0),
        ("drive-silent", 2, None),
    ]
    assert [(d["state"], d["fault"]) for d in summary["drives"]] == [("fault", "internal"), ("disabled", "none")]


def test_hil_emulate_schedules_file_faults_then_command_line_faults():
    args = build_parser().parse_args(
        ["--rig", "scara", "--faults", "configs/faults/encoder-freeze.toml", "--fault", "drive-fault:joint=2,at_s=4"]
    )
    faults = fault_schedule(args, 2)
    assert [(f.kind, f.joint, f.at_s) for f in faults] == [
        ("encoder-freeze", 1, 2.0),
        ("encoder-freeze", 2, 3.0),
        ("drive-fault", 2, 4.0),
    ]


def test_the_summary_table_lists_injected_faults(emulator_end):
    b = emulator_end("drive-silent:joint=1,at_s=0,duration_s=0.002", "encoder-jump:joint=2,counts=-7,at_s=5")
    for k in range(4):
        b.sync(k)
    text = format_summary(b.emulator.summary())
    assert (
        "injected: drive-silent on joint1 (node 1) at_s 0: fired at plant time 0.0000 s, ended at 0.0020 s, 0 frames lost"
        in text
    )
    assert "injected: encoder-jump -7 counts on joint2 (node 2) at_s 5: not reached" in text


def test_the_cohosted_emulator_takes_faults(scara):
    from hil.loop.session import cohosted_bus
    from hil.trajectories import load_trajectory

    rig, robot = scara
    trajectory = load_trajectory(robot.trajectory)
    _, bus, emulator_bus = cohosted_bus(
        rig, robot, trajectory, robot.start, faults=[parse_fault("drive-fault:joint=2")]
    )
    try:
        codec = NodeCodec(rig.joints[1].node_id)
        statuses = []
        while (msg := bus.recv(0.0)) is not None:
            if msg.arbitration_id == codec.status_id:
                statuses.append(codec.decode_status(msg.data))
        assert statuses and {(s.state, s.fault) for s in statuses} == {(DriveState.FAULT, FaultCode.INTERNAL)}
        assert bus.emulator.summary()["injected_faults"][0]["kind"] == "drive-fault"
    finally:
        bus.shutdown()
        emulator_bus.shutdown()
    with pytest.raises(FaultSpecError, match="joint"):
        cohosted_bus(rig, robot, trajectory, robot.start, faults=[parse_fault("drive-fault:joint=9")])
