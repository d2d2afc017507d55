"""The figures of one recorded run, computed by the code that computes the controller's own.

The trajectory-phase state samples become a :class:`hil.run.record.Run` (the same rows the
controller loop keeps: t, q, q̇, reference, position, τ, saturated, compute time) and go
through :func:`hil.run.record.summarise`; the per-cycle lateness, compute time and latency go
into a :class:`hil.loop.timing.CycleTimes` and come out of its ``summary``. So a run recorded
without loss gives exactly the figures of the controller's run-end result, and any that
differs is flagged.

For an operational-space law the reference is x_d and the position x [m]; for a joint-space
law q_d and q [rad] (:mod:`hil.telemetry.state`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import numpy as np

from hil.loop.timing import TIMING_KEYS, CycleTimes
from hil.recording.reader import Recording, RunRecording, StateSeries
from hil.run.record import Run, summarise
from hil.trajectories.base import OPERATIONAL

JOINT = "joint"

#: The per-cycle times a state sample carries (busy time, for one, it does not).
SAMPLED_TIMES = ("lateness", "compute", "latency")

#: The loop-timing keys that can be computed from state samples.
TIMING_KEYS_FROM_SAMPLES = tuple(
    key for key in TIMING_KEYS if not key.endswith(("_p50", "_p99", "_max")) or key.split("_us_")[0] in SAMPLED_TIMES
)

#: Figures of ours that the controller's result also has and that must be equal.
COMPARED_KEYS = (
    "duration_s",
    "period_s",
    "max_error_m",
    "rms_error_m",
    "var_error_m2",
    "rms_joint_error_deg",
    "rms_joint_error_ss_deg",
    "peak_torque_nm",
    "saturated_fraction",
    "compute_us_median",
) + TIMING_KEYS_FROM_SAMPLES

#: Relative tolerance of "equal" (the numbers travel as JSON text, which is exact: a
#: difference larger than rounding means the recording is not what the controller saw).
REL_TOL = 1e-12


@dataclass(frozen=True)
class Difference:
    """A figure that is not the same in the recording and in the controller's result.

    Attributes
    ----------
    key
        Its result key.
    recorded
        Computed from the recording.
    controller
        The controller's own.
    """

    key: str
    recorded: Any
    controller: Any


@dataclass
class RunReport:
    """One run's figures and how they were obtained.

    Attributes
    ----------
    source
        The recording file.
    run
        Run number.
    label
        ``<file name> run <N>`` (how tables and plot legends name it).
    robot, controller, space, trajectory, timing
        What ran (None where the recording does not say).
    period_s
        Control period [s], or None when unknown.
    series
        The trajectory-phase samples as a :class:`Run` (None when there are none).
    lateness_ns, latency_ns
        (N,) per trajectory cycle [ns] (for the histogram).
    result
        Our figures: :func:`summarise`'s keys plus the :class:`CycleTimes` summary; None
        without trajectory samples or a period.
    controller_result
        The controller's own result (run-end event), or None.
    equal
        Keys of :data:`COMPARED_KEYS` present in both and equal.
    differences
        Those present in both and not equal.
    continuity
        The run's cycle-continuity counters (:meth:`RunContinuity.as_dict`), or None.
    missing
        What the recording lacks for this run (:attr:`RunRecording.missing`).
    notes
        How figures were obtained where the recording was incomplete.
    """

    source: Path
    run: int
    label: str
    robot: str | None
    controller: str | None
    space: str | None
    trajectory: str | None
    timing: str | None
    period_s: float | None
    series: Run | None
    lateness_ns: np.ndarray
    latency_ns: np.ndarray
    result: dict[str, Any] | None
    controller_result: dict[str, Any] | None
    equal: list[str] = field(default_factory=list)
    differences: list[Difference] = field(default_factory=list)
    continuity: dict[str, Any] | None = None
    missing: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    @property
    def complete(self) -> bool:
        """Whether the recording holds the whole run (nothing in :attr:`missing`)."""
        return not self.missing

    @property
    def mismatch(self) -> bool:
        """A complete run whose figures differ from the controller's: something is wrong."""
        return self.complete and bool(self.differences)


@dataclass(frozen=True)
class _Named:
    """Stand-in for a robot or controller that cannot be loaded: :func:`summarise` reads only
    ``name`` (and a controller's ``space``)."""

    name: str
    space: str = ""


def rows_of(series: StateSeries, space: str) -> np.ndarray:
    """The (N, 13) rows of :meth:`Run.from_rows` from state samples of a run in ``space``."""
    operational = space == OPERATIONAL
    rows = np.empty((len(series), Run.COLUMNS))
    rows[:, 0] = series["t_s"]
    rows[:, 1:3] = series["q_rad"]
    rows[:, 3:5] = series["dq_rad_s"]
    rows[:, 5:7] = series["x_d_m"] if operational else series["q_d_rad"]
    rows[:, 7:9] = series["x_m"] if operational else series["q_rad"]
    rows[:, 9:11] = series["tau_nm"]
    rows[:, 11] = series["saturated"].any(axis=1)
    rows[:, 12] = series["compute_ns"]
    return rows


def cycle_times(series: StateSeries, period_s: float) -> CycleTimes:
    """The per-cycle timing of the samples, as the controller loop keeps it."""
    n = len(series)
    times = CycleTimes(n, int(round(period_s * 1e9)))
    times.lateness_ns[:] = series["lateness_ns"]
    times.compute_ns[:] = series["compute_ns"]
    times.latency_ns[:] = series["latency_ns"]
    times.count = n
    return times


