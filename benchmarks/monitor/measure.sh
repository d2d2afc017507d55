#!/bin/bash
# usage: [MODE=nowait|SECONDS] measure.sh view|json SECS
# A stand-in controller (streamer.py, another process) publishes state at 1 kHz (BLOCK), status/stats/events at 1 Hz;
# MODE=0.6 starts the stream 0.6 s after the monitor connects (so it is subscribed), nowait streams from the start.
cd "$(dirname "$0")/../.."
PORT=$(.venv/bin/python -c "import socket;s=socket.socket();s.bind(('127.0.0.1',0));print(s.getsockname()[1])"); EP=tcp/127.0.0.1:$PORT
SECS=$2
.venv/bin/python benchmarks/monitor/streamer.py $EP t1 $((SECS-1)) ${MODE:-nowait} & SP=$!
sleep 0.3
if [ "$1" = view ]; then
  TTY_COMPATIBLE=1 TERM=xterm NO_COLOR=1 COLUMNS=120 LINES=60 .venv/bin/python -m hil monitor --rig t1 --duration $SECS --zenoh-endpoint $EP > /tmp/monitor_measure_view.out
else
  .venv/bin/python -m hil monitor --rig t1 --json --duration $SECS --zenoh-endpoint $EP > /tmp/monitor_measure_out.jsonl
  .venv/bin/python -c "
import json
c=[json.loads(l)['sample']['cycle'] for l in open('/tmp/monitor_measure_out.jsonl') if '\"sample\"' in l]
print('json lines check:', len(c), 'samples, cycles', c[0], '..', c[-1], ', holes', sum(1 for a,b in zip(c,c[1:]) if b!=a+1), ', lost', (c[-1]-c[0]+1)-len(c))"
fi
wait $SP
uptime
