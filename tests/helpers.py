"""Test helpers more than one test module uses, each defined once (the fixtures are in
``conftest.py``): a fake monotonic clock, and an emulator with the controller's end of its bus, the
marks of the tests that need a kernel CAN channel.

Imported as ``from helpers import …`` (pytest puts ``tests/`` on the path, as for
``hil_process``)."""

from __future__ import annotations

import itertools
import os
from typing import Any

import can
import pytest

from drivers.protocol import ControlCommand, NodeCodec
from drivers.rig import Rig
from drivers.transport import socketcan_available
from hil_common.robots import Robot
from plant_emulator.emulator import Emulator

#: Where every :class:`FakeClock` starts [s]: far from zero, as a monotonic clock is.
T0_S = 100.0

_CHANNELS = itertools.count()


class FakeClock:
    """A fake monotonic clock [s]: it moves only by :meth:`advance` (or by setting ``now_s``)."""

    def __init__(self, now_s: float = T0_S) -> None:
        self.now_s = now_s

    def __call__(self) -> float:
        return self.now_s

    def advance(self, dt_s: float) -> None:
        self.now_s += dt_s


class ControllerEnd:
    """An :class:`Emulator` on a fresh python-can virtual channel, on a :class:`FakeClock`, and
    the controller's end of that channel: the test is the controller node, sending hil-drive
    frames built with the controller's codecs (:attr:`codecs`, one per joint).

    Parameters
    ----------
    rig, robot
        What the emulator emulates.
    q0, dq0
        The arm's start [rad], [rad/s].
    timing
        ``lockstep`` or ``realtime``.
    emulator_options
        Passed on to :class:`Emulator` (e.g. ``faults``).
    """

    def __init__(
        self,
        rig: Rig,
        robot: Robot,
        q0: tuple[float, float],
        dq0: tuple[float, float],
        timing: str = "lockstep",
        **emulator_options: Any,
    ) -> None:
        channel = f"test-controller-end-{next(_CHANNELS)}"
        self.rig, self.robot = rig, robot
        self.clock = FakeClock()
        self.controller = can.Bus(interface="virtual", channel=channel)
        self.emulator_bus = can.Bus(interface="virtual", channel=channel)
        self.emulator = Emulator(
            rig, robot, self.emulator_bus, q0, dq0, timing=timing, clock=self.clock, **emulator_options
        )
        self.codecs = [NodeCodec(j.node_id) for j in rig.joints]
        #: The alive counter of the next CURRENT_CMD.
        self.alive = 0

    def close(self) -> None:
        self.controller.shutdown()
        self.emulator_bus.shutdown()

    def send(self, arbitration_id: int, data: bytes, poll: bool = True, **flags: Any) -> None:
        """Send a frame (standard id unless ``flags`` say otherwise); the emulator takes it
        at once when ``poll``."""
        self.controller.send(
            can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False)
            if not flags
            else can.Message(arbitration_id=arbitration_id, data=data, **flags)
        )
        if poll:
            self.emulator.poll(0.0)

    def control(self, command: ControlCommand, node_index: int | None = None) -> None:
        """DRIVE_CONTROL ``command`` to every drive, or to the joint ``node_index`` (0-based)."""
        for index, codec in enumerate(self.codecs):
            if node_index is None or index == node_index:
                self.send(codec.drive_control_id, codec.encode_drive_control(command))

    def command(self, currents_a: tuple[float, float]) -> None:
        """One CURRENT_CMD per drive [A], with the next alive counter."""
        for codec, current in zip(self.codecs, currents_a):
            self.send(codec.current_cmd_id, codec.encode_current_cmd(current, self.alive))
        self.alive += 1

    def frames(self) -> list[can.Message]:
        """Every frame the emulator has sent since the last call."""
        out = []
        while (msg := self.controller.recv(0.0)) is not None:
            out.append(msg)
        return out


# -- the kernel CAN channel of the vcan tests ---------------------------------------------------

#: The SocketCAN channel the vcan tests run on ($HIL_VCAN, default vcan0), and as ``--can`` takes it.
CHANNEL = os.environ.get("HIL_VCAN", "vcan0")
CAN_SPEC = f"socketcan:{CHANNEL}"

#: The marks of a test module that needs :data:`CHANNEL`: ``vcan``, and a skip saying how to get one.
NEEDS_VCAN = [
    pytest.mark.vcan,
    pytest.mark.skipif(
        not socketcan_available(CHANNEL),
        reason=f"no SocketCAN interface {CHANNEL} ($HIL_VCAN) here; run `bash tests/vcan_vm.sh`",
    ),
]
