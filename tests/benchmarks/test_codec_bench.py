"""``hil bench codec``: the structure of its report and files (speed is read off the report,
not asserted: a timed test would pass or fail with the machine's load)."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest

from hil.benchmarks.codec import PROTOCOL_CASES, TARGET_NS, benchmark_codec, codec_cases, format_codec, time_ns
from hil.cli import main

FRAMES = ("SYNC", "CURRENT_CMD", "ENCODER", "STATUS", "DRIVE_CONTROL", "VELOCITY")


def test_time_ns_is_per_call_in_nanoseconds() -> None:
    def busy_20_us() -> None:
        start = time.perf_counter_ns()
        while time.perf_counter_ns() - start < 20_000:
            pass

    result = time_ns(busy_20_us, (), batches=3, calls=5)
    assert result["median_ns"] >= 20_000.0  # a lower bound only: never flaky
    assert result["min_ns"] <= result["median_ns"] <= result["p99_ns"]
    assert 0.0 <= result["loop_overhead_ns"] < result["min_ns"]


def test_cases_cover_every_frame_both_ways_and_run() -> None:
    cases = codec_cases()
    assert set(cases) == {(frame, op) for frame in FRAMES for op in ("encode", "decode")}
    # Each decode case decodes what the matching encode case produces.
    for frame in FRAMES:
        encode, encode_args = cases[frame, "encode"]
        decode, (data,) = cases[frame, "decode"]
        assert encode(*encode_args) == data
        decode(data)


def test_benchmark_structure_and_verdicts() -> None:
    results = benchmark_codec(batches=2, calls=5)
    assert (results["target_ns"], results["batches"], results["calls_per_batch"]) == (TARGET_NS, 2, 5)
    assert TARGET_NS == 2000.0
    hil_drive = [(c["frame"], c["operation"]) for c in results["cases"] if c["protocol"] == "hil-drive"]
    assert hil_drive == list(codec_cases())
    assert {c["protocol"] for c in results["cases"]} == {"hil-drive", "cia402", "odrive"}
    for protocol, cases in PROTOCOL_CASES.items():  # every protocol's every case, once
        assert [(c["frame"], c["operation"]) for c in results["cases"] if c["protocol"] == protocol] == list(cases())
    for case in results["cases"]:
        assert 0.0 < case["min_ns"] <= case["median_ns"] <= case["p99_ns"]
        assert case["meets_target"] is (case["median_ns"] <= TARGET_NS)
    table = format_codec(results)
    assert table.splitlines()[0] == (
        "| protocol | frame | operation | median ns | p99 ns | min ns | empty-loop ns | ≤ 2000 ns |"
    )
    assert len(table.splitlines()) == 2 + len(results["cases"]) and len(results["cases"]) > 2 * len(FRAMES)


@pytest.mark.parametrize(("target_ns", "verdict"), [(0.0, "FAIL"), (1e12, "pass")])
def test_verdict_follows_the_target(target_ns: float, verdict: str) -> None:
    results = benchmark_codec(batches=1, calls=2, target_ns=target_ns)
    rows = format_codec(results).splitlines()[2:]
    assert rows and all(row.endswith(f"| {verdict} |") for row in rows)


def test_bench_codec_cli_writes_results(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "codec", "--batches", "2", "--out", str(tmp_path), "--json"]) == 0
    record = json.loads(capsys.readouterr().out)
    assert record["command"] == f"hil bench codec --batches 2 --out {tmp_path} --json"
    assert "cpu" in record["machine"] and record["target_ns"] == TARGET_NS
    assert len(record["cases"]) == sum(len(cases()) for cases in PROTOCOL_CASES.values())
    assert json.loads((tmp_path / "codec.json").read_text())["cases"] == record["cases"]
    markdown = (tmp_path / "codec.md").read_text()
    assert markdown.startswith("# hil bench codec --batches 2")
    assert "| hil-drive | CURRENT_CMD | encode |" in markdown and "target ≤ 2000 ns median" in markdown
