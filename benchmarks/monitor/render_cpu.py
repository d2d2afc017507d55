# CPU time (thread_time) of decoding 200 samples and of rendering the view once, in-process; run from the repository root.
import math
import statistics
import sys
import time
from io import StringIO

from rich.console import Console

sys.path.insert(0, "tests/monitor")
from test_view import STATS, STATUS

from hil.monitor.model import MonitorState
from hil.monitor.view import render
from hil.telemetry import state as S

m = MonitorState("scara")
m.set_status(STATUS, 0)
m.set_stats(STATS, 0)
payloads = [
    S.encode(
        1,
        k,
        0,
        k / 1000,
        0,
        1,
        2,
        3,
        (0.1, 0.2),
        (0.1, 0.2),
        (math.nan, math.nan),
        (0.3, 0.2),
        (0.3, 0.2),
        (0.001, 0.002),
        (1.0, 2.0),
        (0.1, 0.2),
        (False, False),
    )
    for k in range(200)
]
for w in (80, 120):
    c = Console(file=StringIO(), width=w, force_terminal=True, color_system="standard")
    tr, td, tdec = [], [], []
    for i in range(50):
        t0 = time.thread_time()
        m.begin_window(i * 0.2)
        for p in payloads:
            m.add_sample(S.decode_payload(p, S.BINARY_ENCODING), i * 0.2)
        t1 = time.thread_time()
        c.print(render(m, i * 0.2))
        t2 = time.thread_time()
        tdec.append(t1 - t0)
        tr.append(t2 - t1)
    print(
        w,
        f"decode200 {statistics.median(tdec) * 1e3:.2f} ms, render {statistics.median(tr) * 1e3:.2f} ms (min {min(tr) * 1e3:.2f})",
    )
