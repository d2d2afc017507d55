"""The monitor's picture of a rig, as a rich renderable: pure, so tests print it to a
``Console(file=StringIO())``.

What it shows, top to bottom:

- mode, controller (and its space), trajectory, timing, run, cycle, trajectory time, phase,
  the stop reason and the age of the last status;
- per joint: angle, velocity, torque, current and saturation (the latest sample, and how
  many samples of the last refresh saturated);
- the tracking error, now and over the last refresh (max and rms): x and y in mm for
  operational-space laws, per joint in degrees for joint-space laws (the error's space is read
  from the sample: a law leaves the other space's reference NaN);
- loop timing from ``stats`` (lateness, compute, deadline misses, bus load, telemetry drops)
  and the latest sample's own timing;
- the drives (state, fault, current), bad-frame counters (the kinds that are not 0) and
  encoder misses from ``status``;
- which processes hold a liveliness token (alive / DEAD / not seen);
- the last few events;
- what the monitor received: samples, rate, gaps by cycle index, undecodable payloads, and
  its own refresh rate and drain+render time.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Iterable, Sequence
from typing import Any

from rich.console import Console, ConsoleOptions, Group, RenderableType, RenderResult
from rich.table import Table
from rich.text import Text

from hil.monitor.model import MonitorState
from hil.telemetry.messages import LEVELS
from hil.telemetry.state import PHASES

#: Shown for a value that is missing, null or NaN.
NONE = "—"

_MODE_STYLES = {
    "idle": "bold",
    "running": "bold green",
    "stopping": "bold yellow",
    "fault": "bold red",
    "estop": "bold white on red",
}
_LEVEL_NAMES = {number: name.upper() for name, number in LEVELS.items()}
_LEVEL_STYLES = {"WARNING": "yellow", "ERROR": "red", "FATAL": "bold red"}

RAD_TO_DEG = 180.0 / math.pi
M_TO_MM = 1000.0


#: Narrower than this, the panels are stacked instead of side by side [columns].
WIDE = 110


def render(model: MonitorState, now_s: float) -> RenderableType:
    """The whole view: two panels side by side on a terminal at least :data:`WIDE` columns
    wide, else one above the other.

    Parameters
    ----------
    model
        What the monitor knows.
    now_s
        The monitor's monotonic clock now [s] (for ages and rates).
    """
    return _View(model, now_s)


class _View:
    """Chooses the layout from the width it is rendered at."""

    def __init__(self, model: MonitorState, now_s: float) -> None:
        self.model, self.now_s = model, now_s

    def __rich_console__(self, console: Console, options: ConsoleOptions) -> RenderResult:
        model = self.model
        left: list[RenderableType] = [joints_table(model), error_table(model)]
        right: list[RenderableType] = [timing_table(model, self.now_s)]
        bottom_left: list[RenderableType] = [drives_view(model)]
        bottom_right: list[RenderableType] = [alive_line(model), events_table(model)]
        parts: list[RenderableType] = [header(model, self.now_s)]
        if options.max_width >= WIDE:
            for a, b in ((left, right), (bottom_left, bottom_right)):
                grid = Table.grid(padding=(0, 3))
                grid.add_row(Group(*a), Group(*b))
                parts.append(grid)
        else:
            parts += left + right + bottom_left + bottom_right
        parts.append(footer(model, self.now_s))
        yield Group(*parts)


def _cells(*values: str | Text) -> list[Text]:
    """Cells as Text: a plain string is never read as rich markup (``[deg]`` is a unit)."""
    return [v if isinstance(v, Text) else Text(v) for v in values]


def _table(title: str, columns: Sequence[str], right: Iterable[str] = (), show_header: bool = True) -> Table:
    """A borderless table whose title and headers are plain text."""
    table = Table(
        title=Text(title, style="bold italic"),
        title_justify="left",
        box=None,
        header_style="bold",
        show_header=show_header,
    )
    right = set(right)
    for name in columns:
        table.add_column(Text(name), justify="right" if name in right else "left")
    return table


def _number(value: Any, fmt: str = ".3f", scale: float = 1.0) -> str:
    """``value * scale`` formatted, or :data:`NONE` when it is missing or not finite."""
    if value is None or isinstance(value, bool) or not isinstance(value, (int, float)):
        return NONE
    if not math.isfinite(value):
        return NONE
    return format(value * scale, fmt)


def _text(value: Any) -> str:
    return NONE if value is None or value == "" else str(value)


def header(model: MonitorState, now_s: float) -> Text:
    """Two lines: what the rig is doing and where in its run it is."""
    status = model.status or {}
    sample = model.latest or {}
    text = Text()
    text.append("hil monitor", style="bold")
    text.append(f"  rig {model.rig}   ")
    mode = str(status.get("mode", "no status"))
    label = mode.upper() + (" (holding)" if status.get("holding") else "")
    text.append(label, style=_MODE_STYLES.get(mode, "dim"))
    space = f" ({status['space']})" if status.get("space") else ""
    text.append(
        f"   controller {_text(status.get('controller'))}{space}"
        f"   trajectory {_text(status.get('trajectory'))}   timing {_text(status.get('timing'))}\n"
    )
    run = sample.get("run", status.get("run"))
    cycle = sample.get("cycle", status.get("cycle"))
    t_s = sample.get("t_s", status.get("t_s"))
    phase = PHASES.get(sample["phase"], str(sample["phase"])) if "phase" in sample else NONE
    text.append(f"run {_text(run)}   cycle {_text(cycle)}   t {_number(t_s)} s   phase {phase}")
    if status.get("stop_reason"):
        text.append(f"   stop reason: {status['stop_reason']}", style="yellow")
    if model.status_at_s is None:
        text.append("   no status yet", style="dim")
    else:
        text.append(f"   status {now_s - model.status_at_s:.1f} s ago", style="dim")
    return text


def joint_names(model: MonitorState) -> list[str]:
    """The joints' names from the status's drives, else ``joint 1``, ``joint 2``."""
    drives = (model.status or {}).get("drives") or []
    names = [str(d.get("joint")) for d in drives if isinstance(d, dict) and d.get("joint")]
    return names if len(names) == 2 else ["joint 1", "joint 2"]


def joints_table(model: MonitorState) -> Table:
    """Angle, velocity, torque, current and saturation of each joint (latest sample)."""
    columns = ("joint", "q [deg]", "dq [deg/s]", "τ [N·m]", "i [A]", "saturated")
    table = _table("joints (latest sample)", columns, right=columns[1:])
    sample = model.latest
    for j, name in enumerate(joint_names(model)):
        if sample is None:
            table.add_row(*_cells(name, NONE, NONE, NONE, NONE, NONE))
            continue
        n_sat = sum(1 for s in model.window if s["saturated"][j])
        now = bool(sample["saturated"][j])
        saturated = Text(f"{'YES' if now else 'no'} ({n_sat}/{len(model.window)})", style="bold red" if now else "")
        table.add_row(
            *_cells(
                name,
                _number(sample["q_rad"][j], ".2f", RAD_TO_DEG),
                _number(sample["dq_rad_s"][j], ".1f", RAD_TO_DEG),
                _number(sample["tau_nm"][j], ".3f"),
                _number(sample["current_a"][j], ".3f"),
                saturated,
            )
        )
    return table


def error_space(sample: dict[str, Any], status: dict[str, Any] | None) -> str | None:
    """``operational`` or ``joint``: the space of the sample's ``error``.

    An operational-space law leaves ``q_d_rad`` NaN, a joint-space law ``x_d_m``; when neither
    or both are NaN the status's ``space`` decides.
    """
    q_d_nan = all(not math.isfinite(v) for v in sample["q_d_rad"])
    x_d_nan = all(not math.isfinite(v) for v in sample["x_d_m"])
    if q_d_nan and not x_d_nan:
        return "operational"
    if x_d_nan and not q_d_nan:
        return "joint"
    space = (status or {}).get("space")
    return str(space) if space in ("operational", "joint") else None


def _finite(values: Iterable[float]) -> list[float]:
    return [v for v in values if math.isfinite(v)]


def error_table(model: MonitorState) -> Table:
    """The tracking error now, and its max |·| and rms over the last refresh."""
    sample = model.latest
    space = error_space(sample, model.status) if sample is not None else None
    if space == "operational":
        names, unit, scale = ["x", "y"], "mm", M_TO_MM
    elif space == "joint":
        names, unit, scale = joint_names(model), "deg", RAD_TO_DEG
    else:
        names, unit, scale = ["1", "2"], "m or rad", 1.0
    window = f"{model.window_s:.2f} s"
    columns = ("", "now", f"max |e| {window}", f"rms {window}")
    table = _table(f"tracking error [{unit}]", columns, right=columns[1:])
    for j, name in enumerate(names):
        if sample is None:
            table.add_row(*_cells(name, NONE, NONE, NONE))
            continue
        values = _finite(s["error"][j] for s in model.window)
        peak = max((abs(v) for v in values), default=math.nan)
        rms = math.sqrt(sum(v * v for v in values) / len(values)) if values else math.nan
        table.add_row(
            *_cells(
                name, _number(sample["error"][j], ".3f", scale), _number(peak, ".3f", scale), _number(rms, ".3f", scale)
            )
        )
    return table


def timing_table(model: MonitorState, now_s: float) -> Table:
    """Loop timing, bus load and telemetry drops from ``stats`` (and its age at ``now_s`` [s]);
    the latest sample's own timing."""
    stats = model.stats or {}
    sample = model.latest or {}

    def joined(keys: Sequence[str]) -> str:
        return " / ".join(_number(stats.get(k), ".0f") for k in keys)

    misses = stats.get("deadline_misses")
    dropped = stats.get("telemetry_dropped")
    rows: list[tuple[str, str | Text, str]] = [
        ("lateness p50/p99/max", joined(("lateness_us_p50", "lateness_us_p99", "lateness_us_max")), "µs"),
        ("compute p50/max", joined(("compute_us_p50", "compute_us_max")), "µs"),
        ("deadline misses", Text(_number(misses, ".0f"), style="bold red" if misses else ""), ""),
        ("cycles in window", f"{_number(stats.get('cycles'), '.0f')} in {_number(stats.get('window_s'), '.1f')}", "s"),
        (
            "bus load",
            f"{_number(stats.get('bus_load_fraction'), '.1f', 100.0)} % "
            f"({_number(stats.get('bus_frames_per_s'), '.0f')} frames/s)",
            "",
        ),
        ("telemetry published", _number(stats.get("telemetry_published"), ".0f"), ""),
        (
            "telemetry dropped",
            Text(
                f"{_number(dropped, '.0f')} (total {_number(stats.get('telemetry_dropped_total'), '.0f')})",
                style="bold red" if dropped else "",
            ),
            "",
        ),
        ("last cycle lateness", _number(sample.get("lateness_ns"), ".0f", 1e-3), "µs"),
        ("last cycle compute", _number(sample.get("compute_ns"), ".0f", 1e-3), "µs"),
        ("last cycle latency", _number(sample.get("latency_ns"), ".0f", 1e-3), "µs"),
    ]
    age = f"{now_s - model.stats_at_s:.1f} s ago" if model.stats_at_s is not None else "none yet"
    table = _table(f"loop timing (stats {age})", ("what", "value", "unit"), right=("value",), show_header=False)
    for row in rows:
        table.add_row(*_cells(*row))
    return table