def _text(value: Any) -> str | None:
    return value if isinstance(value, str) and value else None


def _number(value: Any) -> float | None:
    if isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and value > 0:
        return float(value)
    return None


def _infer_space(series: StateSeries) -> str | None:
    if not len(series):
        return None
    if np.isnan(series["q_d_rad"]).all() and not np.isnan(series["x_d_m"]).all():
        return OPERATIONAL
    if np.isnan(series["x_d_m"]).all() and not np.isnan(series["q_d_rad"]).all():
        return JOINT
    return None


def same(recorded: Any, controller: Any) -> bool:
    """Whether two result values are equal (numbers to :data:`REL_TOL`, lists item by item)."""
    if isinstance(recorded, (list, tuple)) and isinstance(controller, (list, tuple)):
        return len(recorded) == len(controller) and all(same(a, b) for a, b in zip(recorded, controller))
    if isinstance(recorded, bool) or isinstance(controller, bool):
        return type(recorded) is type(controller) and recorded == controller
    if isinstance(recorded, (int, float)) and isinstance(controller, (int, float)):
        if math.isnan(recorded) and math.isnan(controller):
            return True
        return recorded == controller or math.isclose(recorded, controller, rel_tol=REL_TOL, abs_tol=0.0)
    return bool(recorded == controller)


def compare(result: dict[str, Any], controller_result: dict[str, Any]) -> tuple[list[str], list[Difference]]:
    """The keys of :data:`COMPARED_KEYS` in both results that are equal, and those that differ."""
    equal, differences = [], []
    for key in COMPARED_KEYS:
        if key in result and key in controller_result:
            if same(result[key], controller_result[key]):
                equal.append(key)
            else:
                differences.append(Difference(key, result[key], controller_result[key]))
    return equal, differences


def _summarise(
    robot_name: str | None, controller_name: str | None, space: str, run: Run, period_s: float, notes: list[str]
) -> dict[str, Any]:
    """:func:`summarise` with the robot and controller loaded by name, or stand-ins that
    carry only the names when they cannot be loaded."""
    from hil.control import load_controller
    from hil_common.robots import load_robot

    try:
        if robot_name is None or controller_name is None:
            raise LookupError("robot or controller not recorded")
        robot = load_robot(robot_name)
        law = load_controller(controller_name, robot)
        if law.space != space:
            notes.append(f"controller {controller_name} works in {law.space} space but the run says {space}")
        return summarise(robot, law, run, period_s)
    except Exception as error:  # noqa: BLE001 - any config problem: compute without the files
        notes.append(f"robot/controller not loaded ({error}); figures computed from the samples alone")
        robot_stand_in = _Named(robot_name or "unknown")
        law_stand_in = _Named(controller_name or "unknown", space)
        return summarise(cast(Any, robot_stand_in), cast(Any, law_stand_in), run, period_s)


def report_run(recording: Recording, run: RunRecording) -> RunReport:
    """The figures of one run of a recording, checked against the controller's own."""
    start = run.start or {}
    config = recording.config or {}
    notes: list[str] = []
    controller_result = run.result
    robot = _text(start.get("robot")) or _text(config.get("robot")) or _text((controller_result or {}).get("robot"))
    controller = _text(start.get("controller")) or _text((controller_result or {}).get("controller"))
    if controller is None and _text(config.get("controller")):
        controller = _text(config.get("controller"))
        notes.append("controller taken from the config answer at the start of the recording")
    trajectory = _text(start.get("trajectory")) or _text(config.get("trajectory"))
    timing = _text(start.get("timing")) or _text((controller_result or {}).get("timing"))
    rig_value = config.get("rig")
    rig_config: dict[str, Any] = rig_value if isinstance(rig_value, dict) else {}
    period_s = (
        _number(start.get("period_s"))
        or _number((controller_result or {}).get("period_s"))
        or _number(rig_config.get("period_s"))
    )
    traj = run.state.trajectory
    space = _text(start.get("space")) or _infer_space(traj)
    if space is not None and not start.get("space"):
        notes.append(f"space {space} inferred from which references are NaN")
    if period_s is None and len(traj) > 1:
        period_s = float(np.median(np.diff(traj["t_s"])))
        notes.append(f"period {period_s:g} s inferred from the samples' t_s")
    series = Run.from_rows(rows_of(traj, space)) if space is not None and len(traj) else None
    result: dict[str, Any] | None = None
    if series is not None and period_s is not None and space is not None:
        result = _summarise(robot, controller, space, series, period_s, notes)
        result.update(trajectory=trajectory, run=run.run)
        timing_summary = cycle_times(traj, period_s).summary(timing or "unknown")
        result.update({key: timing_summary[key] for key in TIMING_KEYS_FROM_SAMPLES if key in timing_summary})
    elif len(traj):
        notes.append("neither the space nor the period of the run is known: no figures")
    equal: list[str] = []
    differences: list[Difference] = []
    if result is not None and controller_result is not None:
        equal, differences = compare(result, controller_result)
    return RunReport(
        source=recording.path,
        run=run.run,
        label=f"{recording.path.name} run {run.run}",
        robot=robot,
        controller=controller,
        space=space,
        trajectory=trajectory,
        timing=timing,
        period_s=period_s,
        series=series,
        lateness_ns=traj["lateness_ns"],
        latency_ns=traj["latency_ns"],
        result=result,
        controller_result=controller_result,
        equal=equal,
        differences=differences,
        continuity=run.continuity.as_dict() if run.continuity is not None else None,
        missing=list(run.missing),
        notes=notes,
    )
