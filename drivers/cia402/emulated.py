"""The emulated side of cia402: one CiA 402 slave per joint (:mod:`drivers.cia402.slave`) on
the plant emulator's bus.

Frames are routed by COB-ID: NMT (0x000) to the addressed drive or all, SYNC (the rig's SYNC
COB-ID) to every drive, SDO requests (0x600 + node) to their drive, heartbeats (0x700 + node)
to every drive's consumer, and RPDOs by the COB-IDs each drive is configured with *now* (the
master may remap them). Anything else is counted in :attr:`bus_rejected`, never acted on.

Timing
------
Realtime: ``plant.arrive(msg, now_s)`` before a frame acts, so a frame takes effect at its
arrival on the bus. On SYNC the plant is sampled once (``plant.sample``: lockstep advances one
period under the torques in force first, fires due faults, checks watchdogs); then each
drive applies the RPDOs it buffered since the previous SYNC and answers with its TPDOs.

CiA 301 synchronous semantics and the closed loop
    An RPDO received after SYNC k takes effect at SYNC k+1. The command the controller
    computed from the sample of SYNC k is held over [t_{k+1}, t_{k+2}], not [t_k, t_{k+1}] as
    with hil-drive (whose command acts at once, at the previous SYNC's instant in lockstep):
    one period of pure transport delay in the loop, a phase lag of ω·T at frequency ω
    (at 1 kHz, 3.6° at 10 Hz), which lowers the phase margin of high-gain laws.

Heartbeats
    Each drive produces its heartbeat (0x1017) on the monotonic clock in
    :meth:`housekeeping`. Its consumer (0x1016) of the controller's heartbeat is judged on
    plant time in lockstep (the controller produces one every few cycles; a lockstep cycle
    has no wall-clock length) and on the wall clock against ``wall_watchdog_s`` (a dead
    controller); in realtime on the wall clock.
"""

from __future__ import annotations

from typing import Any, Callable

import can

from drivers.cia402.codec import FRAME_ERROR_KINDS, FrameError, decode_heartbeat, decode_nmt, decode_sync
from drivers.cia402.objects import FunctionCode
from drivers.cia402.settings import Cia402Settings
from drivers.cia402.slave import Cia402Slave, Frame
from drivers.interface import EmulatedDrives, PlantPort
from drivers.rig import Rig


