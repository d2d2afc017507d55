#!/usr/bin/env bash
# hil record's memory while a rig runs: the controller service (emulator in-process, lockstep)
# runs the SCARA's 20-s task and then holds its last point under control, publishing a state
# sample every 1-ms period (the hold is paced by the wall clock), for DURATION seconds; the
# recorder's and the service's RSS are read from /proc every 10 s.
#
#   bash benchmarks/recorder_running_rig.sh [DURATION_S]      (default 600)
set -euo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
PY="$REPO/.venv/bin/python"
DURATION="${1:-600}"
WORK="$(mktemp -d /tmp/recorder_rig.XXXXXX)"
trap 'rm -rf "$WORK"' EXIT
PORT=$("$PY" -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
E="tcp/127.0.0.1:$PORT"
rss() { awk '/VmRSS/ { printf "%.1f", $2 / 1024 }' "/proc/$1/status" 2>/dev/null || echo "-"; }
"$PY" -m hil serve --in-process --zenoh-endpoint "$E" 2>"$WORK/serve.err" &
SERVE=$!
"$PY" -m hil record "$WORK/rig.mcap" --rig scara --zenoh-endpoint "$E" --duration "$DURATION" --json \
    >"$WORK/record.json" 2>"$WORK/record.err" &
RECORD=$!
for _ in $(seq 300); do grep -q "ready" "$WORK/record.err" 2>/dev/null && grep -q "ready" "$WORK/serve.err" && break; sleep 0.1; done
sleep 1
"$PY" -m hil cmd start --rig scara --zenoh-endpoint "$E"
START=$(date +%s)
echo "t_s recorder_rss_mb service_rss_mb"
while kill -0 "$RECORD" 2>/dev/null; do
    echo "$(( $(date +%s) - START )) $(rss $RECORD) $(rss $SERVE)"
    sleep 10
done
wait "$RECORD" || true
"$PY" -m hil cmd stop --rig scara --zenoh-endpoint "$E" >/dev/null || true
"$PY" -m hil cmd stop --rig scara --zenoh-endpoint "$E" >/dev/null || true
kill -TERM "$SERVE"; wait "$SERVE" || true
tail -n 2 "$WORK/record.err"
"$PY" - "$WORK/record.json" <<'PY'
import json, sys
summary = json.loads(open(sys.argv[1]).read())
print(json.dumps({k: summary[k] for k in ("state_samples", "state_gaps", "state_missing", "runs", "duration_s", "bytes", "rss_mb_start", "rss_mb_end")}))
PY
