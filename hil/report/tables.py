"""Plain-text tables of recorded runs: the papers' tables, loop timing, cycle continuity.

Paper 000 (operational space): maximum, quadratic (RMS) error and variance of ‖x_d − x‖ [m].
Paper 001 (joint space): RMS error per joint over the run and in steady state (t ≥ 5 s) [deg].
Each run's row is followed by the controller's own figures when the recording has them, and
the last column says whether they agree.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

from hil.recording.reader import Recording
from hil.report.runs import RunReport
from hil.sim.paper_figures import PAPER
from hil.trajectories.base import OPERATIONAL


def _num(value: Any, fmt: str) -> str:
    if value is None or isinstance(value, bool):
        return "—"
    if isinstance(value, float) and math.isnan(value):
        return "—"
    return format(value, fmt)


def _pair(values: Any, fmt: str) -> str:
    if not isinstance(values, (list, tuple)):
        return "—"
    return "/".join(_num(v, fmt) for v in values)


def _at(values: Any, index: int) -> Any:
    return values[index] if isinstance(values, (list, tuple)) and len(values) > index else None


def check_text(report: RunReport) -> str:
    """The check column: how the figures compare with the controller's own."""
    if report.controller_result is None:
        return "no controller result"
    if report.result is None:
        return "no figures"
    if not report.differences:
        return f"= controller ({len(report.equal)} figures)"
    state = "DIFFERS" if report.complete else "differs (incomplete)"
    return f"{state}: {', '.join(d.key for d in report.differences)}"


def _label_width(reports: Sequence[RunReport]) -> int:
    return max([len(r.label) for r in reports] + [20]) + 2


def operational_table(reports: Sequence[RunReport]) -> list[str]:
    """Paper 000's figures of the operational-space runs."""
    runs = [r for r in reports if r.space == OPERATIONAL]
    if not runs:
        return []
    w = _label_width(runs)
    lines = [
        "paper 000 (operational space): ‖x_d − x‖ over the trajectory",
        f"{'run':<{w}}{'controller':<16}{'samples':>8}{'max err m':>12}{'rms err m':>12}{'var m²':>11}"
        f"{'peak τ N·m':>14}{'sat %':>7}  check",
    ]

    def row(label: str, controller: str, samples: str, r: dict[str, Any], check: str) -> str:
        sat = r.get("saturated_fraction")
        return (
            f"{label:<{w}}{controller:<16}{samples:>8}{_num(r.get('max_error_m'), '.4e'):>12}"
            f"{_num(r.get('rms_error_m'), '.4e'):>12}{_num(r.get('var_error_m2'), '.3e'):>11}"
            f"{_pair(r.get('peak_torque_nm'), '.2f'):>14}{_num(None if sat is None else 100 * sat, '.1f'):>7}  {check}"
        )

    for report in runs:
        result = report.result or {}
        lines.append(
            row(report.label, report.controller or "?", str(len(report.lateness_ns)), result, check_text(report))
        )
        if report.controller_result is not None:
            theirs = report.controller_result
            lines.append(row("  controller's result", "", _num(theirs.get("cycles"), "d"), theirs, ""))
    lines += _paper_lines(runs)
    return lines


def joint_table(reports: Sequence[RunReport]) -> list[str]:
    """Paper 001's figures of the joint-space runs."""
    runs = [r for r in reports if r.space is not None and r.space != OPERATIONAL]
    if not runs:
        return []
    w = _label_width(runs)
    lines = [
        "paper 001 (joint space): RMS joint error q̃ = q_d − q [deg], overall and steady state (t ≥ 5 s)",
        f"{'run':<{w}}{'controller':<16}{'samples':>8}{'q̃1 deg':>10}{'q̃1 ss':>10}{'q̃2 deg':>10}{'q̃2 ss':>10}"
        f"{'peak τ N·m':>14}{'sat %':>7}  check",
    ]

    def row(label: str, controller: str, samples: str, r: dict[str, Any], check: str) -> str:
        rms, ss = r.get("rms_joint_error_deg"), r.get("rms_joint_error_ss_deg")
        sat = r.get("saturated_fraction")
        return (
            f"{label:<{w}}{controller:<16}{samples:>8}{_num(_at(rms, 0), '.4f'):>10}{_num(_at(ss, 0), '.4f'):>10}"
            f"{_num(_at(rms, 1), '.4f'):>10}{_num(_at(ss, 1), '.4f'):>10}"
            f"{_pair(r.get('peak_torque_nm'), '.2f'):>14}{_num(None if sat is None else 100 * sat, '.1f'):>7}  {check}"
        )

    for report in runs:
        lines.append(
            row(
                report.label,
                report.controller or "?",
                str(len(report.lateness_ns)),
                report.result or {},
                check_text(report),
            )
        )
        if report.controller_result is not None:
            theirs = report.controller_result
            lines.append(row("  controller's result", "", _num(theirs.get("cycles"), "d"), theirs, ""))
    lines += _paper_lines(runs)
    return lines


