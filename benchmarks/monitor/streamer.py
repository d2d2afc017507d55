"""Stand-in controller for trying the monitor: 1 kHz state, 1 Hz status/stats, events, token."""

import math
import sys
import time

import zenoh

from hil.telemetry import messages as M
from hil.telemetry import state as S
from hil.telemetry.keys import RigKeys
from hil.telemetry.zenoh_session import LISTEN, default_config, open_session

ep, rig, secs = sys.argv[1], sys.argv[2], float(sys.argv[3])
s = open_session(default_config(ep, LISTEN))
k = RigKeys(rig)
pub = s.declare_publisher(
    k.state, encoding=zenoh.Encoding(S.BINARY_ENCODING), congestion_control=zenoh.CongestionControl.BLOCK
)
tok = s.liveliness().declare_token(k.alive_token("controller"))
t_wait = time.monotonic()
mode = sys.argv[4] if len(sys.argv) > 4 else "0"
if mode != "nowait":
    while not pub.matching_status and time.monotonic() - t_wait < 20:
        time.sleep(0.005)
    print("matched", flush=True)
    time.sleep(float(mode))
n = int(secs * 1000)
nxt = time.perf_counter()
for c in range(n):
    t = c / 1000
    pub.put(
        S.encode(
            1,
            c,
            0,
            t,
            time.monotonic_ns(),
            20000,
            15000,
            120000,
            (math.sin(t), math.cos(t)),
            (0.1, 0.2),
            (math.nan, math.nan),
            (0.3, 0.2),
            (0.3, 0.2),
            (0.001 * math.sin(5 * t), -0.0005),
            (1.5, -0.2),
            (0.3, -0.05),
            (False, c % 100 == 0),
        )
    )
    if c % 1000 == 0:
        s.put(
            k.status,
            M.dumps(
                {
                    "rig": rig,
                    "mode": "running",
                    "controller": "pd-mbt",
                    "space": "operational",
                    "trajectory": "bertol-wave",
                    "run": 1,
                    "cycle": c,
                    "t_s": t,
                    "timing": "realtime",
                    "drives": [
                        {
                            "node": 1,
                            "joint": "shoulder",
                            "state": "enabled",
                            "fault": "none",
                            "current_a": 0.3,
                            "seen": True,
                        }
                    ],
                    "bad_frames": {"crc": 0},
                    "stamp_ns": 0,
                }
            ),
        )
        s.put(k.stats, M.dumps({"window_s": 1.0, "cycles": 1000, "lateness_us_p50": 20.0, "deadline_misses": 0}))
        s.put(k.events, M.dumps(M.event("mode", f"tick {c}", time.monotonic_ns())))
    nxt += 0.001
    d = nxt - time.perf_counter()
    if d > 0.0003:
        time.sleep(d - 0.0003)
    while time.perf_counter() < nxt:
        pass
time.sleep(0.3)
tok.undeclare()
s.close()