def drives_view(model: MonitorState) -> RenderableType:
    """The drives' state, fault and current; bad-frame counters; encoder misses."""
    status = model.status or {}
    table = _table("drives (status)", ("node", "joint", "state", "fault", "i [A]", "seen"), right=("node", "i [A]"))
    for drive in status.get("drives") or []:
        if not isinstance(drive, dict):
            continue
        fault = _text(drive.get("fault"))
        bad = fault not in (NONE, "none", "ok")
        table.add_row(
            *_cells(
                _text(drive.get("node")),
                _text(drive.get("joint")),
                _text(drive.get("state")),
                Text(fault, style="bold red" if bad else ""),
                _number(drive.get("current_a"), ".3f"),
                "yes" if drive.get("seen") else Text("no", style="yellow"),
            )
        )
    bad_frames = status.get("bad_frames")
    if isinstance(bad_frames, dict):
        counted = {kind: n for kind, n in sorted(bad_frames.items()) if isinstance(n, int) and n}
        counts = ", ".join(f"{kind} {n}" for kind, n in counted.items())
        frames = Text(f"bad frames: {counts}", style="yellow") if counted else Text("bad frames: 0")
    else:
        frames = Text(f"bad frames: {NONE}")
    misses = status.get("encoder_misses")
    encoder = Text("encoder misses: " + (" / ".join(str(m) for m in misses) if isinstance(misses, list) else NONE))
    return Group(table, frames, encoder)