class EmulatedCia402Drives(EmulatedDrives):
    """One emulated CiA 402 drive per joint of ``rig`` (see :class:`drivers.interface.EmulatedDrives`)."""

    drives: tuple[Cia402Slave, ...]

    def __init__(
        self, rig: Rig, plant: PlantPort, send: Callable[[can.Message], None], wall_watchdog_s: float | None = None
    ) -> None:
        super().__init__(rig, plant, send, wall_watchdog_s)
        settings = rig.drive.settings
        if not isinstance(settings, Cia402Settings):
            raise ValueError(f"rig {rig.name} has no cia402 settings (protocol {rig.drive.protocol!r})")
        self.settings = settings
        self.drives = tuple(
            Cia402Slave(joint, identity, settings.eds_path, wall_watchdog_s)
            for joint, identity in zip(rig.joints, settings.joints)
        )
        self.bus_rejected = dict.fromkeys(FRAME_ERROR_KINDS, 0)
        self._sdo = {FunctionCode.SDO_RX + d.node: i for i, d in enumerate(self.drives)}
        self._nodes = {d.node: i for i, d in enumerate(self.drives)}
        self._sync_cob_id = settings.sync_cob_id
        self._powered = False
        self._states = [d.state for d in self.drives]
        self._rpdo_routes: dict[int, int] | None = None  # RPDO COB-ID → drive (None: to build)
        # Lower bounds of when any consumer may trip, on the wall clock and in plant time
        # [s]: before both, no drive's check_watchdog can, and none is asked. They are
        # refreshed at each heartbeat received (the only frame that moves a deadline sooner)
        # and whenever the drives were asked; a deadline moved later meanwhile (a trip, a
        # reset) only has them ask once more.
        self._watch_wall_s = float("-inf")
        self._watch_plant_s = float("-inf")
        #: SYNCs handled.
        self.syncs = 0

    def _refresh_watch(self) -> None:
        self._watch_wall_s = min(d.watchdog_due_s for d in self.drives)
        # check_watchdog's plant test is plant_s - fed >= limit; this bound sits a microsecond
        # below fed + limit, far beyond the rounding of either form.
        self._watch_plant_s = min(d.watchdog_plant_due_s for d in self.drives) - 1e-6

    # -- frames out ----------------------------------------------------------------------

    def _send(self, index: int, frames: list[Frame], now_s: float) -> None:
        """Note a state change of drive ``index`` to the plant, then send ``frames`` (callers
        skip it when there is neither: no frames and the drive's state as last noted)."""
        state = self.drives[index].state
        if state is not self._states[index]:
            self._states[index] = state
            self.plant.state_changed(index, now_s)
        if not frames or self.silent[index]:
            return  # nothing to send, or a dead transceiver sends nothing
        send = self.send
        for cob_id, payload in frames:
            send(can.Message(arbitration_id=cob_id, is_extended_id=False, data=payload))

    def announce(self, index: int, now_s: float) -> None:
        """Send drive ``index``'s queued EMCYs (a fault entered out of turn)."""
        self._send(index, self.drives[index].take_pending(), now_s)

    # -- frames in -----------------------------------------------------------------------

    def handle(self, msg: can.Message, now_s: float) -> None:
        """Route and act on one frame (see the module docstring)."""
        rejected = self.bus_rejected
        if msg.is_error_frame:
            rejected["error-frame"] += 1
            return
        if msg.is_remote_frame:
            rejected["remote"] += 1
            return
        if msg.is_extended_id:
            rejected["extended"] += 1
            return
        plant = self.plant
        cob_id, data = msg.arbitration_id, msg.data
        if not plant.lockstep:
            now_s = plant.arrive(msg, now_s)
        elif cob_id != self._sync_cob_id and now_s >= self._watch_wall_s:
            self._check_wall(now_s)  # a frame after the wall deadline is too late
        try:
            if cob_id == self._sync_cob_id:
                self._on_sync(data, now_s)
                return
            routes = self._rpdo_routes
            if routes is None:
                routes = self._rpdo_routes = self._routes()
            index = routes.get(cob_id, -1)
            if index >= 0:
                if not self._lost(index):
                    drive = self.drives[index]
                    frames = drive.on_rpdo(cob_id, data)
                    if frames or drive.state is not self._states[index]:
                        self._send(index, frames, now_s)
            elif cob_id == FunctionCode.NMT:
                command, node = decode_nmt(data)
                for index in range(len(self.drives)) if node == 0 else [self._nodes.get(node, -1)]:
                    if index >= 0 and not self._lost(index):
                        self._rpdo_routes = None  # a reset rebuilds its PDOs
                        self._send(index, self.drives[index].on_nmt(command, now_s), now_s)
            elif cob_id in self._sdo:
                index = self._sdo[cob_id]
                if not self._lost(index):
                    self._rpdo_routes = None  # a PDO's COB-ID may be written
                    self._send(index, self.drives[index].on_sdo(data, now_s), now_s)
            elif FunctionCode.HEARTBEAT < cob_id <= FunctionCode.HEARTBEAT + 127:
                decode_heartbeat(data)
                for index, drive in enumerate(self.drives):
                    if not self.silent[index]:
                        drive.on_heartbeat(cob_id - FunctionCode.HEARTBEAT, now_s, plant.plant_time_s)
                self._refresh_watch()
            else:
                rejected["unknown-id"] += 1
        except FrameError as error:
            rejected[error.kind] += 1

    def _routes(self) -> dict[int, int]:
        """RPDO COB-ID → the first drive that takes it (as the drives are configured now)."""
        routes: dict[int, int] = {}
        for index, drive in enumerate(self.drives):
            for cob_id in drive.rpdo_cob_ids:
                if (
                    cob_id in (self._sync_cob_id, FunctionCode.NMT)
                    or cob_id in self._sdo
                    or FunctionCode.HEARTBEAT < cob_id <= FunctionCode.HEARTBEAT + 127
                ):
                    continue  # those ids mean that first
                routes.setdefault(cob_id, index)
        return routes

    def _lost(self, index: int) -> bool:
        """Whether drive ``index``'s transceiver is dead (the frame is counted lost)."""
        if self.silent[index]:
            self.lost_frames[index] += 1
            return True
        return False

    def _on_sync(self, data: bytes | bytearray, now_s: float) -> None:
        decode_sync(data)
        self.syncs += 1
        plant = self.plant
        q, dq, noise = plant.sample(now_s)
        plant_s = plant.plant_time_s if plant.lockstep else None
        watch = now_s >= self._watch_wall_s or plant_s is not None and plant_s >= self._watch_plant_s
        silent, states, send = self.silent, self._states, self._send
        for index, drive in enumerate(self.drives):
            if silent[index]:
                continue  # the SYNC never reaches it
            if watch and drive.check_watchdog(now_s, plant_s):
                self.announce(index, now_s)
            frames = drive.on_sync(q[index], dq[index], noise[index])
            if frames or drive.state is not states[index]:
                send(index, frames, now_s)
        if watch:
            self._refresh_watch()

    def _check_wall(self, now_s: float) -> None:
        for index, drive in enumerate(self.drives):
            if drive.check_watchdog(now_s):
                self.announce(index, now_s)
        self._refresh_watch()

    # -- periodic ------------------------------------------------------------------------

    def housekeeping(self, now_s: float) -> None:
        """Boot-up at the first call; heartbeats due; the consumers on the wall clock."""
        if not self._powered:
            self._powered = True
            for index, drive in enumerate(self.drives):
                self._send(index, drive.power_on(now_s), now_s)
        if now_s >= self._watch_wall_s:
            self._check_wall(now_s)
        states = self._states
        for index, drive in enumerate(self.drives):
            frames = drive.heartbeat(now_s)
            if frames or drive.state is not states[index]:
                self._send(index, frames, now_s)

    def next_due_s(self) -> float:
        """The earliest heartbeat or consumer deadline [s] (now, before the boot-up)."""
        if not self._powered:
            return float("-inf")
        due = [t for d in self.drives for t in (d.heartbeat_due_s(), d.watchdog_deadline_s) if t is not None]
        return min(due, default=float("inf"))

    def summary(self) -> dict[str, Any]:
        """Every drive's :meth:`~drivers.cia402.slave.Cia402Slave.summary`, the bus's rejected
        frames and the frames lost to silent drives."""
        return {
            "drives": [d.summary() for d in self.drives],
            "bus_rejected_frames": dict(self.bus_rejected),
            "lost_frames": list(self.lost_frames),
            "syncs": self.syncs,
        }
