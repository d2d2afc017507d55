"""``hil emulate`` and ``hil run`` on every drive protocol, through their ``main``.

python-can's virtual bus does not cross processes, so here the two CLIs share one process:
``hil emulate`` on the main thread (it handles SIGTERM), ``hil run`` on a second thread, over
one virtual channel. Their lockstep result must be the in-process run's
(:func:`hil.loop.session.run_in_process`) to the last digit. ``tests/test_vcan_protocols.py``
runs the same as two processes over vcan0.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import signal
import threading

import pytest

from hil.cli import emulate, run
from hil.cli.demo import READY_TIMEOUT_S
from hil.loop.session import plan_run, resolve_rig, run_in_process

#: The result keys that measure the run (not the machine) and must equal the in-process run's.
FIGURES = (
    "cycles",
    "stop_reason",
    "max_error_m",
    "rms_error_m",
    "var_error_m2",
    "peak_torque_nm",
    "saturated_fraction",
    "rms_joint_error_deg",
    "rms_joint_error_ss_deg",
    "encoder_misses",
    "rejected_frames",
)
DURATION_S = 0.2


@pytest.mark.parametrize("rig", ["scara", "scara-cia402", "scara-odrive"])
def test_hil_emulate_and_hil_run_match_the_in_process_run(rig, capsys):
    channel = f"virtual:cli-protocols-{rig}"
    done: dict[str, object] = {}

    def controller() -> None:
        out = io.StringIO()
        try:
            deadline = threading.Event()
            while signal.getsignal(signal.SIGTERM) is signal.SIG_DFL and not deadline.wait(0.01):
                pass  # until hil emulate handles SIGTERM: its bus is open
            with contextlib.redirect_stdout(out):
                done["status"] = run.main(
                    ["--rig", rig, "--can", channel, "--lockstep", "--duration", str(DURATION_S), "--json"]
                )
        finally:
            done["stdout"] = out.getvalue()
            os.kill(os.getpid(), signal.SIGTERM)  # ends hil emulate

    thread = threading.Thread(target=controller)
    thread.start()
    try:
        status = emulate.main(["--rig", rig, "--can", channel, "--lockstep", "--no-zenoh", "--json"])
    finally:
        thread.join(READY_TIMEOUT_S)
    captured = capsys.readouterr()
    assert status == 0 and done["status"] == 0, captured.err
    summary = json.loads(captured.out)
    over_cli = json.loads(str(done["stdout"]))
    in_process, _, in_process_emulator = run_in_process(plan_run(resolve_rig(rig), None, None, DURATION_S))
    assert over_cli["cycles"] == 200 and over_cli["stop_reason"] is None
    assert {key: over_cli[key] for key in FIGURES} == {key: in_process[key] for key in FIGURES}
    assert summary["protocol"] == in_process_emulator["protocol"] and summary["syncs"] == in_process_emulator["syncs"]
    assert summary["q_rad"] == in_process_emulator["q_rad"]  # the arm ended where it did in-process
    assert summary["faults"] == [] and all(d["fault"] == "none" for d in summary["drives"])
    assert f"rig {rig}, lockstep: " in (text := emulate.format_summary(summary))  # as before the protocols
    assert text.splitlines()[0].endswith(f"; drive protocol {summary['protocol']}")
