"""The supervisor's per-cycle limit checks (rig ``[safety]``), run inside the controller loop.

Each cycle the loop asks :class:`CycleGuard` three questions, cheapest first, and stops the run
safely on the first violation (zero current and DISABLE in the same cycle, before any command
computed from the offending measurement reaches the bus):

1. :meth:`CycleGuard.frames` — the bus: corrupted frames (CRC, length, reserved bits) or CAN
   error frames beyond their limit within a sliding window, or a bus-off error frame. It also
   notices a *rate anomaly* (far more frames in than the drives send: a babbling node), which
   is reported as an event, not a stop: the reads per cycle are bounded, so the loop keeps its
   timing.
2. :meth:`CycleGuard.measured` — the measurement: joint workspace, end-effector radius, encoder
   jumps no arm can make, the velocity estimate, and plausibility (a count that does not move
   while a net torque that would move the arm is applied: a frozen encoder).
3. :meth:`CycleGuard.command` — the torque about to be sent: beyond the limit (saturated or a
   stop, per ``torque_over_limit``) and its step from the previous command.

A violation is a :class:`Violation` (kind, joint, one line): the loop's stop reason, and the
``fault`` event's ``kind``. The guard only compares numbers: no bus, no clock, no logging.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Sequence

from drivers.rig import Rig, SafetySettings
from hil.loop.outcome import StopKind
from hil_common.models.two_link import TwoLinkArm


class Violation(NamedTuple):
    """A limit the run broke.

    Attributes
    ----------
    kind
        ``position``, ``workspace``, ``velocity``, ``encoder-jump``, ``encoder-frozen``,
        ``torque``, ``torque-rate``, ``corrupted-frames``, ``error-frames``, ``bus-off``.
    joint
        0-based joint index, or None for the bus.
    message
        One line with the values and the limit.
    """

    kind: StopKind
    joint: int | None
    message: str


class CycleGuard:
    """The limit checks of one run.

    Parameters
    ----------
    rig
        Its ``safety`` table (must not be None), joints, period and drives' frame rates.
    arm
        The robot's model: link lengths for the workspace radius, gravity for plausibility.
    gravity
        Whether the arm moves under gravity (the CICESE arm; the SCARA's plane is horizontal):
        the frozen-encoder check then uses the net torque τ − g(q).
    """

    def __init__(self, rig: Rig, arm: TwoLinkArm, gravity: bool) -> None:
        safety = rig.safety
        assert safety is not None, "a CycleGuard needs the rig's [safety] table"
        self.safety: SafetySettings = safety
        self.period_s = rig.period_s
        self._arm = arm
        self._gravity = gravity
        self._q_min, self._q_max = safety.position_min_rad, safety.position_max_rad
        self._dq_max = safety.velocity_limit_rad_s
        self._jump = safety.encoder_jump_rad
        self._tau_max = safety.torque_limit_nm
        self._saturate = safety.torque_over_limit == "saturate"
        self._step_max = tuple(rate * rig.period_s for rate in safety.torque_rate_limit_nm_per_s)
        self._frozen_nm = safety.frozen_torque_nm
        self._frozen_cycles = max(2, int(round(safety.frozen_window_s / rig.period_s)))
        # The radius r of a two-link arm depends on q2 only: r² = l1² + l2² + 2·l1·l2·cos q2,
        # so r_min ≤ r ≤ r_max is a band of cos q2, one cosine per cycle.
        self._cos_band: tuple[float, float] | None = None
        if safety.workspace_radius_m is not None:
            l1, l2 = arm.link_length_m
            r_min, r_max = safety.workspace_radius_m
            self._cos_band = ((r_min**2 - l1**2 - l2**2) / (2 * l1 * l2), (r_max**2 - l1**2 - l2**2) / (2 * l1 * l2))
        # Sliding window over the bus counters, one slot per cycle.
        self._window = max(2, int(round(safety.frame_window_s / rig.period_s)))
        self._corrupted = [0] * self._window
        self._errors = [0] * self._window
        self._frames = [0] * self._window
        answers = 2 if rig.velocity_source == "drive" else 1
        expected = len(rig.joints) * (answers * self._window + safety.frame_window_s / rig.status_period_s + 2)
        self._anomaly_frames = int(safety.rate_anomaly_factor * expected)
        self._anomaly_until = -1  # one rate-anomaly report per window
        self._still = [0, 0]  # cycles each joint's angle has not changed under a net torque
        self._last_q = [0.0, 0.0]
        self._have_q = [False, False]

    # -- 1. the bus -----------------------------------------------------------------------

    def frames(self, k: int, corrupted: int, error_frames: int, bus_off: bool) -> Violation | None:
        """Bus checks at cycle ``k`` from the drive client's running totals."""
        if bus_off:
            return Violation(StopKind.BUS_OFF, None, "the CAN controller reported bus-off (error frame class 0x40)")
        slot = k % self._window
        safety = self.safety
        if k == 0:  # the client's totals include what came before this run
            self._corrupted = [corrupted] * self._window
            self._errors = [error_frames] * self._window
        if corrupted - self._corrupted[slot] > safety.bad_frame_limit:
            return Violation(
                StopKind.CORRUPTED_FRAMES,
                None,
                f"{corrupted - self._corrupted[slot]} corrupted frames (CRC, length) within "
                f"{safety.frame_window_s:g} s, limit {safety.bad_frame_limit}",
            )
        if error_frames - self._errors[slot] > safety.error_frame_limit:
            return Violation(
                StopKind.ERROR_FRAMES,
                None,
                f"{error_frames - self._errors[slot]} CAN error frames within "
                f"{safety.frame_window_s:g} s, limit {safety.error_frame_limit}",
            )
        self._corrupted[slot], self._errors[slot] = corrupted, error_frames
        return None

    def rate_anomaly(self, k: int, frames_in: int) -> str | None:
        """A line when the frames received over the last window exceed the expected rate
        (at most once per window); None otherwise."""
        slot = k % self._window
        if k == 0:  # the client's total includes what came before this run
            self._frames = [frames_in] * self._window
        received = frames_in - self._frames[slot]
        self._frames[slot] = frames_in
        if received > self._anomaly_frames and k > self._anomaly_until:
            self._anomaly_until = k + self._window
            return (
                f"{received} frames received within {self._window} cycles, more than "
                f"{self._anomaly_frames} ({self.safety.rate_anomaly_factor:g}× what the drives send): "
                "a babbling node? reads per cycle stay bounded"
            )
        return None

    # -- 2. the measurement ---------------------------------------------------------------

    def measured(
        self,
        q: Sequence[float],
        dq: Sequence[float],
        received: Sequence[bool],
        q_previous: Sequence[float],
        periods: Sequence[int],
        tau_applied: Sequence[float],
    ) -> Violation | None:
        """Measurement checks.

        Parameters
        ----------
        q, dq
            Measured angles [rad] and the velocity estimate [rad/s] of this cycle.
        received
            Per joint: its frame arrived this cycle.
        q_previous
            Per joint, the angle of its previous received frame [rad].
        periods
            Per joint, the periods since that frame (for the jump check).
        tau_applied
            The torque sent last cycle, in force while these angles were latched [N·m].
        """
        q_min, q_max = self._q_min, self._q_max
        for j in (0, 1):
            if not q_min[j] <= q[j] <= q_max[j]:
                return Violation(
                    StopKind.POSITION, j, f"joint {j + 1} at {q[j]:.4f} rad, outside [{q_min[j]:g}, {q_max[j]:g}] rad"
                )
        band = self._cos_band
        if band is not None and not band[0] <= math.cos(q[1]) <= band[1]:
            l1, l2 = self._arm.link_length_m
            radius = math.sqrt(max(0.0, l1 * l1 + l2 * l2 + 2 * l1 * l2 * math.cos(q[1])))
            limits = self.safety.workspace_radius_m
            assert limits is not None
            return Violation(
                StopKind.WORKSPACE,
                None,
                f"end effector {radius:.4f} m from the base, outside [{limits[0]:g}, {limits[1]:g}] m",
            )
        jump = self._jump
        for j in (0, 1):
            if received[j] and abs(q[j] - q_previous[j]) > jump[j] * periods[j]:
                return Violation(
                    StopKind.ENCODER_JUMP,
                    j,
                    f"joint {j + 1} moved {q[j] - q_previous[j]:+.4f} rad in "
                    f"{periods[j]} periods, more than {jump[j]:g} rad per period",
                )
        dq_max = self._dq_max
        for j in (0, 1):
            if not abs(dq[j]) <= dq_max[j]:
                return Violation(StopKind.VELOCITY, j, f"joint {j + 1} at {dq[j]:.3f} rad/s, limit {dq_max[j]:g} rad/s")
        return self._plausible(q, received, tau_applied)

    def _plausible(
        self, q: Sequence[float], received: Sequence[bool], tau_applied: Sequence[float]
    ) -> Violation | None:
        """An angle that stands still, to the last bit, for the whole window while a net torque
        above ``frozen_torque_nm`` acts on the joint: the encoder is frozen, the arm is not. (The
        angle is the count scaled: it stands still exactly when the count does.)"""
        net: Sequence[float] = tau_applied
        if self._gravity:
            g = self._arm.gravity((q[0], q[1]))
            net = (tau_applied[0] - g[0], tau_applied[1] - g[1])
        still, last, have, threshold = self._still, self._last_q, self._have_q, self._frozen_nm
        for j in (0, 1):
            if not received[j]:
                continue
            if have[j] and q[j] == last[j] and abs(net[j]) > threshold[j]:
                still[j] += 1
                if still[j] >= self._frozen_cycles:
                    return Violation(
                        StopKind.ENCODER_FROZEN,
                        j,
                        f"joint {j + 1}'s angle stood at {q[j]:.6f} rad for {still[j]} cycles under a net "
                        f"torque of {net[j]:+.2f} N·m (> {threshold[j]:g}): encoder frozen",
                    )
            else:
                still[j] = 0
            last[j], have[j] = q[j], True
        return None

    # -- 3. the command -------------------------------------------------------------------

    def command(
        self, demand: Sequence[float], tau: Sequence[float], previous: Sequence[float] | None
    ) -> Violation | None:
        """Checks of the torque about to be sent.

        Parameters
        ----------
        demand
            The law's torque [N·m] (finite: the loop checked).
        tau
            The torque after saturation, to be sent [N·m].
        previous
            The torque sent last cycle of this run [N·m]; None for the run's first command.
        """
        tau_max = self._tau_max
        if not self._saturate:
            for j in (0, 1):
                if abs(demand[j]) > tau_max[j]:
                    return Violation(
                        StopKind.TORQUE,
                        j,
                        f"joint {j + 1}: the law demands {demand[j]:.2f} N·m, limit {tau_max[j]:g} N·m",
                    )
        if previous is not None:
            step_max = self._step_max
            for j in (0, 1):
                if abs(tau[j] - previous[j]) > step_max[j]:
                    return Violation(
                        StopKind.TORQUE_RATE,
                        j,
                        f"joint {j + 1}: torque step {previous[j]:.2f} → {tau[j]:.2f} N·m in one period, "
                        f"limit {step_max[j]:g} N·m ({self.safety.torque_rate_limit_nm_per_s[j]:g} N·m/s)",
                    )
        return None

    @property
    def torque_limit_nm(self) -> tuple[float, float]:
        """The supervisor's torque limit per joint [N·m]."""
        return self._tau_max[0], self._tau_max[1]
