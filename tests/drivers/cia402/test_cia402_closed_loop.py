"""The closed loop through the registry: ``hil demo --rig scara-cia402`` (co-hosted lockstep
emulator on python-can's virtual bus) tracks as hil-drive's rig does, within the one period
of CiA 301 transport delay."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest


def demo(rig: str, duration_s: float) -> dict:
    done = subprocess.run(
        [str(Path(sys.executable).with_name("hil")), "demo", "--rig", rig, "--json", "--duration", str(duration_s)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


@pytest.mark.parametrize("rig, base", [("scara-cia402", "scara"), ("cicese-cia402", "cicese")])
def test_lockstep_demo_tracks_like_hil_drive(rig, base):
    ours, theirs = demo(rig, 2.0), demo(base, 2.0)
    assert ours["rig"] == rig and ours["stop_reason"] is None and ours["encoder_misses"] == [0, 0]
    assert not any(ours["rejected_frames"].values())
    if ours["max_error_m"] is not None:
        assert ours["max_error_m"] == pytest.approx(theirs["max_error_m"], rel=0.05)
        assert ours["rms_error_m"] == pytest.approx(theirs["rms_error_m"], rel=0.05)
    else:
        assert ours["rms_joint_error_deg"] == pytest.approx(theirs["rms_joint_error_deg"], rel=0.05)
