"""The process fault scenarios over a real kernel CAN stack: ``hil run`` and ``hil emulate`` as
two processes on vcan0, the controller SIGKILLed (scenario 1) or frozen with SIGSTOP (3), on
each protocol's SCARA rig. Marked ``vcan``: they run where vcan0 exists, and in CI inside the VM
(``tests/vcan_vm.sh``)."""

from __future__ import annotations

import os

import pytest

from drivers.transport import socketcan_available
from hil.faults.catalogue import SCENARIOS
from hil.faults.runner import format_table, run_one

CHANNEL = os.environ.get("HIL_VCAN", "vcan0")

pytestmark = [
    pytest.mark.vcan,
    pytest.mark.skipif(
        not socketcan_available(CHANNEL),
        reason=f"no SocketCAN interface {CHANNEL} ($HIL_VCAN) here; run `bash tests/vcan_vm.sh`",
    ),
]


@pytest.mark.parametrize("rig", ["scara", "scara-cia402", "scara-odrive"])
@pytest.mark.parametrize("number", [1, 3])
def test_the_drives_go_safe_when_the_controller_process_dies_or_freezes(number, rig):
    outcome = run_one(SCENARIOS[number - 1], rig, f"socketcan:{CHANNEL}")
    print(format_table([outcome]))
    assert outcome.status == "pass", (
        outcome.observation.failed_checks,
        outcome.observation.observed,
        outcome.observation.details.get("traceback"),
    )
