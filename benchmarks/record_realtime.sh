#!/usr/bin/env bash
# The SCARA's 20-s task at 1 kHz in realtime, recorded by `hil record` in its own process:
# does every cycle reach the MCAP file? Three processes on loopback: the controller service
# (emulator in-process: this host has no vcan0), the recorder, and `hil cmd`.
#
#   bash benchmarks/record_realtime.sh [RUNS]      (prints one line per run)
set -euo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
PY="$REPO/.venv/bin/python"
RUNS="${1:-3}"
WORK="$(mktemp -d /tmp/record_realtime.XXXXXX)"
trap 'rm -rf "$WORK"' EXIT
for run in $(seq "$RUNS"); do
    PORT=$("$PY" -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
    E="tcp/127.0.0.1:$PORT"
    "$PY" -m hil serve --in-process --realtime --zenoh-endpoint "$E" 2>"$WORK/serve.err" &
    SERVE=$!
    "$PY" -m hil record "$WORK/run.mcap" --rig scara --zenoh-endpoint "$E" --until-run-end --json \
        >"$WORK/record.json" 2>"$WORK/record.err" &
    RECORD=$!
    for _ in $(seq 300); do grep -q "ready" "$WORK/record.err" 2>/dev/null && grep -q "ready" "$WORK/serve.err" && break; sleep 0.1; done
    sleep 1  # the recorder's subscription reaches the service (data flows ~0.3 s after it is declared)
    "$PY" -m hil cmd start --rig scara --zenoh-endpoint "$E" >/dev/null
    wait "$RECORD"
    "$PY" -m hil cmd stop --rig scara --zenoh-endpoint "$E" >/dev/null || true
    kill -TERM "$SERVE"; wait "$SERVE" || true
    "$PY" - "$WORK/run.mcap" "$WORK/record.json" "$run" <<'PY'
import json, sys
import numpy as np
from hil.recording.reader import read_recording
recording = read_recording(sys.argv[1])
summary = json.loads(open(sys.argv[2]).read())
(run,) = recording.runs
trajectory = run.state.trajectory
cycles = trajectory["cycle"]
result = run.result or {}
expected = result.get("cycles")
gaps = int(np.count_nonzero(np.diff(cycles) != 1)) if len(cycles) > 1 else 0
print(json.dumps({
    "run": int(sys.argv[3]), "controller_cycles": expected, "recorded_trajectory_samples": int(len(cycles)),
    "first": int(cycles[0]), "last": int(cycles[-1]), "gaps": gaps, "dropped": (expected or 0) - int(len(cycles)),
    "stop_reason": result.get("stop_reason"), "lateness_us_p99": result.get("lateness_us_p99"),
    "deadline_misses": result.get("deadline_misses"), "recorder_rss_mb": [summary["rss_mb_start"], summary["rss_mb_end"]],
    "closed": recording.closed,
}))
PY
done
