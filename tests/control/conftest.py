"""Fixtures of the control tests: the two robots, read once per module."""

from __future__ import annotations

import pytest

from hil_common.robots import Robot, load_robot


@pytest.fixture(scope="module")
def scara() -> Robot:
    return load_robot("scara")


@pytest.fixture(scope="module")
def cicese() -> Robot:
    return load_robot("cicese")
