"""The rig's ``[drive]`` table for ``protocol = "cia402"`` and each joint's ``[joints.cia402]``.

Example (``configs/rigs/scara-cia402.toml``)::

    [drive]
    protocol = "cia402"
    eds = "generic_servo"          # drivers/cia402/generic_servo.eds; or a path, relative to the rig
    controller_node_id = 100       # the controller's heartbeat is 0x700 + this
    controller_heartbeat_s = 0.005 # the controller produces its heartbeat this often
    drive_heartbeat_s = 0.05       # 0x1017 of every drive
    drive_heartbeat_timeout_s = 0.15
    sync_cob_id = 0x80
    sync_counter_overflow = 0      # 0: SYNC without counter; 2..240: with a counter 1..this
    sync_source = "loop"           # realtime: "kernel" has socketcan's broadcast manager send SYNC
    torque_actual = false          # TPDO1 also carries torque actual 0x6077
    quick_stop_option = 2          # 0x605A
    abort_connection_option = 1    # 0x6007: 1 fault on a lost controller heartbeat
    sdo_timeout_s = 0.3

    [[joints]]
    ...
    [joints.cia402]
    vendor_id = 0x000004A1
    product_code = 0x00402001
    revision = 0x00010000
    serial = 1001
    rated_torque_mnm = 500         # 0x6076: the per-mille unit of torques is 0.5 mN·m here

``sync_source``: who sends SYNC in a realtime run. ``"loop"`` (the default): the controller's
loop, at the start of every cycle, from Python. ``"kernel"``: the kernel's CAN broadcast manager
(python-can ``send_periodic`` on a socketcan bus), as ros_canopen does, so that the SYNC spacing
has the kernel timer's jitter and not the Python thread's; the loop then waits for the SYNC
(received back) and its TPDOs instead of sending one. Lockstep always sends SYNC from the loop
(the emulator advances one period per SYNC).

The drive-side watchdog is the drives' consumer heartbeat (0x1016) of the controller's
heartbeat, for the rig's ``watchdog_s``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from drivers.cia402.objects import GENERIC_SERVO_EDS, load_eds
from hil_common.config import Table

#: ``sync_source`` values: who sends SYNC in a realtime run.
SYNC_SOURCES = ("loop", "kernel")

#: Largest value of a 32-bit unsigned object (identity fields).
_U32_MAX = 0xFFFF_FFFF


@dataclass(frozen=True)
class JointCia402:
    """One drive's identity (0x1018) and rated torque (0x6076), as the rig expects them.

    Attributes
    ----------
    vendor_id, product_code, revision, serial
        0x1018 sub 1..4.
    rated_torque_mnm
        0x6076 [mN·m]: the unit of the drive's torques is 1 ‰ of it, on the motor side.
    """

    vendor_id: int
    product_code: int
    revision: int
    serial: int
    rated_torque_mnm: int

    @property
    def identity(self) -> tuple[int, int, int, int]:
        """(vendor, product, revision, serial), as 0x1018 sub 1..4."""
        return (self.vendor_id, self.product_code, self.revision, self.serial)

    @property
    def rated_torque_nm(self) -> float:
        """0x6076 in N·m (motor side)."""
        return self.rated_torque_mnm * 1e-3


@dataclass(frozen=True)
class Cia402Settings:
    """The ``[drive]`` table of a cia402 rig (see the module docstring for each key)."""

    eds_path: Path
    joints: tuple[JointCia402, ...]
    controller_node_id: int = 100
    controller_heartbeat_s: float = 0.005
    drive_heartbeat_s: float = 0.05
    drive_heartbeat_timeout_s: float = 0.15
    sync_cob_id: int = 0x80
    sync_counter_overflow: int = 0
    torque_actual: bool = False
    quick_stop_option: int = 2
    abort_connection_option: int = 1
    sdo_timeout_s: float = 0.3
    sync_source: str = "loop"

    @property
    def drive_heartbeat_ms(self) -> int:
        """0x1017 [ms]."""
        return round(self.drive_heartbeat_s * 1000)


def _ranged(table: Table, key: str, default: int | None, low: int, high: int) -> int:
    value = table.integer(key, default)
    if not low <= value <= high:
        raise table.error(key, f"must be {low}..{high}, got {value}")
    return value


def _milliseconds(table: Table, key: str, default: float) -> float:
    value = table.number(key, default, positive=True)
    ms = value * 1000
    if abs(ms - round(ms)) > 1e-6 or not 1 <= round(ms) <= 65535:
        raise table.error(key, f"must be a whole number of milliseconds, 1..65535 ms; got {value} s")
    return value


def eds_file(table: Table, key: str = "eds") -> Path:
    """The EDS a rig names: a bare name is ``drivers/cia402/<name>.eds``; a path is taken
    relative to the rig file."""
    raw = table.string(key, GENERIC_SERVO_EDS.stem)
    if "/" not in raw and not raw.endswith(".eds"):
        return GENERIC_SERVO_EDS.with_name(f"{raw}.eds")
    return table.path_relative(key)


def read_joint(table: Table) -> JointCia402:
    """One ``[joints.cia402]`` table."""
    joint = JointCia402(
        vendor_id=_ranged(table, "vendor_id", None, 0, _U32_MAX),
        product_code=_ranged(table, "product_code", None, 0, _U32_MAX),
        revision=_ranged(table, "revision", None, 0, _U32_MAX),
        serial=_ranged(table, "serial", None, 0, _U32_MAX),
        rated_torque_mnm=_ranged(table, "rated_torque_mnm", None, 1, 1_000_000_000),
    )
    table.finish()
    return joint


def read_settings(drive_table: Table, joint_tables: list[Table]) -> Cia402Settings:
    """Read and check ``[drive]`` (its ``protocol`` key already read) and each joint's
    ``[joints.cia402]``; the EDS is loaded here, so a missing object is a rig error.

    Raises
    ------
    hil_common.config.ConfigError
        Naming the file and key.
    """
    eds = eds_file(drive_table)
    try:
        load_eds(eds, 1)
    except ValueError as error:
        raise drive_table.error("eds", str(error)) from None
    overflow = drive_table.integer("sync_counter_overflow", 0, minimum=0)
    if overflow == 1 or overflow > 240:
        raise drive_table.error("sync_counter_overflow", f"0 (no counter) or 2..240, got {overflow}")
    settings = Cia402Settings(
        eds_path=eds,
        joints=tuple(read_joint(table) for table in joint_tables),
        controller_node_id=_ranged(drive_table, "controller_node_id", 100, 1, 127),
        controller_heartbeat_s=_milliseconds(drive_table, "controller_heartbeat_s", 0.005),
        drive_heartbeat_s=_milliseconds(drive_table, "drive_heartbeat_s", 0.05),
        drive_heartbeat_timeout_s=drive_table.number("drive_heartbeat_timeout_s", 0.15, positive=True),
        sync_cob_id=_ranged(drive_table, "sync_cob_id", 0x80, 1, 0x7FF),
        sync_counter_overflow=overflow,
        torque_actual=drive_table.boolean("torque_actual", False),
        quick_stop_option=_ranged(drive_table, "quick_stop_option", 2, 0, 8),
        abort_connection_option=_ranged(drive_table, "abort_connection_option", 1, 0, 3),
        sdo_timeout_s=drive_table.number("sdo_timeout_s", 0.3, positive=True),
        sync_source=drive_table.string("sync_source", "loop", choices=SYNC_SOURCES),
    )
    if settings.drive_heartbeat_timeout_s <= settings.drive_heartbeat_s:
        raise drive_table.error(
            "drive_heartbeat_timeout_s", f"must exceed drive_heartbeat_s ({settings.drive_heartbeat_s} s)"
        )
    return settings
