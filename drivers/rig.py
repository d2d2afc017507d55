"""Rig files of ``configs/rigs/``: the bus, the drives on it and how their units scale.

A rig is what both ends of the bus must agree on: node ids, encoder counts, gear ratios,
torque constants, the control period and the watchdog. The controller and the emulator each
read their own copy; each drive reports a CRC of its configuration in STATUS
(:meth:`Rig.config_crc`) so that a controller refuses to drive a rig that is not the one in
its file.

All scaling between bus units (counts, amperes) and joint units (rad, N·m) is here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import cached_property
from pathlib import Path
from typing import Any, Sequence

from drivers.crc import crc16_ccitt
from drivers.protocol import CURRENT_A_PER_BIT, CURRENT_RAW_MAX, ENCODER_MODULUS
from drivers.registry import DEFAULT_PROTOCOL, PROTOCOLS
from drivers.registry import protocol as protocol_of
from hil_common.config import ConfigError, Table, config_file, load_toml

#: Velocity estimators of the controller (see ``hil.loop.estimator``).
VELOCITY_ESTIMATORS = ("backward-difference", "bdf2")
#: Emulator timing modes.
TIMINGS = ("lockstep", "realtime")
#: Where the controller's joint velocity comes from: differentiated encoder positions, or the
#: VELOCITY frame of drives that measure it (CiA 402's "velocity actual value").
VELOCITY_SOURCES = ("encoder", "drive")

#: Counts per joint radian of the "ideal" encoders of :meth:`Rig.with_ideal_sensors`: 2**28,
#: i.e. 3.7 nrad per count, so the differentiated position at 1 kHz is quantised to 3.7 µrad/s.
#: The 24-bit count then wraps every 0.0625 rad, which the controller's unwrapping follows
#: (steps below 2**23 counts, 31 rad per period), and the ideal rig is homed at the start pose.
IDEAL_COUNTS_PER_RAD = float(1 << 28)


@dataclass(frozen=True)
class JointDrive:
    """One joint's drive and its scaling.

    Attributes
    ----------
    name
        Joint name for messages (``joint1``).
    node_id
        CANopen-style node id, 1..127.
    counts_per_motor_rev
        Encoder counts per motor revolution (after quadrature).
    gear_ratio
        Motor revolutions per joint revolution (SCARA harmonic drives 100; direct drive 1).
    torque_constant_nm_per_a
        Motor torque per ampere [N·m/A], before the gear.
    current_limit_a
        The drive clips its current to ±this [A].
    direction
        +1 or −1: sign between motor and joint (position and torque alike).
    home_count
        The raw count at the home angle (what homing left in the counter).
    home_rad
        The joint angle at which the counter reads ``home_count`` [rad]. The first count the
        controller reads is taken within ±2**23 counts of home; unwrapping follows from there.
    """

    name: str
    node_id: int
    counts_per_motor_rev: float
    gear_ratio: float
    torque_constant_nm_per_a: float
    current_limit_a: float
    direction: int
    home_count: int
    home_rad: float = 0.0
    #: The protocol's per-joint settings (the joint's ``[joints.<protocol>]`` sub-table, read
    #: by the protocol's settings reader); None for a protocol without any.
    protocol_settings: Any = None

    # Cached: the drives and the loop scale by these per joint and cycle (the fields are frozen).
    @cached_property
    def counts_per_rad(self) -> float:
        """Encoder counts per joint radian: the encoder sits on the motor, before the gear."""
        return self.counts_per_motor_rev * self.gear_ratio / (2.0 * math.pi)

    @cached_property
    def torque_per_amp_nm(self) -> float:
        """Joint torque per ampere of motor current [N·m/A] (gear losses neglected)."""
        return self.torque_constant_nm_per_a * self.gear_ratio

    @property
    def torque_limit_nm(self) -> float:
        """The joint torque the current limit allows [N·m]."""
        return self.current_limit_a * self.torque_per_amp_nm

    def joint_rad(self, counts_from_home: float) -> float:
        """Joint angle [rad] of an unwrapped count relative to :attr:`home_count`."""
        return self.home_rad + self.direction * counts_from_home / self.counts_per_rad

    def counts_from_home(self, q_rad: float) -> float:
        """The (real-valued) encoder count relative to home at joint angle ``q_rad``."""
        return self.direction * (q_rad - self.home_rad) * self.counts_per_rad

    def motor_velocity_rad_s(self, dq_rad_s: float) -> float:
        """Motor shaft velocity [rad/s] at joint velocity ``dq_rad_s``."""
        return self.direction * self.gear_ratio * dq_rad_s

    def joint_velocity_rad_s(self, motor_rad_s: float) -> float:
        """Joint velocity [rad/s] at motor shaft velocity ``motor_rad_s``."""
        return self.direction * motor_rad_s / self.gear_ratio

    def current_a(self, torque_nm: float) -> float:
        """The motor current [A] that gives joint torque ``torque_nm``."""
        return self.direction * torque_nm / self.torque_per_amp_nm

    def torque_nm(self, current_a: float) -> float:
        """The joint torque [N·m] of motor current ``current_a``."""
        return self.direction * current_a * self.torque_per_amp_nm


@dataclass(frozen=True)
class BusSettings:
    """Where the drives are: a python-can interface and channel, and the bit rate [bit/s]."""

    interface: str
    channel: str
    bitrate_bit_s: int


@dataclass(frozen=True)
class DriveSettings:
    """The rig's ``[drive]`` table.

    Attributes
    ----------
    protocol
        The drive protocol's name in :data:`drivers.registry.PROTOCOLS`.
    settings
        What the protocol's settings reader made of the rest of the table (None: nothing).
    """

    protocol: str = "hil-drive"
    settings: Any = None


@dataclass(frozen=True)
class LoopSettings:
    """How the controller runs its cycle.

    Attributes
    ----------
    encoder_deadline_s
        Realtime: how long after SYNC the ENCODER frames may arrive [s].
    lockstep_deadline_s
        Lockstep: the same wait, longer, since a lockstep cycle has no wall-clock period [s].
    max_consecutive_misses
        A joint whose ENCODER frame is missing this many cycles in a row stops the run.
    velocity_estimator
        ``backward-difference`` (q_k − q_{k−1}) / T or ``bdf2`` (3q_k − 4q_{k−1} + q_{k−2}) / 2T.
    velocity_cutoff_hz
        First-order low-pass on the estimate; 0 turns it off.
    startup_timeout_s
        How long to wait for every drive's first STATUS (and for enabling) [s].
    """

    encoder_deadline_s: float
    lockstep_deadline_s: float
    max_consecutive_misses: int
    velocity_estimator: str
    velocity_cutoff_hz: float
    startup_timeout_s: float


@dataclass(frozen=True)
class EmulatorSettings:
    """How the plant emulator behaves.

    Attributes
    ----------
    encoder_noise_counts
        Standard deviation of Gaussian noise added to each encoder reading [counts].
    encoder_latency_cycles
        The encoder reports the position of this many SYNCs ago.
    seed
        Seed of the noise generator (runs are reproducible).
    lockstep_wall_watchdog_s
        Lockstep only: the watchdog's limit on the wall clock [s] (plant time stands still
        while the controller is silent, so a host stall is no danger; a dead controller is
        still caught). Never below ``watchdog_s``.
    """

    encoder_noise_counts: float
    encoder_latency_cycles: int
    seed: int
    lockstep_wall_watchdog_s: float


#: The emulator's longest encoder latency [SYNCs] and the shortest control period [s].
MAX_LATENCY_CYCLES = 1000
MIN_PERIOD_S = 1e-4

#: What the supervisor does with a law's torque demand beyond ``torque_limit_nm``.
TORQUE_OVER_LIMIT = ("saturate", "stop")


@dataclass(frozen=True)
class SafetySettings:
    """The supervisor's limits, checked every cycle (``hil.loop.limits``); a violation stops the
    run safely within the cycle: zero current, DISABLE, the drives confirm in STATUS.

    Attributes
    ----------
    position_min_rad, position_max_rad
        The joint workspace: a measured angle outside it stops the run [rad], per joint.
    workspace_radius_m
        Operational-space rigs: the end-effector distance from the base must stay within
        (min, max) [m]; None: not checked.
    velocity_limit_rad_s
        A velocity estimate beyond this stops the run [rad/s], per joint.
    torque_limit_nm
        No torque beyond this reaches the bus [N·m], per joint (the lower of this, the robot's
        and the drive's limit).
    torque_over_limit
        ``saturate``: a demand beyond the limit is clipped (the papers' plants saturate);
        ``stop``: it stops the run.
    torque_rate_limit_nm_per_s
        The sent torque may change by at most this times the period between two commands
        of a run [N·m/s], per joint; a larger step is not sent and stops the run. The first
        command of a run (from the drives' zero at enable) is bounded by ``torque_limit_nm``
        only.
    encoder_jump_rad
        A change of the measured angle larger than this per period elapsed is no motion the
        arm can make: the encoder jumped [rad], per joint.
    frozen_torque_nm, frozen_window_s
        Plausibility: a joint whose count does not change at all for ``frozen_window_s`` [s]
        while the net torque (commanded minus the model's gravity) exceeds
        ``frozen_torque_nm`` [N·m] on every cycle has a frozen encoder.
    bad_frame_limit, error_frame_limit, frame_window_s
        More than this many corrupted frames (CRC, length, reserved bits) or CAN error frames
        within ``frame_window_s`` [s] stop the run; a bus-off error frame stops it at once.
    rate_anomaly_factor
        Frames received per ``frame_window_s`` beyond this times the expected count raise a
        ``rate-anomaly`` event (the reads per cycle stay bounded; not a stop by itself).
    """

    position_min_rad: tuple[float, float]
    position_max_rad: tuple[float, float]
    velocity_limit_rad_s: tuple[float, float]
    torque_limit_nm: tuple[float, float]
    torque_rate_limit_nm_per_s: tuple[float, float]
    encoder_jump_rad: tuple[float, float]
    frozen_torque_nm: tuple[float, float]
    workspace_radius_m: tuple[float, float] | None = None
    torque_over_limit: str = "saturate"
    frozen_window_s: float = 0.05
    bad_frame_limit: int = 20
    error_frame_limit: int = 20
    frame_window_s: float = 1.0
    rate_anomaly_factor: float = 3.0


#: What the controller service does when its Zenoh session loses every router.
ZENOH_LOSS = ("continue", "stop")

#: What the controller service does after a trajectory's end or a ``stop``.
END_OF_RUN = ("hold", "disable")


@dataclass(frozen=True)
class ServiceSettings:
    """How the controller service (``hil serve``) behaves between runs.

    Attributes
    ----------
    end_of_run
        ``hold``: keep controlling, the reference frozen at the trajectory's last point (or
        where the arm was on ``stop``), until ``stop`` again; ``disable``: zero current and
        disable the drives at once (an arm that is not statically balanced then falls: the
        CICESE arm does under gravity).
    switch_blend_s
        A controller or gain change moves the torque from the old law's to the new one's
        linearly over this time [s] (bumpless transfer).
    zenoh_loss
        When the service's Zenoh session loses every router it had (a deployment through
        ``hil router``): ``continue`` the run (control needs no Zenoh; commands, estop
        included, cannot arrive until the link is back) or ``stop`` it as a ``stop`` command
        would (the rig's ``end_of_run``). Peers coming and going (monitors on a bench) are
        no loss.
    """

    end_of_run: str = "hold"
    switch_blend_s: float = 0.05
    zenoh_loss: str = "continue"


#: What the controller does when a run starts away from the trajectory's first point.
APPROACH_POLICIES = ("move", "refuse", "direct")


@dataclass(frozen=True)
class ApproachSettings:
    """A start away from the trajectory's first point (``[approach]``; ``hil.trajectories.approach``).

    The measured pose of the run's first sample decides: within ``tolerance_rad`` of the
    first point on every joint, the trajectory starts at once, as it always did.

    Attributes
    ----------
    policy
        ``move``: the loop first moves the arm to the first point (a synchronised joint-space
        move, speed- and acceleration-limited, then ``settle_s`` at rest there) before the
        trajectory's time starts; ``refuse``: as ``move`` up to ``refuse_beyond_rad``, and a
        start farther away is refused before the drives are enabled, naming the distance;
        ``direct``: the trajectory starts at once wherever the arm is (the papers' own
        experiment: paper 001 starts hanging, SEED_NOTES 001-5).
    tolerance_rad
        Per joint, the distance from the first point below which there is no approach [rad].
    max_speed_rad_s, max_accel_rad_s2
        Per joint, the approach's speed and acceleration limits [rad/s], [rad/s²].
    settle_s
        How long the approach holds the first point at rest before the trajectory starts [s].
    refuse_beyond_rad
        ``refuse`` only: per joint, the distance beyond which a start is refused [rad].
    """

    policy: str = "direct"
    tolerance_rad: tuple[float, float] = (1e-3, 1e-3)
    max_speed_rad_s: tuple[float, float] = (1.0, 1.0)
    max_accel_rad_s2: tuple[float, float] = (2.0, 2.0)
    settle_s: float = 0.2
    refuse_beyond_rad: tuple[float, float] | None = None


@dataclass(frozen=True)
class Rig:
    """A rig as configured: robot, bus, drives, timing.

    Attributes
    ----------
    name
        Rig name (``scara``, ``cicese``), used in messages and later in key expressions.
    description
        One line for humans.
    robot
        Robot name or file (``hil_common.robots.load_robot``).
    controller
        Default controller name or file.
    period_s
        Control period [s]: one SYNC per period.
    timing
        ``lockstep``: the emulator advances one period per SYNC and the controller sends the
        next SYNC as soon as its cycle is done; ``realtime``: both follow the monotonic clock
        (the only mode for real drives).
    watchdog_s
        A drive without a valid CURRENT_CMD this long faults [s].
    velocity_source
        ``encoder``: the controller differentiates positions (``loop`` says how); ``drive``:
        the drives also send a VELOCITY frame per SYNC and the controller uses it.
    status_period_s
        Drives send STATUS this often, and on every change [s].
    bus
        Interface, channel, bit rate.
    joints
        One drive per joint, in joint order.
    loop
        Controller settings.
    emulator
        Emulator settings.
    path
        The file this rig was read from.
    service
        The controller service's behaviour between runs.
    safety
        The supervisor's limits (``[safety]``; None: only the torque limits and the frame
        checks of the loop).
    approach
        What a start away from the trajectory's first point does (``[approach]``; without
        the table: ``direct``, the trajectory starts at once).
    drive
        The drive protocol and its settings (``[drive]``; without the table: hil-drive).
    """

    name: str
    description: str
    robot: str
    controller: str
    period_s: float
    timing: str
    watchdog_s: float
    velocity_source: str
    status_period_s: float
    bus: BusSettings
    joints: tuple[JointDrive, ...]
    loop: LoopSettings
    emulator: EmulatorSettings
    path: Path
    service: ServiceSettings = ServiceSettings()
    safety: SafetySettings | None = None
    approach: ApproachSettings = ApproachSettings()
    drive: DriveSettings = DriveSettings()

    def config_crc(self, joint: JointDrive) -> int:
        """CRC-16 of what drive and controller must agree on for ``joint`` (sent in STATUS)."""
        text = (
            f"{joint.node_id},{joint.counts_per_motor_rev!r},{joint.gear_ratio!r},"
            f"{joint.torque_constant_nm_per_a!r},{joint.current_limit_a!r},{joint.direction},"
            f"{joint.home_count},{joint.home_rad!r},{self.period_s!r},{self.watchdog_s!r},{self.velocity_source}"
        )
        return crc16_ccitt(text.encode())

    def with_ideal_sensors(self, home_q_rad: tuple[float, float]) -> "Rig":
        """This rig with "ideal" sensors: :data:`IDEAL_COUNTS_PER_RAD` counts per joint radian,
        homed at ``home_q_rad`` (the start pose), no noise, no latency, and the velocity the
        drives measure (VELOCITY frames, 1 µrad/s) instead of a differentiated one. Both ends
        must derive it from the same start pose (the configuration CRC covers the home angle
        and the velocity source)."""
        joints = tuple(
            replace(
                j,
                counts_per_motor_rev=IDEAL_COUNTS_PER_RAD * 2.0 * math.pi / j.gear_ratio,
                home_count=0,
                home_rad=float(q),
            )
            for j, q in zip(self.joints, home_q_rad)
        )
        return replace(
            self,
            joints=joints,
            velocity_source="drive",
            loop=replace(self.loop, velocity_estimator="bdf2", velocity_cutoff_hz=0.0),
            emulator=replace(self.emulator, encoder_noise_counts=0.0, encoder_latency_cycles=0),
        )


def rig_path(name_or_path: str | Path) -> Path:
    """Resolve ``scara`` / ``cicese`` to ``configs/rigs/<name>.toml``; paths pass through."""
    return config_file("rigs", name_or_path)


def _read_joint(table: Table, protocol: str) -> tuple[JointDrive, Table | None]:
    """One ``[[joints]]`` table; also its ``[joints.<protocol>]`` sub-table, for the protocol's
    settings reader (None when the protocol has none)."""
    direction = table.integer("direction")
    if direction not in (1, -1):
        raise table.error("direction", f"must be 1 or -1, got {direction}")
    node_id = table.integer("node_id")
    node_ids = protocol_of(protocol).node_ids
    if node_id not in node_ids:
        raise table.error("node_id", f"must be {node_ids.start}..{node_ids.stop - 1} on {protocol}, got {node_id}")
    current_limit = table.number("current_limit_a", positive=True)
    if current_limit / CURRENT_A_PER_BIT > CURRENT_RAW_MAX:
        raise table.error("current_limit_a", f"must fit the 16-bit current field (≤ 32.767 A), got {current_limit}")
    home = table.integer("home_count", 0, minimum=0)
    if home >= ENCODER_MODULUS:
        raise table.error("home_count", f"must be below 2**24, got {home}")
    joint = JointDrive(
        name=table.string("name"),
        node_id=node_id,
        counts_per_motor_rev=table.number("counts_per_motor_rev", positive=True),
        gear_ratio=table.number("gear_ratio", positive=True),
        torque_constant_nm_per_a=table.number("torque_constant_nm_per_a", positive=True),
        current_limit_a=current_limit,
        direction=direction,
        home_count=home,
        home_rad=table.number("home_rad", 0.0),
    )
    own = table.table(protocol, optional=True) if protocol_of(protocol).settings else None
    table.finish()
    return joint, own


def load_rig(name_or_path: str | Path) -> Rig:
    """Read and validate a rig file.

    The top-level keys come first: the loop's defaults and limits, the safety windows and the
    watchdog follow from the control period.

    Raises
    ------
    ConfigError
        Naming the file and key of the first problem.
    """
    path = rig_path(name_or_path)
    top = load_toml(path)
    name = top.string("name")
    description = top.string("description")
    robot = top.string("robot")
    if robot.endswith(".toml") and not Path(robot).is_absolute():
        robot = str(path.parent / robot)  # a robot file is found relative to the rig file
    controller = top.string("controller")
    period = top.number("period_s", positive=True)
    if period < MIN_PERIOD_S:
        raise ConfigError(path, "period_s", f"at least {MIN_PERIOD_S:g} s (10 kHz), got {period}")
    timing = top.string("timing", "lockstep", choices=TIMINGS)
    watchdog = top.number("watchdog_s", 0.020, positive=True)
    velocity_source = top.string("velocity_source", "encoder", choices=VELOCITY_SOURCES)
    status_period = top.number("status_period_s", 0.1, positive=True)
    bus = _read_bus(top.table("bus"))
    drive, joints = _read_drive_and_joints(top)
    loop = _read_loop(top.table("controller_loop", optional=True), period)
    emulator = _read_emulator(top.table("emulator", optional=True))
    service = _read_service(top.table("service", optional=True))
    safety = _read_safety(top.table("safety"), period) if top.has("safety") else None
    approach = _read_approach(top.table("approach"), safety) if top.has("approach") else ApproachSettings()
    top.finish()
    if watchdog < period:
        raise ConfigError(path, "watchdog_s", f"must be at least one period ({period} s), got {watchdog}")
    rig = Rig(
        name=name,
        description=description,
        robot=robot,
        controller=controller,
        period_s=period,
        timing=timing,
        watchdog_s=watchdog,
        velocity_source=velocity_source,
        status_period_s=status_period,
        bus=bus,
        joints=joints,
        loop=loop,
        emulator=emulator,
        path=path,
        service=service,
        safety=safety,
        approach=approach,
        drive=drive,
    )
    check = protocol_of(drive.protocol).rig_checker()
    if check is not None:
        check(rig)  # what spans the protocol's tables and the rest of the rig
    return rig


def _read_bus(table: Table) -> BusSettings:
    """The ``[bus]`` table."""
    bus = BusSettings(
        interface=table.string("interface"),
        channel=table.string("channel"),
        bitrate_bit_s=table.integer("bitrate_bit_s", minimum=10_000),
    )
    table.finish()
    return bus


def _read_drive_and_joints(top: Table) -> tuple[DriveSettings, tuple[JointDrive, ...]]:
    """The ``[drive]`` table and the ``[[joints]]``: the protocol, what its settings reader makes
    of the drive table and of every joint's ``[joints.<protocol>]``, and two drives on distinct
    node ids."""
    drive_table = top.table("drive", optional=True)
    protocol_name = drive_table.string("protocol", DEFAULT_PROTOCOL, choices=tuple(PROTOCOLS))
    read = [_read_joint(table, protocol_name) for table in top.tables("joints")]
    reader = protocol_of(protocol_name).settings_reader()
    settings = None
    if reader is not None:
        settings = reader(drive_table, [own for _, own in read if own is not None])  # all, with settings
    drive_table.finish()
    joints = tuple(joint for joint, _ in read)
    if settings is not None and getattr(settings, "joints", None) is not None:
        joints = tuple(replace(joint, protocol_settings=own) for joint, own in zip(joints, settings.joints))
    if len(joints) != 2:
        raise ConfigError(top.path, "joints", f"the arms here have 2 joints; got {len(joints)}")
    nodes = [j.node_id for j in joints]
    if len(set(nodes)) != len(nodes):
        raise ConfigError(top.path, "joints", f"node ids must differ, got {nodes}")
    return DriveSettings(protocol_name, settings), joints


def _read_loop(table: Table, period_s: float) -> LoopSettings:
    """The ``[controller_loop]`` table: the encoder deadline within the period, the velocity
    filter's cutoff below the Nyquist frequency of the control rate."""
    loop = LoopSettings(
        encoder_deadline_s=table.number("encoder_deadline_s", 0.5 * period_s, positive=True),
        lockstep_deadline_s=table.number("lockstep_deadline_s", 0.25, positive=True),
        max_consecutive_misses=table.integer("max_consecutive_misses", 5, minimum=1),
        velocity_estimator=table.string("velocity_estimator", "backward-difference", choices=VELOCITY_ESTIMATORS),
        velocity_cutoff_hz=table.number("velocity_cutoff_hz", 0.0, non_negative=True),
        startup_timeout_s=table.number("startup_timeout_s", 2.0, positive=True),
    )
    table.finish()
    if loop.encoder_deadline_s >= period_s:
        raise table.error("encoder_deadline_s", f"must be shorter than period_s ({period_s} s)")
    if loop.velocity_cutoff_hz >= 0.5 / period_s:
        raise table.error("velocity_cutoff_hz", f"must be below the Nyquist frequency {0.5 / period_s:g} Hz")
    return loop


def _read_emulator(table: Table) -> EmulatorSettings:
    """The ``[emulator]`` table."""
    emulator = EmulatorSettings(
        encoder_noise_counts=table.number("encoder_noise_counts", 0.0, non_negative=True),
        encoder_latency_cycles=table.integer("encoder_latency_cycles", 0, minimum=0),
        seed=table.integer("seed", 1, minimum=0),
        lockstep_wall_watchdog_s=table.number("lockstep_wall_watchdog_s", 1.0, positive=True),
    )
    table.finish()
    if emulator.encoder_latency_cycles > MAX_LATENCY_CYCLES:
        raise table.error(
            "encoder_latency_cycles", f"at most {MAX_LATENCY_CYCLES} SYNCs, got {emulator.encoder_latency_cycles}"
        )
    return emulator


def _read_service(table: Table) -> ServiceSettings:
    """The ``[service]`` table."""
    service = ServiceSettings(
        end_of_run=table.string("end_of_run", "hold", choices=END_OF_RUN),
        switch_blend_s=table.number("switch_blend_s", 0.05, non_negative=True),
        zenoh_loss=table.string("zenoh_loss", "continue", choices=ZENOH_LOSS),
    )
    table.finish()
    return service


def _pair(table: Table, key: str, positive: bool = True, default: Sequence[float] | None = None) -> tuple[float, float]:
    first, second = table.numbers(key, 2, default, positive=positive)
    return first, second


def _read_safety(table: Table, period_s: float) -> SafetySettings:
    """The ``[safety]`` table, checked for consistency (min below max, a window of whole cycles)."""
    low, high = _pair(table, "position_min_rad", positive=False), _pair(table, "position_max_rad", positive=False)
    for j in (0, 1):
        if not low[j] < high[j]:
            raise table.error("position_max_rad", f"joint {j + 1}: must exceed position_min_rad ({low[j]} ≥ {high[j]})")
    radius = _pair(table, "workspace_radius_m") if table.has("workspace_radius_m") else None
    if radius is not None and not radius[0] < radius[1]:
        raise table.error("workspace_radius_m", f"expected [min, max] with min < max, got {list(radius)}")
    safety = SafetySettings(
        position_min_rad=low,
        position_max_rad=high,
        workspace_radius_m=radius,
        velocity_limit_rad_s=_pair(table, "velocity_limit_rad_s"),
        torque_limit_nm=_pair(table, "torque_limit_nm"),
        torque_over_limit=table.string("torque_over_limit", "saturate", choices=TORQUE_OVER_LIMIT),
        torque_rate_limit_nm_per_s=_pair(table, "torque_rate_limit_nm_per_s"),
        encoder_jump_rad=_pair(table, "encoder_jump_rad"),
        frozen_torque_nm=_pair(table, "frozen_torque_nm"),
        frozen_window_s=table.number("frozen_window_s", 0.05, positive=True),
        bad_frame_limit=table.integer("bad_frame_limit", 20, minimum=1),
        error_frame_limit=table.integer("error_frame_limit", 20, minimum=1),
        frame_window_s=table.number("frame_window_s", 1.0, positive=True),
        rate_anomaly_factor=table.number("rate_anomaly_factor", 3.0, positive=True),
    )
    table.finish()
    for key in ("frozen_window_s", "frame_window_s"):
        if getattr(safety, key) < 2 * period_s:
            raise table.error(key, f"must span at least two periods ({2 * period_s:g} s)")
    return safety


def _read_approach(table: Table, safety: SafetySettings | None) -> ApproachSettings:
    """The ``[approach]`` table: the limits a move needs, each within the supervisor's."""
    policy = table.string("policy", choices=APPROACH_POLICIES)
    default = ApproachSettings()
    moves = policy != "direct"
    # a move needs its limits stated; the direct policy may leave them out
    speed = _pair(table, "max_speed_rad_s", default=None if moves else default.max_speed_rad_s)
    accel = _pair(table, "max_accel_rad_s2", default=None if moves else default.max_accel_rad_s2)
    refuse = _pair(table, "refuse_beyond_rad") if policy == "refuse" else None
    if policy != "refuse" and table.has("refuse_beyond_rad"):
        raise table.error("refuse_beyond_rad", f'applies to policy "refuse" only (policy is {policy!r})')
    settings = ApproachSettings(
        policy=policy,
        tolerance_rad=_pair(table, "tolerance_rad", default=default.tolerance_rad),
        max_speed_rad_s=speed,
        max_accel_rad_s2=accel,
        settle_s=table.number("settle_s", default.settle_s, non_negative=True),
        refuse_beyond_rad=refuse,
    )
    table.finish()
    if settings.settle_s > 60.0:
        raise table.error("settle_s", f"at most 60 s, got {settings.settle_s}")
    for j in (0, 1):
        if refuse is not None and not refuse[j] > settings.tolerance_rad[j]:
            raise table.error(
                "refuse_beyond_rad",
                f"joint {j + 1}: must exceed tolerance_rad ({refuse[j]} ≤ {settings.tolerance_rad[j]})",
            )
        if moves and safety is not None and not speed[j] < safety.velocity_limit_rad_s[j]:
            raise table.error(
                "max_speed_rad_s",
                f"joint {j + 1}: must be below the supervisor's "
                f"safety.velocity_limit_rad_s ({speed[j]} ≥ {safety.velocity_limit_rad_s[j]})",
            )
    return settings