def _paper_lines(runs: Sequence[RunReport]) -> list[str]:
    lines = []
    for name in dict.fromkeys(r.controller for r in runs if r.controller in PAPER):
        assert name is not None
        paper = PAPER[name]
        if "max_error_m" in paper:
            lines.append(
                f"  paper 000, {name}: simulated max error {_num(paper['max_error_m'], '.1e')} m (Sec. 6.2); "
                f"experimental rms {_num(paper.get('exp_rms_error_m'), '.2e')} m, "
                f"variance {_num(paper.get('exp_var_error_m2'), '.2e')} m² (Sec. 7, with encoder noise)"
            )
        else:
            lines.append(
                f"  paper 001 Table 2, {name}: q̃ {_pair(paper.get('rms_joint_error_deg'), '.4f')} deg, "
                f"steady state {_pair(paper.get('rms_joint_error_ss_deg'), '.4f')} deg"
            )
    return lines


def timing_table(reports: Sequence[RunReport]) -> list[str]:
    """Loop timing of the trajectory phase: lateness, compute time, SYNC-to-command latency."""
    runs = [r for r in reports if r.result is not None]
    if not runs:
        return []
    w = _label_width(runs)
    lines = [
        "loop timing over the trajectory [µs] (deadline miss: lateness + latency > period)",
        f"{'run':<{w}}{'timing':<10}{'cycles':>7}"
        + "".join(
            f"{head:>9}" for head in ("late p50", "p99", "max", "comp p50", "p99", "max", "lat p50", "p99", "max")
        )
        + f"{'misses':>8}",
    ]

    def row(label: str, r: dict[str, Any]) -> str:
        values = "".join(
            f"{_num(r.get(f'{name}_us_{stat}'), '.1f'):>9}"
            for name in ("lateness", "compute", "latency")
            for stat in ("p50", "p99", "max")
        )
        return (
            f"{label:<{w}}{str(r.get('timing') or '?'):<10}{_num(r.get('cycles'), 'd'):>7}{values}"
            f"{_num(r.get('deadline_misses'), 'd'):>8}"
        )

    for report in runs:
        assert report.result is not None
        lines.append(row(report.label, report.result))
        if report.controller_result is not None and "lateness_us_p50" in report.controller_result:
            lines.append(row("  controller's result", report.controller_result))
    return lines


def continuity_table(reports: Sequence[RunReport]) -> list[str]:
    """State samples per run against the cycles the controller ran."""
    if not reports:
        return []
    w = _label_width(reports)
    lines = [
        "cycle continuity (state samples)",
        f"{'run':<{w}}{'samples':>8}{'trajectory':>11}{'expected':>9}{'hold':>7}{'gaps':>6}{'missing':>8}"
        f"{'out of order':>13}  complete",
    ]
    for report in reports:
        c = report.continuity or {}
        expected = report.controller_result.get("cycles") if report.controller_result else None
        lines.append(
            f"{report.label:<{w}}{_num(c.get('samples'), 'd'):>8}{_num(c.get('trajectory_samples'), 'd'):>11}"
            f"{_num(expected, 'd'):>9}{_num(c.get('hold_samples'), 'd'):>7}{_num(c.get('gaps'), 'd'):>6}"
            f"{_num(c.get('missing'), 'd'):>8}{_num(c.get('out_of_order'), 'd'):>13}  "
            f"{'yes' if report.complete else 'no'}"
        )
    return lines


def recording_lines(recording: Recording) -> list[str]:
    """What a file is: closed or cut, what it holds, what it lacks."""
    counts = ", ".join(f"{topic} {n}" for topic, n in sorted(recording.message_counts.items())) or "no messages"
    info = recording.metadata.get("recording", {})
    rig = info.get("rig", "?")
    started = info.get("started_utc", "?")
    state = "closed properly" if recording.closed else "NOT closed properly (partial)"
    lines = [f"{recording.path}: {state}; rig {rig}, started {started}; {counts}"]
    lines += [f"  missing: {text}" for text in recording.missing]
    return lines


def run_notes(reports: Sequence[RunReport]) -> list[str]:
    """Per run: its differences from the controller's result, what it lacks, how it was computed."""
    lines = []
    for report in reports:
        head = (
            f"{report.label}: {report.robot or '?'} / {report.controller or '?'} / {report.trajectory or '?'}, "
            f"{report.space or '?'} space, period {_num(report.period_s, 'g')} s, {report.timing or '?'}"
        )
        lines.append(head)
        for difference in report.differences:
            lines.append(
                f"  {'DIFFERS' if report.complete else 'differs'}: {difference.key}: recorded "
                f"{difference.recorded!r}, controller {difference.controller!r}"
            )
        lines += [f"  missing: {text}" for text in report.missing]
        lines += [f"  note: {text}" for text in report.notes]
    return lines


def render(recordings: Sequence[Recording], reports: Sequence[RunReport]) -> str:
    """The whole text report."""
    blocks: list[list[str]] = [[line for recording in recordings for line in recording_lines(recording)]]
    for table in (
        operational_table(reports),
        joint_table(reports),
        timing_table(reports),
        continuity_table(reports),
        run_notes(reports),
    ):
        if table:
            blocks.append(table)
    if not reports:
        blocks.append(["no runs in the recording: no figures"])
    return "\n\n".join("\n".join(block) for block in blocks)