def alive_line(model: MonitorState) -> Text:
    """Each process with its liveliness: ``alive``, ``DEAD`` (its token went away), ``not seen``."""
    text = Text("alive: ", style="bold")
    for i, (process, alive) in enumerate(sorted(model.alive.items(), key=_process_order)):
        if i:
            text.append("   ")
        if alive is None:
            text.append(f"{process} not seen", style="dim")
        elif alive:
            text.append(f"{process} alive", style="green")
        else:
            text.append(f"{process} DEAD", style="bold red")
    return text


def _process_order(item: tuple[str, bool | None]) -> tuple[int, str]:
    order = ("controller", "emulator", "recorder")
    return (order.index(item[0]) if item[0] in order else len(order), item[0])


def event_time_s(event: dict[str, Any]) -> float | None:
    """An event's ``timestamp`` (``{sec, nsec}``) in seconds, or None."""
    stamp = event.get("timestamp")
    if not isinstance(stamp, dict):
        return None
    sec, nsec = stamp.get("sec"), stamp.get("nsec")
    if not isinstance(sec, int) or not isinstance(nsec, int):
        return None
    return sec + nsec * 1e-9


def events_table(model: MonitorState) -> Table:
    """The last events, oldest first."""
    table = _table("events", ("t [s]", "level", "kind", "message"), right=("t [s]",))
    for event in model.events:
        raw = event.get("level")
        level = _LEVEL_NAMES.get(raw, str(raw)) if isinstance(raw, int) else _text(raw)
        table.add_row(
            *_cells(
                _number(event_time_s(event), ".3f"),
                Text(level, style=_LEVEL_STYLES.get(level, "")),
                _text(event.get("kind")),
                _text(event.get("message")),
            )
        )
    if not model.events:
        table.add_row(*_cells(NONE, "", "", "none yet"))
    return table


def _median(values: Sequence[float]) -> float:
    return statistics.median(values) if values else math.nan


def footer(model: MonitorState, now_s: float) -> Text:
    """What the monitor received and how fast it draws."""
    counter = model.counter
    rate = len(model.window) / model.window_s if model.window_s > 0 else math.nan
    elapsed = now_s - model.started_at_s
    fps = model.frames / elapsed if elapsed > 0 else math.nan
    text = Text()
    text.append(f"received {counter.received} samples ({_number(rate, '.0f')}/s)   ")
    text.append(
        f"gaps {counter.gaps} ({counter.missing} missing, {counter.backwards} backwards)",
        style="bold red" if counter.gaps or counter.backwards else "",
    )
    text.append(f"   undecodable {model.undecodable}", style="bold red" if model.undecodable else "")
    refresh = list(model.refresh_ms)
    text.append(
        f"\nview: frame {model.frames}, {_number(fps, '.1f')} Hz, drain+render "
        f"{_number(_median(refresh), '.1f')} ms median, {_number(max(refresh, default=math.nan), '.1f')} ms max",
        style="dim",
    )
    return text
