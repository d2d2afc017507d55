"""``[drive] sync_source = "kernel"``: SYNC from the interface's periodic sender, read() waiting
for it instead of sending one.

This host has no kernel CAN, so the broadcast manager is a stand-in here: a virtual bus whose
``send_periodic`` runs python-can's thread-based task on a second bus of the channel (the
kernel's BCM socket is another socket than the controller's raw one, so the SYNCs come back to
it like any node's frames). The real thing over vcan0 is ``tests/test_vcan_protocols.py``.
"""

from __future__ import annotations

import threading
import time
from dataclasses import replace
from typing import Any

import can
import pytest
from can.broadcastmanager import ThreadBasedCyclicSendTask
from can.interfaces.virtual import VirtualBus
from cia402_helpers import ServedDrives, cia402_rig, new_channel

from drivers.cia402.bus import Cia402Bus, kernel_sync
from drivers.interface import DriveError
from drivers.rig import Rig, load_rig
from hil_common.config import ConfigError

PERIOD_S = 0.02


class StandInBcmTask:
    """A stand-in for a broadcast-manager task as python-can sets it up: started by start() (or
    at once with ``autostart``), its first frame one period later (no ``TX_ANNOUNCE``), then one
    every period, from a thread."""

    def __init__(self, bus: can.BusABC, msgs: Any, period: float, autostart: bool) -> None:
        self.bus, self.period = bus, period
        self.messages = list(msgs) if isinstance(msgs, (list, tuple)) else [msgs]
        self.starts = 0
        self.stopped = True
        self._task: ThreadBasedCyclicSendTask | None = None
        self._timer: threading.Timer | None = None
        if autostart:
            self.start()

    def start(self) -> None:
        self._task = ThreadBasedCyclicSendTask(self.bus, threading.Lock(), self.messages, self.period, autostart=False)
        self._timer = threading.Timer(self.period, self._task.start)
        self._timer.start()
        self.starts += 1
        self.stopped = False

    def stop(self) -> None:
        if self._timer is not None and self._task is not None:
            self._timer.cancel()
            self._task.stop()
        self.stopped = True


class StandInBroadcastManagerBus(VirtualBus):
    """A stand-in for socketcan's broadcast manager: periodic frames from another bus of the
    channel, so this bus receives them back; every task it started is kept."""

    def __init__(self, channel: str, **kwargs: Any) -> None:
        super().__init__(channel=channel, **kwargs)
        self.sender = VirtualBus(channel=channel)
        self.tasks: list[StandInBcmTask] = []

    def _send_periodic_internal(
        self,
        msgs: Any,
        period: float,
        duration: float | None = None,
        autostart: bool = True,
        modifier_callback: Any = None,
    ) -> Any:
        task = StandInBcmTask(self.sender, msgs, period, autostart)
        self.tasks.append(task)
        return task

    def shutdown(self) -> None:
        for task in self.tasks:
            task.stop()
        self.sender.shutdown()
        super().shutdown()


def kernel_rig(**settings: Any) -> Rig:
    """scara-cia402 in realtime at 50 Hz with SYNC from the kernel (heartbeats and watchdog
    slowed to match)."""
    rig = cia402_rig()
    drive = replace(
        rig.drive, settings=replace(rig.drive.settings, sync_source="kernel", controller_heartbeat_s=0.05, **settings)
    )
    return replace(
        rig,
        timing="realtime",
        period_s=PERIOD_S,
        watchdog_s=0.5,
        drive=drive,
        loop=replace(rig.loop, encoder_deadline_s=PERIOD_S),
    )


def test_the_setting_is_read_and_checked(tmp_path):
    assert load_rig("scara-cia402").drive.settings.sync_source == "loop"
    text = (
        (load_rig("scara-cia402").path)
        .read_text()
        .replace("sync_cob_id = 0x80", 'sync_cob_id = 0x80\nsync_source = "bcm"')
    )
    (tmp_path / "bad.toml").write_text(text)
    with pytest.raises(ConfigError, match=r"bad.toml: drive.sync_source: must be one of loop, kernel; got 'bcm'"):
        load_rig(str(tmp_path / "bad.toml"))


