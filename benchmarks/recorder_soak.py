"""Recorder soak: resident memory and drops of ``hil record`` under a synthetic 1 kHz state stream.

Three processes on loopback (multicast off): this script; a publisher (``--publish``, started
by this script as its own process) that listens on the hub endpoint and puts one state sample
per millisecond (busy-paced) plus status and stats at 1 Hz; and ``python -m hil record`` as a
user runs it. The recorder's VmRSS is read from /proc every second. When the publisher is done
the recorder gets SIGTERM; its JSON summary and the file read back give the state samples
recorded, the gaps in the cycle index and the drops (published − recorded).

Usage::

    python benchmarks/recorder_soak.py --duration 600 --out /tmp/soak.mcap [--json results.json]

The numbers of this repository's runs are in benchmarks/results/recorder.md.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from hil.host.machine import rss_mb

RIG = "soak"
PERIOD_S = 0.001


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def publish(endpoint: str, duration_s: float, wait_s: float) -> None:
    """The publisher process: wait until the recorder subscribes, then 1 kHz for duration_s."""
    import zenoh

    from hil.recording.synthetic import stats_message, status_message, synthetic_sample
    from hil.telemetry import messages, state
    from hil.telemetry.keys import RigKeys
    from hil.telemetry.zenoh_session import LISTEN, default_config

    keys = RigKeys(RIG)
    session = zenoh.open(default_config(endpoint, LISTEN))
    try:
        pub = session.declare_publisher(
            keys.state, encoding=zenoh.Encoding(state.BINARY_ENCODING), congestion_control=zenoh.CongestionControl.BLOCK
        )
        side = {
            k: session.declare_publisher(k, encoding=zenoh.Encoding(messages.JSON_ENCODING))
            for k in (keys.status, keys.stats)
        }
        deadline = time.monotonic() + wait_s
        while not pub.matching_status.matching and time.monotonic() < deadline:
            time.sleep(0.01)
        print(json.dumps({"matching": pub.matching_status.matching}), flush=True)
        cycles = int(round(duration_s / PERIOD_S))
        start = time.perf_counter()
        late = 0
        for k in range(cycles):
            due = start + k * PERIOD_S
            while (now := time.perf_counter()) < due:
                pass
            if now - due > 0.001:
                late += 1
            stamp = time.monotonic_ns()
            pub.put(synthetic_sample(1, k, PERIOD_S, stamp))
            if k % 1000 == 999:
                side[keys.status].put(status_message(RIG, 1, k, stamp))
                side[keys.stats].put(stats_message(1000, stamp))
        wall = time.perf_counter() - start
        time.sleep(0.5)
        print(json.dumps({"published": cycles, "wall_s": wall, "late_over_1ms": late}), flush=True)
    finally:
        session.close()


def soak(duration_s: float, out: Path, checkpoints: list[float]) -> dict[str, Any]:
    """Run publisher and recorder; return the numbers."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    here = Path(__file__).resolve()
    publisher = subprocess.Popen(
        [sys.executable, str(here), "--publish", "--endpoint", endpoint, "--duration", str(duration_s)],
        stdout=subprocess.PIPE,
        text=True,
    )
    recorder = subprocess.Popen(
        [sys.executable, "-m", "hil", "record", str(out), "--rig", RIG, "--zenoh-endpoint", endpoint, "--json"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert recorder.stderr is not None and publisher.stdout is not None
        line = recorder.stderr.readline()
        if "ready" not in line:
            raise RuntimeError(f"recorder did not start: {line}{recorder.stderr.read()}")
        matching = json.loads(publisher.stdout.readline())
        began = time.monotonic()
        rss: list[tuple[float, float]] = [(0.0, rss_mb(recorder.pid))]
        while publisher.poll() is None:
            time.sleep(1.0)
            rss.append((time.monotonic() - began, rss_mb(recorder.pid)))
        published = json.loads(publisher.stdout.readline())
        time.sleep(0.5)
        rss_end = rss_mb(recorder.pid)
        recorder.send_signal(signal.SIGTERM)
        stdout, stderr = recorder.communicate(timeout=60)
    finally:
        for child in (publisher, recorder):
            if child.poll() is None:
                child.kill()
                child.wait()
    summary = json.loads(stdout.strip().splitlines()[-1])
    from hil.recording.reader import read_recording

    recording = read_recording(out)
    cycles = recording.state["cycle"]
    at = {f"rss_mb_at_{int(t)}s": next((m for s, m in rss if s >= t), rss[-1][1]) for t in checkpoints}
    return {
        "duration_s": duration_s,
        "matching": matching["matching"],
        "published": published["published"],
        "publisher_wall_s": published["wall_s"],
        "publisher_late_over_1ms": published["late_over_1ms"],
        "recorded": summary["state_samples"],
        "read_back": len(cycles),
        "drops": published["published"] - summary["state_samples"],
        "gaps": summary["state_gaps"],
        "missing": summary["state_missing"],
        "continuous": bool(len(cycles) and (cycles == list(range(len(cycles)))).all()),
        "closed": recording.closed,
        "file_mb": out.stat().st_size / 1e6,
        "messages": summary["messages"],
        "rss_mb_ready": summary["rss_mb_start"],
        "rss_mb_first_sample": rss[0][1],
        **at,
        "rss_mb_before_stop": rss_end,
        "rss_mb_end": summary["rss_mb_end"],
        "rss_series": rss[:: max(1, len(rss) // 60)],
        "recorder_stderr": stderr.strip().splitlines()[-1],
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--duration", type=float, default=60.0, metavar="S")
    parser.add_argument("--out", default="/tmp/recorder_soak.mcap")
    parser.add_argument("--json", metavar="FILE", help="also write the numbers here")
    parser.add_argument("--publish", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--endpoint", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.publish:
        publish(args.endpoint, args.duration, wait_s=10.0)
        return 0
    checkpoints = [t for t in (20.0, 60.0, 300.0, 600.0) if t <= args.duration]
    numbers = soak(args.duration, Path(args.out), checkpoints)
    text = json.dumps(numbers, indent=1)
    print(text)
    if args.json:
        Path(args.json).write_text(text + "\n")
    return 0


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    sys.exit(main())
