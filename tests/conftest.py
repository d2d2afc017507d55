"""Shared pytest fixtures. Each block is owned by the tests that introduced it."""

from __future__ import annotations

import pytest

from plant_emulator.robots import Robot, load_robot

# -- plant_emulator: the two configured robots -----------------------------------------------

ROBOT_NAMES = ("scara", "cicese")


@pytest.fixture(scope="session", params=ROBOT_NAMES)
def robot(request: pytest.FixtureRequest) -> Robot:
    """Each robot of ``configs/robots/`` as loaded (the test runs once per robot)."""
    return load_robot(request.param)
