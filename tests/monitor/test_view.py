"""The monitor's view and model, printed to a ``Console(file=StringIO())``: no terminal, no Zenoh."""

from __future__ import annotations

import math
import re
from io import StringIO
from typing import Any

import pytest
from rich.console import Console

from hil.monitor.model import CycleCounter, MonitorState
from hil.monitor.view import WIDE, error_space, render
from hil.telemetry import messages

NAN2 = (math.nan, math.nan)


def sample(cycle: int, run: int = 1, operational: bool = True, **fields: Any) -> dict[str, Any]:
    """A decoded state sample with round numbers."""
    s: dict[str, Any] = dict(
        run=run,
        cycle=cycle,
        phase=0,
        t_s=cycle * 1e-3,
        stamp_ns=0,
        lateness_ns=31_000,
        compute_ns=14_000,
        latency_ns=123_000,
        q_rad=(math.pi / 4, -math.pi / 2),
        dq_rad_s=(0.1, -0.2),
        q_d_rad=NAN2 if operational else (0.8, -1.5),
        x_m=(0.3, 0.2),
        x_d_m=(0.3, 0.2) if operational else NAN2,
        error=(0.0012, -0.0005),
        tau_nm=(1.25, -0.5),
        current_a=(0.375, -0.125),
        saturated=(False, False),
    )
    s.update(fields)
    return s


STATUS = {
    "rig": "scara",
    "mode": "running",
    "holding": False,
    "controller": "pd-mbt",
    "space": "operational",
    "trajectory": "bertol-wave",
    "run": 1,
    "cycle": 0,
    "t_s": 0.0,
    "end_of_run": "hold",
    "timing": "realtime",
    "stop_reason": None,
    "drives": [
        {"node": 1, "joint": "shoulder", "state": "enabled", "fault": "none", "current_a": 0.375, "seen": True},
        {"node": 2, "joint": "elbow", "state": "fault", "fault": "overcurrent", "current_a": None, "seen": True},
    ],
    "bad_frames": {"crc": 7, "dlc": 0},
    "encoder_misses": [0, 4],
    "stamp_ns": 1,
}

STATS = {
    "window_s": 1.0,
    "cycles": 1000,
    "lateness_us_p50": 12.0,
    "lateness_us_p99": 81.0,
    "lateness_us_max": 250.0,
    "compute_us_p50": 15.0,
    "compute_us_max": 41.0,
    "deadline_misses": 3,
    "bus_load_fraction": 0.234,
    "bus_frames_per_s": 3000.0,
    "telemetry_published": 1000,
    "telemetry_dropped": 2,
    "telemetry_dropped_total": 9,
    "stamp_ns": 1,
}


def text_of(model: MonitorState, now_s: float = 10.0, width: int = 100) -> str:
    """The view as plain text; narrower than WIDE, so the panels are stacked one per line."""
    console = Console(file=StringIO(), width=width, color_system=None, force_terminal=False)
    console.print(render(model, now_s))
    return console.file.getvalue()  # type: ignore[attr-defined, no-any-return]


def row(text: str, first: str, after: str = "") -> list[str]:
    """The cells of the first line of ``text`` that starts with ``first`` (split on 2+ spaces),
    below the first line that holds ``after``."""
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if after in line)
    for line in lines[start:]:
        if line.strip().startswith(first):
            return re.split(r"\s{2,}", line.strip())
    raise AssertionError(f"no line starting with {first!r} in\n{text}")


@pytest.fixture
def model() -> MonitorState:
    m = MonitorState("scara", started_at_s=0.0)
    m.set_status(STATUS, 9.5)
    m.set_stats(STATS, 9.0)
    m.begin_window(9.8)
    m.begin_window(10.0)
    for k in range(200):
        m.add_sample(sample(1000 + k, error=(0.001 * (k % 3), -0.0005), saturated=(k % 10 == 0, False)), 10.0)
    m.add_event(messages.event("mode", "running bertol-wave [run 1]", 12_345_678_901_234))
    m.add_event(messages.event("fault", "elbow overcurrent", 12_346_000_000_000, level="error"))
    m.set_alive("controller", True)
    m.set_alive("emulator", True)
    m.set_alive("emulator", False)
    m.add_refresh(1.5)
    m.add_refresh(2.5)
    return m


def test_header_shows_mode_controller_trajectory_run_and_time(model):
    text = text_of(model)
    assert "rig scara" in text and "RUNNING" in text
    assert "controller pd-mbt (operational)" in text and "trajectory bertol-wave" in text
    assert "run 1   cycle 1199   t 1.199 s   phase trajectory" in text  # from the latest sample
    assert "status 0.5 s ago" in text


def test_joints_show_angle_in_degrees_torque_current_and_saturation_count(model):
    text = text_of(model)
    assert row(text, "shoulder    ")[:6] == ["shoulder", "45.00", "5.7", "1.250", "0.375", "no (20/200)"]
    assert row(text, "elbow    ")[:6] == ["elbow", "-90.00", "-11.5", "-0.500", "-0.125", "no (0/200)"]


