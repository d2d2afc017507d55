"""Drive protocols by name: the rig file's ``[drive] protocol`` → the protocol's controller side,
emulated side and settings reader.

As python-can's ``BACKENDS``, each entry names modules and classes as strings, imported only
when the protocol is used: a rig on hil-drive never imports ``canopen``. Adding a protocol is a
package under ``drivers/`` and one line here.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable

import can

if TYPE_CHECKING:
    from drivers.frame_roles import FrameRoles
    from drivers.interface import DriveBus, EmulatedDrives
    from drivers.rig import Rig
    from drivers.scan import FoundDrive
    from hil_common.config import Table


@dataclass(frozen=True)
class Protocol:
    """One drive protocol.

    Attributes
    ----------
    name
        Its name in rig files.
    description
        One line for humans.
    controller
        ``module:Class`` of its :class:`drivers.interface.DriveBus`.
    emulated
        ``module:Class`` of its :class:`drivers.interface.EmulatedDrives`.
    settings
        ``module:function`` reading the rig's ``[drive]`` table (the ``protocol`` key already
        read) and each joint's ``[joints.<name>]`` sub-table: ``read(drive_table,
        joint_tables) -> settings`` (validated; a :class:`hil_common.config.ConfigError` names the
        key). None: the protocol takes no settings.
    node_ids
        The node ids its frames can address (CANopen 1..127; ODrive's 6-bit ids 0..63).
    scan
        ``module:function`` listing what answers on a bus without commanding anything (``hil
        drives scan``): ``scan(bus, rig | None, listen_s, probe=False) -> list[FoundDrive]``
        (:class:`drivers.scan.FoundDrive`). None: the protocol cannot be scanned.
    rig_check
        ``module:function`` checking the whole rig once it is read (``check(rig)``, raising
        :class:`hil_common.config.ConfigError` naming the key), for what spans tables; None: nothing.
    """

    name: str
    description: str
    controller: str
    emulated: str
    settings: str | None = None
    node_ids: range = range(1, 128)
    scan: str | None = None
    roles: str | None = None
    rig_check: str | None = None

    def controller_class(self) -> type["DriveBus"]:
        """The controller side's class (imports its module)."""
        return _resolve(self.controller)  # type: ignore[no-any-return]

    def emulated_class(self) -> type["EmulatedDrives"]:
        """The emulated side's class (imports its module)."""
        return _resolve(self.emulated)  # type: ignore[no-any-return]

    def rig_checker(self) -> Callable[["Rig"], None] | None:
        """The whole-rig check, or None."""
        return None if self.rig_check is None else _resolve(self.rig_check)

    def roles_reader(self) -> Callable[["Rig"], "FrameRoles"] | None:
        """The frame-roles function, or None."""
        return None if self.roles is None else _resolve(self.roles)

    def scanner(self) -> Callable[..., list["FoundDrive"]] | None:
        """The scan function, or None."""
        return None if self.scan is None else _resolve(self.scan)

    def settings_reader(self) -> Callable[["Table", list["Table"]], Any] | None:
        """The settings reader, or None."""
        return None if self.settings is None else _resolve(self.settings)


#: Every protocol, by name.
PROTOCOLS: dict[str, Protocol] = {
    "hil-drive": Protocol(
        "hil-drive",
        "the reference protocol of drivers/hil_drive.dbc (CRC, alive counters)",
        "drivers.hil_drive_bus:HilDriveBus",
        "drivers.hil_drive_emulated:HilDriveDrives",
        roles="drivers.hil_drive_roles:frame_roles",
        scan="drivers.hil_drive_scan:scan",
    ),
    "cia402": Protocol(
        "cia402",
        "CiA 402 drives over CANopen, cyclic synchronous torque (SYNC, PDOs, SDO set-up)",
        "drivers.cia402.bus:Cia402Bus",
        "drivers.cia402.emulated:EmulatedCia402Drives",
        "drivers.cia402.settings:read_settings",
        rig_check="drivers.cia402.rig_check:check_rig",
        roles="drivers.cia402.roles:frame_roles",
        scan="drivers.cia402.scan:scan",
    ),
    "odrive": Protocol(
        "odrive",
        "ODrive CANSimple axes in torque control (polled encoder estimates)",
        "drivers.odrive.bus:OdriveBus",
        "drivers.odrive.emulated:EmulatedOdriveAxes",
        "drivers.odrive.settings:read_settings",
        range(0, 64),
        roles="drivers.odrive.roles:frame_roles",
        scan="drivers.odrive.scan:scan",
    ),
}

#: The default protocol of a rig without a ``[drive]`` table.
DEFAULT_PROTOCOL = "hil-drive"


def protocol(name: str) -> Protocol:
    """The protocol called ``name``.

    Raises
    ------
    KeyError
        Naming the protocols there are.
    """
    try:
        return PROTOCOLS[name]
    except KeyError:
        raise KeyError(f"no drive protocol {name!r}; there are {', '.join(PROTOCOLS)}") from None


def open_drives(bus: can.BusABC, rig: "Rig") -> "DriveBus":
    """The controller side of ``rig``'s protocol on ``bus``."""
    return protocol(rig.drive.protocol).controller_class()(bus, rig)


def _resolve(target: str) -> Any:
    module, _, name = target.partition(":")
    return getattr(importlib.import_module(module), name)
