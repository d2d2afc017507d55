"""The process fault scenarios over a real kernel CAN stack: ``hil run`` and ``hil emulate`` as
two processes on vcan0, the controller SIGKILLed (scenario 1) or frozen with SIGSTOP (3), on
each protocol's SCARA rig. Marked ``vcan``: they run where vcan0 exists, and in CI inside the VM
(``tests/vcan_vm.sh``)."""

from __future__ import annotations

import pytest
from helpers import CHANNEL, NEEDS_VCAN

from hil.faults.catalogue import SCENARIOS
from hil.faults.runner import format_table, run_one

pytestmark = NEEDS_VCAN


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
