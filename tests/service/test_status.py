"""The service's status as a dataclass: its JSON is the dict the service built before (same keys,
same order, same values, same bytes on ``hil/<rig>/status``)."""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import pytest

import hil.service.status as status_module
from hil.service.status import DriveState, ServiceStatus, status_of
from hil.supervisor import Mode
from hil.telemetry import messages


def _fake_service(cycle: int | None) -> Any:
    drives = [
        SimpleNamespace(node=1, joint="joint1", seen=True, state="enabled", fault="none", current_a=0.25),
        SimpleNamespace(node=2, joint="joint2", seen=False, state="unknown", fault="none", current_a=None),
    ]
    return SimpleNamespace(
        rig=SimpleNamespace(
            name="scara", period_s=0.001, timing="lockstep", service=SimpleNamespace(end_of_run="hold")
        ),
        drives=SimpleNamespace(drive_status=lambda: drives, health=SimpleNamespace(rejected={"crc": 2, "length": 0})),
        publisher=SimpleNamespace(last_cycle=cycle),
        mode=Mode.RUNNING,
        holding=False,
        controller=SimpleNamespace(name="pd", space="joint"),
        trajectory=SimpleNamespace(name="bertol-wave"),
        run_number=3,
        stop_reason=None,
    )


def _old_status(service: Any, stamp_ns: int) -> dict[str, Any]:
    """The dict ``ControllerService.status`` built before :class:`ServiceStatus`."""
    drives = [
        {
            "node": status.node,
            "joint": status.joint,
            "seen": status.seen,
            "state": status.state,
            "fault": status.fault,
            "current_a": status.current_a,
        }
        for status in service.drives.drive_status()
    ]
    cycle = service.publisher.last_cycle if service.publisher else None
    return {
        "rig": service.rig.name,
        "mode": service.mode,
        "holding": service.holding,
        "controller": service.controller.name,
        "space": service.controller.space,
        "trajectory": service.trajectory.name,
        "run": service.run_number,
        "cycle": cycle,
        "t_s": None if cycle is None else cycle * service.rig.period_s,
        "end_of_run": service.rig.service.end_of_run,
        "timing": service.rig.timing,
        "stop_reason": service.stop_reason,
        "drives": drives,
        "bad_frames": dict(service.drives.health.rejected),
        "stamp_ns": stamp_ns,
    }


@pytest.mark.parametrize("cycle", [None, 1234])
def test_the_status_json_is_the_old_dict(cycle, monkeypatch):
    monkeypatch.setattr(status_module.time, "monotonic_ns", lambda: 42)
    service = _fake_service(cycle)
    new, old = status_of(service).as_dict(), _old_status(service, 42)
    assert (
        new == old and list(new) == list(old) and [list(d) for d in new["drives"]] == [list(d) for d in old["drives"]]
    )
    assert messages.dumps(new) == messages.dumps(old)
    assert b'"mode":"running"' in messages.dumps(new)


def test_the_status_is_typed():
    status = ServiceStatus(
        "scara", Mode.IDLE, True, "pd", "joint", "bertol-wave", 0, None, None, "hold", "realtime", None, [], {}, 0
    )
    assert status.mode is Mode.IDLE and status.as_dict()["mode"] == "idle"
    drive = DriveState(1, "joint1", True, "disabled", "none", None)
    assert list(drive.__dataclass_fields__) == ["node", "joint", "seen", "state", "fault", "current_a"]
