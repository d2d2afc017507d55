"""Stand-ins for the ODrive tests until the plant emulator's protocol-free core exists: a
PlantPort that holds a fixed pose (plant time one period per sample in lockstep, the watchdogs
checked there as the core does), and an in-memory bus that connects an :class:`OdriveBus` to
:class:`EmulatedOdriveAxes` on a fake clock (a receive that finds nothing advances it)."""

from __future__ import annotations

import copy
from collections import deque
from typing import Any, Sequence

import can
from helpers import FakeClock

from drivers.interface import PlantPort
from drivers.odrive.emulated import EmulatedOdriveAxes
from drivers.rig import Rig


class StandInPlant(PlantPort):
    """A stand-in PlantPort: a fixed pose, plant time one period per sample in lockstep."""

    def __init__(
        self,
        rig: Rig,
        lockstep: bool = True,
        q_rad: Sequence[float] = (0.5, -1.0),
        dq_rad_s: Sequence[float] = (0.25, -0.5),
    ) -> None:
        self._lockstep = lockstep
        self.period_s = rig.period_s
        self.samples = 0
        self.time_s = 0.0
        self.q, self.dq = list(q_rad), list(dq_rad_s)
        self.noise = [0.0, 0.0]
        self.changed: list[int] = []
        self.arrivals = 0
        self.axes: EmulatedOdriveAxes | None = None  # set to check their watchdogs at each sample

    @property
    def lockstep(self) -> bool:
        return self._lockstep

    @property
    def plant_time_s(self) -> float:
        return self.time_s

    def arrive(self, msg: can.Message, now_s: float) -> float:
        self.arrivals += 1
        return now_s

    def sample(self, now_s: float) -> tuple[Sequence[float], Sequence[float], Sequence[float]]:
        if self._lockstep and self.samples:
            self.time_s += self.period_s
        self.samples += 1
        if self.axes is not None and self._lockstep:
            for index, axis in enumerate(self.axes.drives):
                if axis.check_watchdog(now_s, self.time_s):
                    self.state_changed(index, now_s)
        return tuple(self.q), tuple(self.dq), tuple(self.noise)

    def state_changed(self, index: int, now_s: float) -> None:
        self.changed.append(index)


class StandInBus(can.BusABC):
    """The controller's bus with the emulated axes on its other end, in memory, on a fake clock.

    ``send`` hands a copy of the frame to the axes at once; ``recv`` first runs their
    housekeeping, then returns the oldest frame they sent, or advances the clock by the
    timeout (at most ``step_s``) and tries once more. ``drop`` filters frames from the
    controller (True: lost), ``mangle`` may replace the axes' frames.
    """

    def __init__(self, rig: Rig, lockstep: bool = True, step_s: float = 0.002, **plant: Any) -> None:
        self.clock = FakeClock()
        self.plant = StandInPlant(rig, lockstep, **plant)
        self.queue: deque[can.Message] = deque()
        self.axes = EmulatedOdriveAxes(rig, self.plant, self._from_axes)
        self.plant.axes = self.axes
        self.step_s = step_s
        self.sent: list[can.Message] = []
        self.mangle: Any = None
        self.drop: Any = None
        super().__init__(channel="stand-in")
        self._is_shutdown = True  # nothing to release: python-can need not warn at collection

    def _from_axes(self, msg: can.Message) -> None:
        if self.mangle is not None:
            msg = self.mangle(msg)
            if msg is None:
                return
        self.queue.append(msg)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        frame = copy.deepcopy(msg)
        self.sent.append(frame)
        if self.drop is not None and self.drop(frame):
            return
        self.axes.handle(frame, self.clock())

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """One try on the fake clock (BusABC.recv would retry until the real clock passed)."""
        self.axes.housekeeping(self.clock())
        if not self.queue and timeout:
            self.clock.now_s += min(timeout, self.step_s)
            self.axes.housekeeping(self.clock())
        return self.queue.popleft() if self.queue else None

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return self.recv(timeout), True
