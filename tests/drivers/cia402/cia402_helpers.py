"""Shared pieces of the cia402 tests: a stand-in for the plant emulator's PlantPort, a thread
that serves emulated drives on a python-can virtual bus, and rigs."""

from __future__ import annotations

import itertools
import threading
import time
from dataclasses import replace
from typing import Any, Sequence

import can

from drivers.cia402.emulated import EmulatedCia402Drives
from drivers.interface import PlantPort
from drivers.rig import Rig, load_rig

_channels = itertools.count()


def new_channel() -> str:
    """A virtual-bus channel no other test uses."""
    return f"cia402-test-{next(_channels)}-{time.monotonic_ns()}"


class StandInPlant(PlantPort):
    """A stand-in for :class:`plant_emulator.emulator.PlantEmulator`'s PlantPort: an arm that
    moves at constant velocity, plant time advanced one period per sample in lockstep (after
    the first), the torques of each sample recorded."""

    def __init__(
        self,
        rig: Rig,
        q_rad: Sequence[float] = (0.3, -1.2),
        dq_rad_s: Sequence[float] = (0.0, 0.0),
        lockstep: bool = True,
    ) -> None:
        self.rig = rig
        self.q = list(q_rad)
        self.dq = list(dq_rad_s)
        self._lockstep = lockstep
        self._time_s = 0.0
        self._started = False
        self.drives: EmulatedCia402Drives | None = None
        #: The joint torques in force over each period, one tuple per sample after the first.
        self.torques: list[tuple[float, ...]] = []
        self.changes: list[tuple[int, str]] = []
        self.noise = [0.0] * len(rig.joints)

    @property
    def lockstep(self) -> bool:
        return self._lockstep

    @property
    def plant_time_s(self) -> float:
        return self._time_s

    def arrive(self, msg: can.Message, now_s: float) -> float:
        return now_s

    def sample(self, now_s: float) -> tuple[Sequence[float], Sequence[float], Sequence[float]]:
        if self._started:
            assert self.drives is not None
            self.torques.append(tuple(d.torque_nm for d in self.drives.drives))
            period = self.rig.period_s
            self._time_s += period
            self.q = [q + dq * period for q, dq in zip(self.q, self.dq)]
            for index, drive in enumerate(self.drives.drives):
                if drive.check_watchdog(now_s, self._time_s):
                    self.drives.announce(index, now_s)
        self._started = True
        return list(self.q), list(self.dq), list(self.noise)

    def state_changed(self, index: int, now_s: float) -> None:
        assert self.drives is not None
        self.changes.append((index, self.drives.drives[index].state.value))


def cia402_rig(name: str = "scara-cia402", **changes: Any) -> Rig:
    """A cia402 rig on python-can's virtual bus (``changes`` replace Rig fields)."""
    rig = load_rig(name)
    return replace(rig, **changes) if changes else rig


class ServedDrives:
    """Emulated drives served by a thread on their own virtual bus (the way a separate
    emulator process would be).

    Parameters
    ----------
    rig
        The rig the drives are built from.
    channel
        The virtual bus channel.
    lockstep
        The stand-in plant's timing.
    """

    def __init__(
        self,
        rig: Rig,
        channel: str,
        lockstep: bool = True,
        wall_watchdog_s: float | None = None,
        q_rad: Sequence[float] = (0.3, -1.2),
        dq_rad_s: Sequence[float] = (0.0, 0.0),
    ) -> None:
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.plant = StandInPlant(rig, q_rad, dq_rad_s, lockstep)
        self.drives = EmulatedCia402Drives(rig, self.plant, self.bus.send, wall_watchdog_s)
        self.plant.drives = self.drives
        self.lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)

    def _serve(self) -> None:
        while not self._stop.is_set():
            msg = self.bus.recv(0.002)
            with self.lock:
                if msg is not None:
                    self.drives.handle(msg, time.monotonic())
                self.drives.housekeeping(time.monotonic())

    def __enter__(self) -> "ServedDrives":
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.bus.shutdown()


class CoHosted:
    """Emulated drives co-hosted with the controller as ``plant_emulator.cohosted`` does it:
    the controller's bus runs the drives' turn around its receives (no thread, deterministic
    in lockstep; canopen's Notifier thread runs it during configuration)."""

    def __init__(
        self,
        rig: Rig,
        lockstep: bool = True,
        wall_watchdog_s: float | None = None,
        q_rad: Sequence[float] = (0.3, -1.2),
        dq_rad_s: Sequence[float] = (0.0, 0.0),
    ) -> None:
        from plant_emulator.cohosted import CoHostedBus

        channel = new_channel()
        self.emulator_bus = can.Bus(interface="virtual", channel=channel)
        self.plant = StandInPlant(rig, q_rad, dq_rad_s, lockstep)
        self.sent: list[can.Message] = []
        self.drives = EmulatedCia402Drives(rig, self.plant, self._send, wall_watchdog_s)
        self.plant.drives = self.drives
        self.bus = CoHostedBus(can.Bus(interface="virtual", channel=channel), self.turn)

    def _send(self, msg: can.Message) -> None:
        self.sent.append(msg)
        self.emulator_bus.send(msg)

    def turn(self) -> None:
        """The drives' turn: every frame waiting for them, then their housekeeping."""
        while (msg := self.emulator_bus.recv(0.0)) is not None:
            self.drives.handle(msg, time.monotonic())
        self.drives.housekeeping(time.monotonic())

    def close(self) -> None:
        self.bus.shutdown()
        self.emulator_bus.shutdown()
