"""The ODrive protocol's settings: the rig's ``[drive]`` table (``protocol = "odrive"``) and each
joint's ``[joints.odrive]`` sub-table, read and validated by :func:`read_settings`.

The axis watchdog (``axis.config.watchdog_timeout``) is the rig's own ``watchdog_s``: one value
that both ends and every protocol agree on, not a second key that could differ from it.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import TYPE_CHECKING

from drivers.odrive.codec import NODE_ID_MAX

if TYPE_CHECKING:
    from drivers.rig import Rig
    from hil_common.config import Table

#: How the controller gets the encoder estimates in realtime (lockstep always polls: the
#: emulator advances one period per request). ``polled``: an RTR of Get_Encoder_Estimates per
#: axis per cycle; ``cyclic``: the axes send them every ``encoder_msg_rate_ms`` on their own.
ESTIMATE_MODES = ("polled", "cyclic")

_VERSION = re.compile(r"^(\d{1,3})\.(\d{1,3})\.(\d{1,3})$")


@dataclass(frozen=True)
class OdriveAxisSettings:
    """One joint's ``[joints.odrive]`` table.

    Attributes
    ----------
    hw_version
        The board's hardware version (major, minor, variant) Get_Version must report; None:
        not checked (any board).
    """

    hw_version: tuple[int, int, int] | None = None


@dataclass(frozen=True)
class OdriveSettings:
    """The ``[drive]`` table of an ODrive rig.

    Attributes
    ----------
    fw_version
        Firmware (major, minor, revision) every axis's Get_Version must report.
    protocol_version
        The CANSimple protocol version Get_Version must report.
    heartbeat_period_s
        The axes' ``can.heartbeat_msg_rate_ms`` [s] (ODrive's default 100 ms).
    heartbeat_timeout_s
        An axis whose heartbeat is missing this long is lost: a fault, the run stops [s].
    estimates
        Realtime estimate mode, one of :data:`ESTIMATE_MODES`.
    encoder_period_s
        ``cyclic``: the axes' ``can.encoder_msg_rate_ms`` [s], a whole number of ms.
    joints
        Per joint, its ``[joints.odrive]`` settings (``JointDrive.protocol_settings``).
    """

    fw_version: tuple[int, int, int] = (0, 6, 10)
    protocol_version: int = 2
    heartbeat_period_s: float = 0.1
    heartbeat_timeout_s: float = 0.35
    estimates: str = "polled"
    encoder_period_s: float = 0.001
    joints: tuple[OdriveAxisSettings, ...] = ()


def _version(table: "Table", key: str, default: str | None) -> tuple[int, int, int]:
    text = table.string(key, default)
    match = _VERSION.match(text)
    if match is None or any(int(part) > 255 for part in match.groups()):
        raise table.error(key, f'expected "major.minor.revision" of numbers 0..255 ("0.6.10"), got {text!r}')
    major, minor, revision = (int(part) for part in match.groups())
    return major, minor, revision


def read_settings(drive_table: "Table", joint_tables: list["Table"]) -> OdriveSettings:
    """Read the ``[drive]`` table (``protocol`` already read) and each ``[joints.odrive]``.

    Raises
    ------
    hil_common.config.ConfigError
        Naming the file and key: a version that is not ``major.minor.revision``, a firmware
        other than 0.6 (this protocol speaks 0.6 only), a heartbeat timeout shorter than two
        heartbeat periods, an encoder period that is no whole number of milliseconds.
    """
    default = OdriveSettings()
    fw = _version(drive_table, "fw_version", "0.6.10")
    if fw[:2] != (0, 6):
        raise drive_table.error(
            "fw_version", f"this protocol speaks ODrive firmware 0.6.x only, got {'.'.join(map(str, fw))}"
        )
    heartbeat = drive_table.number("heartbeat_period_s", default.heartbeat_period_s, positive=True)
    if not 0.001 <= heartbeat <= 1.0 or abs(heartbeat * 1000 - round(heartbeat * 1000)) > 1e-9:
        raise drive_table.error(
            "heartbeat_period_s", f"a whole number of ms in 1..1000 ms (heartbeat_msg_rate_ms), got {heartbeat}"
        )
    timeout = drive_table.number("heartbeat_timeout_s", 3.5 * heartbeat, positive=True)
    if timeout < 2 * heartbeat:
        raise drive_table.error(
            "heartbeat_timeout_s", f"must be at least two heartbeat periods ({2 * heartbeat:g} s), got {timeout}"
        )
    estimates = drive_table.string("estimates", default.estimates, choices=ESTIMATE_MODES)
    encoder_period = drive_table.number("encoder_period_s", default.encoder_period_s, positive=True)
    if abs(encoder_period * 1000 - round(encoder_period * 1000)) > 1e-9 or encoder_period < 0.001:
        raise drive_table.error(
            "encoder_period_s", f"a whole number of ms, at least 1 (encoder_msg_rate_ms), got {encoder_period}"
        )
    protocol_version = drive_table.integer("protocol_version", default.protocol_version, minimum=0)
    if protocol_version > 255:
        raise drive_table.error("protocol_version", f"a byte, 0..255, got {protocol_version}")
    joints = []
    for table in joint_tables:
        hw = _version(table, "hw_version", None) if table.has("hw_version") else None
        table.finish()
        joints.append(OdriveAxisSettings(hw_version=hw))
    return OdriveSettings(
        fw_version=fw,
        protocol_version=protocol_version,
        heartbeat_period_s=heartbeat,
        heartbeat_timeout_s=timeout,
        estimates=estimates,
        encoder_period_s=encoder_period,
        joints=tuple(joints),
    )


def settings_of(rig_settings: object) -> OdriveSettings:
    """The rig's ODrive settings (``rig.drive.settings``), or the defaults for a rig without any.

    Raises
    ------
    TypeError
        For settings of another protocol.
    """
    if rig_settings is None:
        return OdriveSettings()
    if not isinstance(rig_settings, OdriveSettings):
        raise TypeError(f"expected ODrive settings, got {type(rig_settings).__name__}")
    return rig_settings


def check_rig(rig: "Rig") -> OdriveSettings:
    """The rig's ODrive settings, after checking what the rig reader cannot know of ODrive:
    every node id fits CANSimple's 6 bits (0..63).

    Raises
    ------
    hil_common.config.ConfigError
        Naming the rig file and the joint's ``node_id``.
    """
    from hil_common.config import ConfigError

    for index, joint in enumerate(rig.joints):
        if not 0 <= joint.node_id <= NODE_ID_MAX:
            raise ConfigError(
                rig.path,
                f"joints[{index}].node_id",
                f"ODrive node ids are 6 bits, 0..{NODE_ID_MAX}; got {joint.node_id}",
            )
    return settings_of(rig.drive.settings)
