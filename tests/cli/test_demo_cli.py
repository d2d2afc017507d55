"""``hil demo`` on a host without vcan0: emulator and controller in this process over
python-can's virtual bus, said once on stderr, with the result as a table or one JSON object."""

from __future__ import annotations

import json
import math
import sys

import pytest

from drivers.transport import CREATE_VCAN0, socketcan_available
from hil.cli.demo import emulator_command, main
from hil.cli.emulate import build_parser as emulate_parser
from hil.loop.session import plan_run, resolve_rig
from hil.loop.timing import TIMING_KEYS
from hil.run.metrics import RESULT_KEYS

pytestmark = pytest.mark.skipif(socketcan_available("vcan0"), reason="this host has vcan0: the demo runs two processes")

IN_PROCESS = (
    f"hil demo: no vcan0 on this host ({CREATE_VCAN0} would create one): "
    "emulator and controller run in this process over python-can's virtual bus"
)

OPERATIONAL_KEYS = ("max_error_m", "rms_error_m", "var_error_m2")


def demo_json(capsys, *argv: str) -> dict:
    """Run ``hil demo ARGV --json --no-record``; checks exit 0, the one stderr line and one JSON line."""
    assert main([*argv, "--json", "--no-record"]) == 0
    captured = capsys.readouterr()
    assert captured.err.splitlines() == [IN_PROCESS]
    lines = captured.out.splitlines()
    assert len(lines) == 1
    return json.loads(lines[0])


def is_machine_key(key: str) -> bool:
    """Keys that measure the host (wall clock, CPU time, memory), not the run."""
    return key in ("wall_s", "compute_us_median") or "_us_" in key or key.startswith(("deadline_", "rss_"))


def test_json_run_keys_counts_and_emulator_summary(capsys):
    result = demo_json(capsys, "--duration", "0.5")
    assert list(result)[: len(RESULT_KEYS)] == list(RESULT_KEYS)
    assert set(TIMING_KEYS) <= set(result)
    assert result["robot"] == "scara" and result["controller"] == "pd-fm-lowcost"  # the rig's default
    assert result["duration_s"] == 0.5 and result["period_s"] == 0.001
    assert result["timing"] == "lockstep" and result["cycles"] == 500
    assert result["can"] == "virtual:hil-in-process"
    assert result["stop_reason"] is None
    assert result["encoder_misses"] == [0, 0]
    assert sum(result["rejected_frames"].values()) == 0
    assert result["ideal_sensors"] is False
    assert result["counts_per_rad"] == pytest.approx([4096 * 100 / (2 * math.pi)] * 2)
    assert all(result[key] is not None for key in OPERATIONAL_KEYS)
    emulator = result["emulator"]
    assert emulator["syncs"] == 500 and emulator["timing"] == "lockstep"
    assert emulator["plant_time_s"] == pytest.approx(0.499)
    assert [d["state"] for d in emulator["drives"]] == ["disabled", "disabled"]
    assert [d["current_a"] for d in emulator["drives"]] == [0.0, 0.0]
    assert emulator["faults"] == [] and emulator["send_errors"] == 0


def test_table_form_prints_the_controller_row_and_the_loop_and_bus_lines(capsys):
    assert main(["--duration", "0.5", "--no-record"]) == 0
    captured = capsys.readouterr()
    assert captured.err.splitlines() == [IN_PROCESS]
    lines = captured.out.splitlines()
    assert any(line.startswith("pd-fm-lowcost ") for line in lines)
    loop = [line for line in lines if line.startswith("loop: ")]
    bus = [line for line in lines if line.startswith("bus: ")]
    assert len(loop) == 1 and loop[0].startswith("loop: lockstep, 500 cycles, wall ")
    assert len(bus) == 1 and bus[0].startswith(
        "bus: virtual:hil-in-process; encoder misses [0, 0]; rejected frames none"
    )
    assert "sensors: rig (65190, 65190 counts/rad, backward-difference)" in bus[0]


def test_another_controller_for_the_same_robot(capsys):
    result = demo_json(capsys, "--controller", "pd", "--duration", "0.3")
    assert result["controller"] == "pd" and result["cycles"] == 300
    assert result["stop_reason"] is None and result["emulator"]["syncs"] == 300


def test_cicese_rig_runs_its_default_law_in_joint_space(capsys):
    result = demo_json(capsys, "--rig", "cicese", "--duration", "0.5")
    assert result["robot"] == "cicese" and result["controller"] == "sfc-ff" and result["rig"] == "cicese"
    period_s = result["period_s"]
    assert result["cycles"] == round(0.5 / period_s) == result["emulator"]["syncs"]
    assert result["stop_reason"] is None and result["encoder_misses"] == [0, 0]
    rms = result["rms_joint_error_deg"]
    assert len(rms) == 2 and all(math.isfinite(v) and v >= 0 for v in rms)
    assert result["rms_joint_error_ss_deg"] is None  # the steady state begins at 5 s
    assert all(result[key] is None for key in OPERATIONAL_KEYS)