def test_operational_error_in_mm_with_max_and_rms_over_the_window(model):
    text = text_of(model)
    assert "tracking error [mm]" in text and "max |e| 0.20 s" in text
    # the latest sample (k = 199) has error x = 1 mm; over the window x is 0, 1, 2 mm in turn
    rms_x = math.sqrt((67 * 0**2 + 67 * 1**2 + 66 * 2**2) / 200)  # k % 3 over k = 0..199
    assert row(text, "x ", after="tracking error") == ["x", "1.000", "2.000", f"{rms_x:.3f}"]
    assert row(text, "y ", after="tracking error") == ["y", "-0.500", "0.500", "0.500"]


def test_joint_space_error_in_degrees_per_joint():
    m = MonitorState("scara")
    m.begin_window(0.0)
    m.add_sample(sample(0, operational=False, error=(math.radians(0.5), math.radians(-2.0))), 0.0)
    text = text_of(m)
    assert "tracking error [deg]" in text
    assert row(text, "joint 1 ", after="tracking error") == ["joint 1", "0.500", "0.500", "0.500"]
    assert row(text, "joint 2 ", after="tracking error") == ["joint 2", "-2.000", "2.000", "2.000"]


@pytest.mark.parametrize(
    ("q_d", "x_d", "space", "expected"),
    [
        (NAN2, (0.3, 0.2), None, "operational"),
        ((0.1, 0.2), NAN2, None, "joint"),
        (NAN2, NAN2, "joint", "joint"),
        ((0.1, 0.2), (0.3, 0.2), "operational", "operational"),
        (NAN2, NAN2, None, None),
    ],
)
def test_error_space_from_the_nan_reference_else_the_status(q_d, x_d, space, expected):
    status = {"space": space} if space else None
    assert error_space(sample(0, q_d_rad=q_d, x_d_m=x_d), status) == expected


def test_saturation_now_is_marked(model):
    model.add_sample(sample(1200, saturated=(False, True)), 10.0)
    assert row(text_of(model), "elbow    ")[-1] == "YES (1/201)"


def test_loop_timing_from_stats_and_the_latest_sample(model):
    text = text_of(model)
    assert "loop timing (stats 1.0 s ago)" in text
    assert row(text, "lateness p50/p99/max") == ["lateness p50/p99/max", "12 / 81 / 250", "µs"]
    assert row(text, "compute p50/max") == ["compute p50/max", "15 / 41", "µs"]
    assert row(text, "deadline misses") == ["deadline misses", "3"]
    assert row(text, "bus load") == ["bus load", "23.4 % (3000 frames/s)"]
    assert row(text, "telemetry dropped") == ["telemetry dropped", "2 (total 9)"]
    assert row(text, "last cycle latency") == ["last cycle latency", "123", "µs"]
    assert row(text, "last cycle lateness") == ["last cycle lateness", "31", "µs"]


def test_drives_faults_bad_frames_and_encoder_misses(model):
    text = text_of(model)
    assert row(text, "1  shoulder")[:5] == ["1", "shoulder", "enabled", "none", "0.375"]
    assert row(text, "2  elbow")[:5] == ["2", "elbow", "fault", "overcurrent", "—"]
    assert "bad frames: crc 7\n" in text and "encoder misses: 0 / 4" in text
    model.set_status({**STATUS, "bad_frames": {"crc": 0, "dlc": 0}}, 10.0)
    assert "bad frames: 0\n" in text_of(model)


def test_alive_dead_and_never_seen_processes(model):
    text = text_of(model)
    assert "controller alive" in text and "emulator DEAD" in text and "recorder not seen" in text
    model.set_alive("controller", False)
    model.set_alive("emulator", True)
    text = text_of(model)
    assert "controller DEAD" in text and "emulator alive" in text


def test_last_events_with_level_and_brackets_kept(model):
    text = text_of(model)
    assert row(text, "12345.679") == ["12345.679", "INFO", "mode", "running bertol-wave [run 1]"]
    assert row(text, "12346.000") == ["12346.000", "ERROR", "fault", "elbow overcurrent"]


def test_footer_counts_samples_rate_gaps_and_refresh_time(model):
    text = text_of(model, now_s=10.0)
    assert "received 200 samples (1000/s)" in text and "gaps 0 (0 missing, 0 backwards)" in text
    assert "frame 2, 0.2 Hz, drain+render 2.0 ms median, 2.5 ms max" in text


@pytest.mark.parametrize("width", [80, WIDE - 1, WIDE, 200])
def test_every_part_is_there_at_any_width(model, width):
    text = text_of(model, width=width)
    for part in (
        "RUNNING",
        "joints (latest sample)",
        "tracking error [mm]",
        "loop timing",
        "drives (status)",
        "emulator DEAD",
        "elbow overcurrent",
        "received 200 samples",
    ):
        assert part in text, (width, part)
    assert max(len(line) for line in text.splitlines()) <= width


def test_an_empty_model_renders_placeholders():
    text = text_of(MonitorState("cicese"), now_s=1.0)
    assert "NO STATUS" in text and "no status yet" in text and "loop timing (stats none yet)" in text
    assert "controller not seen" in text and "none yet" in text and "received 0 samples" in text


def test_counter_counts_gaps_missing_and_backwards():
    c = CycleCounter()
    for run, cycle in [(1, 0), (1, 1), (1, 2), (1, 5), (1, 6), (1, 6), (1, 9), (2, 0), (2, 1), (1, 0)]:
        c.add(run, cycle)
    assert (c.received, c.gaps, c.missing, c.backwards) == (10, 2, 4, 1)
    assert (c.run, c.last_cycle) == (1, 0)
