"""What a cia402 rig must satisfy across its tables, checked when the rig file is read
(:func:`drivers.rig.load_rig`), so that the error names the file and the key before any frame
is sent: the controller's node id is no drive's, the controller's heartbeat is shorter than the
drives' consumer time, and each joint's torque limit fits a 16-bit target torque in ‰ of its
rated torque."""

from __future__ import annotations

from drivers.cia402.configure import max_torque_permille
from drivers.cia402.settings import Cia402Settings
from drivers.rig import Rig
from hil_common.config import ConfigError


def check_rig(rig: Rig) -> None:
    """Refuse a cia402 rig whose tables disagree.

    Raises
    ------
    ConfigError
        Naming the rig file and the key.
    """
    settings = rig.drive.settings
    if not isinstance(settings, Cia402Settings):
        raise ConfigError(rig.path, "drive", f"no cia402 settings (protocol {rig.drive.protocol!r})")
    nodes = [joint.node_id for joint in rig.joints]
    if settings.controller_node_id in nodes:
        raise ConfigError(
            rig.path,
            "drive.controller_node_id",
            f"{settings.controller_node_id} is a drive's node id (drives: {nodes})",
        )
    if settings.controller_heartbeat_s >= rig.watchdog_s:
        raise ConfigError(
            rig.path,
            "drive.controller_heartbeat_s",
            f"{settings.controller_heartbeat_s} s must be shorter than watchdog_s ({rig.watchdog_s} s), "
            "the drives' consumer heartbeat time",
        )
    for index, (joint, own) in enumerate(zip(rig.joints, settings.joints)):
        try:
            max_torque_permille(joint, own)
        except ValueError as error:
            raise ConfigError(rig.path, f"joints[{index}].cia402.rated_torque_mnm", str(error)) from None
