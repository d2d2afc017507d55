"""Controller files of ``configs/controllers/``: which law, for which robot, with which gains.

A controller file names its ``law`` (one of :data:`LAWS`, or a user law: ``module:factory`` or
an entry point of ``hil.laws``, see :mod:`hil.control.user_laws`) and the ``robot`` its gains
and maps were designed for. Pairing a controller with another robot is refused with a message saying
what is missing and how to make it: gains are per robot, and fuzzy maps are fitted to one
arm's Jᵀ and B·J⁻¹ over one workspace.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable

from hil.control import joint, operational
from hil.control.base import Controller, LawFunction
from hil.fuzzy.maps import FuzzyMatrixMap, load_map
from hil.fuzzy.tabulated import tabulate
from hil.fuzzy.takagi_sugeno import GenerationError
from hil.trajectories.base import JOINT, OPERATIONAL
from hil_common import CONFIG_DIR
from hil_common.config import ConfigError, Table, config_file, exists, load_toml
from hil_common.robots import Robot

#: The controller names of the papers, in the order of their tables.
PAPER_CONTROLLERS = {
    "scara": ("pd", "pd-mbt", "pd-fm-accurate", "pd-fm-lowcost"),
    "cicese": ("pd-ff", "sfc-ff"),
}


class PairingError(ValueError):
    """A controller cannot run on the requested robot (no gains or maps for it)."""


#: What a parameter reader returns: the law's parameters and the fuzzy maps it reads.
ReadParams = tuple[Any, tuple[FuzzyMatrixMap, ...]]


def _pd(table: Table, robot: Robot) -> ReadParams:
    gains = table.table("gains")
    params = operational.PdParams(
        arm=robot.arm,
        kp_n_per_m=gains.number("kp_n_per_m", positive=True),
        kd_ns_per_m=gains.number("kd_ns_per_m", non_negative=True),
    )
    gains.finish()
    return params, ()


def _slotine_li_gains(table: Table) -> tuple[float, float]:
    gains = table.table("gains")
    kp = gains.number("kp_per_s", positive=True)
    kd = gains.number("kd_ns_per_m", positive=True)
    gains.finish()
    return kp, kd


def _pd_mbt(table: Table, robot: Robot) -> ReadParams:
    kp, kd = _slotine_li_gains(table)
    return operational.SlotineLiParams(arm=robot.arm, kp_per_s=kp, kd_ns_per_m=kd), ()


def _load_map(maps: Table, key: str, kind: str, robot: Robot) -> FuzzyMatrixMap:
    """The map file named by ``maps.<key>``; its problems are reported under that key.

    A map is a function of one arm's kinematics and inertia, so it must be of ``robot``.
    """
    path = maps.path_relative(key)
    try:
        fuzzy_map = load_map(path)
    except ConfigError as error:
        raise maps.error(key, str(error)) from None
    if fuzzy_map.matrix != kind:
        raise maps.error(key, f"{path} maps {fuzzy_map.matrix}, expected {kind}")
    if fuzzy_map.robot != robot.name:
        raise maps.error(
            key,
            f"{path} was made for robot {fuzzy_map.robot!r}, not {robot.name!r} "
            f"(fit one with `hil fit-maps --robot {robot.name} --matrix {kind} --out FILE`)",
        )
    return fuzzy_map


def _pd_fm(table: Table, robot: Robot) -> ReadParams:
    kp, kd = _slotine_li_gains(table)
    maps = table.table("maps")
    evaluators, loaded = {}, []
    for key, kind in (("jt", "JT"), ("bjinv", "BJinv")):
        fuzzy_map = _load_map(maps, key, kind, robot)
        loaded.append(fuzzy_map)
        # "exact": the generated fuzzy inference; "table": the same map precomputed on a grid
        # and read back by bilinear interpolation (cheaper for gbellmf maps, see hil.fuzzy.tabulated).
        representation = maps.string(f"{key}_representation", "exact", choices=["exact", "table"])
        if representation == "exact":
            evaluators[key] = fuzzy_map.evaluator()
            continue
        try:
            evaluators[key] = tabulate(fuzzy_map)
        except ValueError as error:  # a workspace too large to tabulate, or one its rules leave uncovered
            raise maps.error(f"{key}_representation", f"cannot tabulate {fuzzy_map.source!r}: {error}") from None
    maps.finish()
    params = operational.SlotineLiParams(
        arm=robot.arm, kp_per_s=kp, kd_ns_per_m=kd, jt_map=evaluators["jt"], bjinv_map=evaluators["bjinv"]
    )
    return params, tuple(loaded)


def _viscous(robot: Robot) -> tuple[float, float]:
    return robot.arm.coefficients.viscous_friction_nms_per_rad


def _pd_ff(table: Table, robot: Robot) -> ReadParams:
    gains = table.table("gains")
    params = joint.PdFeedforwardParams(
        arm=robot.arm,
        kp_nm_per_rad=gains.numbers("kp_nm_per_rad", 2, positive=True),  # type: ignore[arg-type]
        kv_nms_per_rad=gains.numbers("kv_nms_per_rad", 2, positive=True),  # type: ignore[arg-type]
        viscous_nms_per_rad=_viscous(robot),
    )
    gains.finish()
    return params, ()


def _sfc_ff(table: Table, robot: Robot) -> ReadParams:
    from hil.fuzzy.sectorial import load_sectorial

    sfcs = load_sectorial(table.table("sfc"))
    if len(sfcs) != 2:
        raise table.error("sfc", f"expected one sectorial controller per joint (2), got {len(sfcs)}")
    phis = []
    for index, sfc in enumerate(sfcs):
        try:
            phis.append(sfc.compile())
        except GenerationError as error:  # validated support points that still make a non-finite number
            raise table.error(f"sfc.joint{index + 1}", f"cannot generate the evaluator: {error.detail}") from None
    params = joint.SfcFeedforwardParams(arm=robot.arm, phi=(phis[0], phis[1]), viscous_nms_per_rad=_viscous(robot))
    return params, ()


#: law name → (function, reference space, parameter reader, what its file must provide)
LAWS: dict[str, tuple[LawFunction, str, Callable[[Table, Robot], ReadParams], str]] = {
    "pd": (operational.pd_law, OPERATIONAL, _pd, "[gains] kp_n_per_m, kd_ns_per_m"),
    "pd-mbt": (operational.pd_mbt_law, OPERATIONAL, _pd_mbt, "[gains] kp_per_s, kd_ns_per_m"),
    "pd-fm": (
        operational.pd_fm_law,
        OPERATIONAL,
        _pd_fm,
        "[gains] kp_per_s, kd_ns_per_m and [maps] jt, bjinv: fuzzy map files of this robot's "
        "Jᵀ and B·J⁻¹ (make them with `hil fit-maps --robot {robot} --matrix JT|BJinv --out FILE`)",
    ),
    "slotine-li": (operational.slotine_li_law, OPERATIONAL, _pd_mbt, "[gains] kp_per_s, kd_ns_per_m"),
    "pd-ff": (joint.pd_ff_law, JOINT, _pd_ff, "[gains] kp_nm_per_rad, kv_nms_per_rad (2 each)"),
    "sfc-ff": (
        joint.sfc_ff_law,
        JOINT,
        _sfc_ff,
        "[sfc] rules and [sfc.joint1], [sfc.joint2] support points and singletons",
    ),
}


def controller_path(name_or_path: str | Path) -> Path:
    """Resolve a controller name to ``configs/controllers/<name>.toml``; paths pass through."""
    return config_file("controllers", name_or_path)


def available_controllers(robot_name: str) -> list[str]:
    """Names of the controller files in ``configs/controllers/`` made for ``robot_name``."""
    names = []
    for path in sorted((CONFIG_DIR / "controllers").glob("*.toml")):
        try:
            if load_toml(path).string("robot") == robot_name:
                names.append(path.stem)
        except ConfigError:
            continue
    order = PAPER_CONTROLLERS.get(robot_name, ())
    return sorted(names, key=lambda n: (order.index(n) if n in order else len(order), n))


def load_controller(name_or_path: str | Path, robot: Robot) -> Controller:
    """Read a controller file and bind it to ``robot``.

    Raises
    ------
    ConfigError
        For a bad file (naming file and key).
    PairingError
        When the file is for another robot, or the law's reference space does not suit the
        robot's task.
    """
    path = controller_path(name_or_path)
    if not exists(path):
        known = ", ".join(available_controllers(robot.name)) or "none"
        raise PairingError(f"no controller file {path}; controllers for robot {robot.name!r}: {known}")
    return controller_from_table(load_toml(path), robot)


def controller_from_table(top: Table, robot: Robot) -> Controller:
    """Bind a controller file's top-level table to ``robot`` (the file already read, or a
    document built in memory, e.g. a tuner's candidate: ``Table(data, path)``).

    Errors name ``top``'s path and the key, as for a file; see :func:`load_controller`.
    """
    name = top.string("name")
    law_name = top.string("law")
    robot_name = top.string("robot")
    description = top.string("description", "")
    if law_name not in LAWS:  # a user law: module:factory or an entry point (hil.control.user_laws)
        from hil.control.user_laws import user_controller

        _check_robot(top, name, law_name, robot_name, robot, "[params] as the law declares")
        return user_controller(top, robot, law_name)
    law, space, read_params, needs = LAWS[law_name]
    _check_robot(top, name, law_name, robot_name, robot, needs.format(robot=robot.name))
    params, maps = read_params(top, robot)
    top.finish()
    return Controller(
        name=name, law=law, params=params, space=space, robot=robot.name, description=description, maps=maps
    )


def _check_robot(top: Table, name: str, law_name: str, robot_name: str, robot: Robot, needs: str) -> None:
    """Refuse a controller file made for another robot (:class:`PairingError`)."""
    path = top.path
    if robot_name != robot.name:
        raise PairingError(
            f"controller {name!r} ({path}) has gains for robot {robot_name!r}, not {robot.name!r}: "
            f"write a controller file with law = {law_name!r}, robot = {robot.name!r} and "
            f"{needs}, "
            f"then pass its path to --controller"
        )