def test_ideal_sensors(capsys):
    result = demo_json(capsys, "--ideal-sensors", "--duration", "0.5")
    assert result["ideal_sensors"] is True
    assert result["counts_per_rad"] == pytest.approx([2.0**28] * 2, rel=1e-12)
    assert result["velocity_estimator"] == "bdf2" and result["velocity_cutoff_hz"] == 0.0
    assert result["stop_reason"] is None and result["cycles"] == 500


def test_two_json_runs_agree_on_everything_but_the_machine(capsys):
    first = demo_json(capsys, "--duration", "0.5")
    second = demo_json(capsys, "--duration", "0.5")
    assert list(first) == list(second)
    compared = [key for key in first if not is_machine_key(key)]
    assert {"max_error_m", "peak_torque_nm", "cycles", "emulator", "encoder_misses"} <= set(compared)
    machine = set(first) - set(compared)
    assert {"wall_s", "compute_us_median", "lateness_us_max", "deadline_misses"} <= machine
    for key in compared:
        if key == "emulator":
            strip = lambda summary: {k: v for k, v in summary.items() if not is_machine_key(k)}  # noqa: E731
            assert strip(first[key]) == strip(second[key])
        else:
            assert first[key] == second[key], key


@pytest.mark.parametrize(
    ("realtime", "ideal_sensors", "trajectory", "tail"),
    [
        (False, False, None, ["--lockstep", "--start", "on-trajectory"]),
        (True, False, None, ["--realtime", "--start", "on-trajectory"]),
        (False, True, None, ["--lockstep", "--start", "on-trajectory", "--ideal-sensors"]),
        (False, False, "bertol-wave", ["--lockstep", "--start", "on-trajectory", "--trajectory", "bertol-wave"]),
    ],
)
def test_emulator_command(realtime, ideal_sensors, trajectory, tail):
    rig = resolve_rig("scara", realtime=realtime)
    plan = plan_run(rig, None, trajectory, 0.5, ideal_sensors=ideal_sensors)
    command = emulator_command(plan, "socketcan:vcan0", trajectory)
    assert command == [
        sys.executable,
        "-m",
        "plant_emulator",
        "--rig",
        str(rig.path),
        "--can",
        "socketcan:vcan0",
        "--json",
        *tail,
    ]
    # and the emulator accepts it as meant
    args = emulate_parser().parse_args(command[3:])
    assert (args.rig, args.can, args.json) == (str(rig.path), "socketcan:vcan0", True)
    assert args.timing == ("realtime" if realtime else "lockstep")
    assert (args.start, args.ideal_sensors, args.trajectory) == ("on-trajectory", ideal_sensors, trajectory)


def test_a_bad_can_spec_is_one_line_exit_2(capsys):
    assert main(["--can", "novalue", "--duration", "0.2"]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.splitlines() == [
        "hil demo: error: --can expects INTERFACE:CHANNEL such as socketcan:vcan0 or virtual:bench; got 'novalue'"
    ]


@pytest.mark.parametrize("rig, duration", [("scara", "1.0"), ("cicese", "1.0")])
def test_the_demo_records_every_cycle_and_the_report_equals_the_controllers_own_figures(
    capsys, tmp_path, rig, duration
):
    from hil.recording.reader import read_recording
    from hil.report.build import build_report

    assert main(["--rig", rig, "--duration", duration, "--out", str(tmp_path), "--json"]) == 0
    captured = capsys.readouterr()
    assert captured.err.splitlines() == [IN_PROCESS]
    result = json.loads(captured.out.splitlines()[-1])
    assert result["recording"] == str(tmp_path / "run.mcap") and result["stop_reason"] is None
    recording = read_recording(result["recording"])
    assert recording.closed and not recording.truncated
    (run,) = recording.runs
    trajectory = run.state.trajectory
    assert len(trajectory) == result["cycles"] == round(float(duration) / result["period_s"])
    assert list(trajectory["cycle"]) == list(range(result["cycles"]))  # every cycle, in order
    assert run.result is not None and run.result["max_error_m"] == result["max_error_m"]
    (report,) = build_report([result["recording"]]).runs
    assert report.complete and not report.differences
    keys = (
        "max_error_m",
        "rms_error_m",
        "var_error_m2",
        "peak_torque_nm",
        "rms_joint_error_deg",
        "saturated_fraction",
        "compute_us_median",
        "lateness_us_p99",
        "latency_us_max",
        "deadline_misses",
    )
    assert report.result is not None
    for key in keys:
        assert report.result[key] == result[key], key  # recomputed from the samples: the same numbers
    assert {"max_error_m", "rms_joint_error_deg", "deadline_misses"} <= set(report.equal)


def test_the_table_form_ends_with_the_report_and_the_paths(capsys, tmp_path):
    assert main(["--duration", "0.5", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert f"recording: {tmp_path / 'run.mcap'}" in out and f"plots: {tmp_path}" in out
    pngs = sorted(p.name for p in tmp_path.glob("*.png"))
    assert pngs and all(name in out for name in pngs)
