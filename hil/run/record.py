"""The record of one run, wherever it ran (offline in :func:`hil.sim.simulate.simulate`, or on a
bus in :class:`hil.loop.controller_loop.ControllerLoop`): its time series (:class:`Run`) and its
result dict (:func:`summarise`, :data:`hil.run.metrics.RESULT_KEYS` first)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from hil.control.base import Controller
from hil.run import metrics
from hil.trajectories.base import OPERATIONAL
from hil_common.robots import Robot


@dataclass
class Run:
    """Time series of one run, one row per control instant.

    Attributes
    ----------
    time_s
        (N,) control instants [s].
    q_rad, dq_rad_s
        (N, 2) joint state.
    reference
        (N, 2) desired position: x_d [m] for an operational-space run, q_d [rad] for a
        joint-space run.
    position
        (N, 2) actual position in the same space and unit as ``reference``.
    torque_nm
        (N, 2) applied (saturated) torque.
    saturated
        (N,) whether any joint's demand exceeded its limit.
    compute_ns
        (N,) time to evaluate the law [ns].
    """

    time_s: np.ndarray
    q_rad: np.ndarray
    dq_rad_s: np.ndarray
    reference: np.ndarray
    position: np.ndarray
    torque_nm: np.ndarray
    saturated: np.ndarray
    compute_ns: np.ndarray

    #: Columns of the row layout of :meth:`from_rows`.
    COLUMNS = 13

    @classmethod
    def from_rows(cls, rows: np.ndarray) -> "Run":
        """A run from an (N, 13) array of rows (t, q1, q2, dq1, dq2, ref1, ref2, pos1, pos2,
        tau1, tau2, saturated, compute_ns), as the simulator and the controller loop keep them."""
        return cls(
            time_s=rows[:, 0],
            q_rad=rows[:, 1:3],
            dq_rad_s=rows[:, 3:5],
            reference=rows[:, 5:7],
            position=rows[:, 7:9],
            torque_nm=rows[:, 9:11],
            saturated=rows[:, 11].astype(bool),
            compute_ns=rows[:, 12],
        )


def summarise(robot: Robot, controller: Controller, run: Run, period_s: float) -> dict[str, Any]:
    """The result dict of a run (:data:`hil.run.metrics.RESULT_KEYS` first, then extras).

    Parameters
    ----------
    robot, controller
        What ran.
    run
        Its time series.
    period_s
        Its control period [s].
    """
    result = metrics.empty_result()
    error = run.reference - run.position
    if controller.space == OPERATIONAL:
        result.update(metrics.operational_errors(error))
    else:
        result.update(metrics.joint_errors(run.time_s, error))
    result.update(
        robot=robot.name,
        controller=controller.name,
        duration_s=float(len(run.time_s) * period_s),
        period_s=period_s,
        peak_torque_nm=[float(v) for v in np.max(np.abs(run.torque_nm), axis=0)],
        saturated_fraction=float(np.mean(run.saturated)),
        compute_us_median=float(np.median(run.compute_ns) / 1000.0),
        torque_variation_nm=metrics.torque_variation(run.torque_nm),
    )
    return result