def test_only_realtime_takes_the_kernels_sync_and_its_filter_lets_sync_through():
    rig = kernel_rig()
    assert kernel_sync(rig) and not kernel_sync(replace(rig, timing="lockstep"))
    assert not kernel_sync(load_rig("scara-cia402")) and not kernel_sync(load_rig("scara"))
    ids = {f["can_id"] for f in Cia402Bus.receive_filters(rig) or []}
    assert 0x080 in ids and 0x080 not in {f["can_id"] for f in Cia402Bus.receive_filters(cia402_rig()) or []}


def test_a_bus_without_a_periodic_sender_of_its_own_is_refused():
    bus = can.Bus(interface="virtual", channel=new_channel())
    try:
        with pytest.raises(
            DriveError,
            match=r'drive.sync_source = "kernel" needs an interface that sends periodic '
            r"frames itself \(socketcan's broadcast manager\); VirtualBus would",
        ):
            Cia402Bus(bus, kernel_rig())
    finally:
        bus.shutdown()


@pytest.mark.parametrize("overflow", [0, 4])
def test_reads_follow_the_periodic_sync_which_zero_stops(overflow):
    rig = kernel_rig(sync_counter_overflow=overflow)
    channel = new_channel()
    tap = can.Bus(interface="virtual", channel=channel)
    bus = StandInBroadcastManagerBus(channel)
    try:
        with ServedDrives(rig, channel, lockstep=False, q_rad=(0.3, -1.2), dq_rad_s=(0.5, 0.0)):
            drives = Cia402Bus(bus, rig)
            drives.configure(5.0)
            drives.enable(5.0)
            (task,) = bus.tasks  # set up by enable, started with the first cycle
            assert task.stopped and task.starts == 0
            readings, samples = [], []
            start = time.monotonic()
            for k in range(10):
                time.sleep(max(0.0, start + k * PERIOD_S - time.monotonic()))
                reading = drives.read(time.monotonic() + PERIOD_S)
                readings.append(list(reading.fresh))
                samples.append(reading.sampled_ns)
                drives.write([0.0, 0.0])
            assert task.starts == 1 and task.period == PERIOD_S and {m.arbitration_id for m in task.messages} == {0x080}
            # the first cycle's SYNC is read()'s (counter 4), the kernel's 1, 2, ... follow it
            assert [bytes(m.data) for m in task.messages] == (
                [b""] if not overflow else [b"\x01", b"\x02", b"\x03", b"\x04"]
            )
            drives.zero()  # stops the task, then its own SYNC
            assert task.stopped
            stopped = time.time()  # the frames carry wall-clock stamps
            drives.disable(2.0)
            time.sleep(3 * PERIOD_S)
            frames = []
            while (msg := tap.recv(0.0)) is not None:
                frames.append(msg)
        assert readings.count([True, True]) >= 8, readings  # a slow thread may miss one
        spans = [(b - a) / 1e9 for a, b in zip(samples, samples[1:]) if b != a]
        assert all(0.5 * PERIOD_S < s < 2.5 * PERIOD_S for s in spans), spans  # the SYNCs' instants
        syncs = [m.timestamp for m in frames if m.arbitration_id == 0x080]
        if overflow:  # counters in sequence, zero()'s continuing the kernel's
            counters = [m.data[0] for m in frames if m.arbitration_id == 0x080]
            assert all(b == a % overflow + 1 for a, b in zip(counters, counters[1:])), counters
        assert 10 <= len(syncs) <= 13  # the first cycle's from read(), then one per period, and zero()'s own
        assert not [t for t in syncs if t > stopped + 0.002]  # none after the stop
        assert drives.health.rejected["unknown-id"] == 0  # the SYNCs came back as ours
        assert [s.state for s in drives.drive_status()] == ["switch on disabled"] * 2
    finally:
        bus.shutdown()
        tap.shutdown()
