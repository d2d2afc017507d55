"""Shared pytest fixtures. Each block is owned by the tests that introduced it."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest
from hypothesis import HealthCheck, settings

from hil.host.ports import free_tcp_port
from hil_common.robots import Robot, load_robot

# -- plant_emulator: the two configured robots -----------------------------------------------

ROBOT_NAMES = ("scara", "cicese")


@pytest.fixture(scope="session", params=ROBOT_NAMES)
def robot(request: pytest.FixtureRequest) -> Robot:
    """Each robot of ``configs/robots/`` as loaded (the test runs once per robot)."""
    return load_robot(request.param)


# -- telemetry: real Zenoh sessions over loopback (multicast scouting off, free ports) --------


@pytest.fixture
def zenoh_endpoint() -> str:
    """A fresh hub endpoint ``tcp/127.0.0.1:<free port>`` for one test."""
    return f"tcp/127.0.0.1:{free_tcp_port()}"


@pytest.fixture
def hub_session(zenoh_endpoint: str) -> Iterator[object]:
    """A Zenoh peer listening on :func:`zenoh_endpoint`, as the controller service's would;
    closed after the test."""
    from hil.telemetry.zenoh_session import LISTEN, default_config, open_session

    session = open_session(default_config(zenoh_endpoint, LISTEN))
    try:
        yield session
    finally:
        session.close()


@pytest.fixture
def client_session(zenoh_endpoint: str, hub_session: object) -> Iterator[object]:
    """A Zenoh peer connected to :func:`hub_session`, as a monitor's would; closed after the test."""
    from hil.telemetry.zenoh_session import CONNECT, default_config, open_session

    session = open_session(default_config(zenoh_endpoint, CONNECT))
    try:
        yield session
    finally:
        session.close()


# -- property tests: one definition, a few hundred examples by default, 10 000 with -m long ----


#: Examples per property in the default run, and in the long run (``pytest -m long``).
DEFAULT_EXAMPLES = 300
LONG_EXAMPLES = 10_000


@pytest.fixture(
    params=[
        pytest.param(DEFAULT_EXAMPLES, id="default"),
        pytest.param(LONG_EXAMPLES, id="long", marks=pytest.mark.long),
    ]
)
def property_settings(request: pytest.FixtureRequest) -> Iterator[settings]:
    """Hypothesis settings for a property written once and run twice.

    ``[default]`` runs :data:`DEFAULT_EXAMPLES` examples, derandomized (the same ones on every
    run, so the default run cannot flake); ``[long]`` (``pytest -m long``) runs
    :data:`LONG_EXAMPLES` random ones. Apply them to the property inside the test::

        def test_something(property_settings):
            @property_settings
            @given(x=st.integers())
            def check(x): ...

            check()

    ``--hypothesis-show-statistics`` reports the property under the test's name (the plugin
    only sees tests that are themselves ``@given``).
    """
    from hypothesis.statistics import collector, describe_statistics

    common = settings(deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
    if request.param == DEFAULT_EXAMPLES:
        chosen = settings(common, max_examples=DEFAULT_EXAMPLES, derandomize=True, database=None)
    else:
        chosen = settings(common, max_examples=LONG_EXAMPLES)

    def note_statistics(stats: dict[str, Any]) -> None:
        stats["nodeid"] = request.node.nodeid
        request.node.hypothesis_statistics = describe_statistics(stats)  # type: ignore[arg-type]

    with collector.with_value(note_statistics):
        yield chosen
