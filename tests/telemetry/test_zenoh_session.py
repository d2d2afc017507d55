"""Zenoh session set-up: loopback defaults, Zenoh's own config files passed through, one-line
errors, and ``hil router`` carrying traffic between clients."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time

import pytest
import zenoh

from hil.telemetry.zenoh_session import (
    CONNECT,
    LISTEN,
    ZenohSetupError,
    default_config,
    load_config,
    open_session,
)
from hil_common.config import ConfigError


def test_default_configs_stay_on_loopback_without_multicast(zenoh_endpoint):
    listen = json.loads(default_config(zenoh_endpoint, LISTEN).get_json("listen/endpoints"))
    connect = default_config(zenoh_endpoint, CONNECT)
    assert listen == [zenoh_endpoint]
    assert json.loads(connect.get_json("connect/endpoints")) == [zenoh_endpoint]
    assert json.loads(connect.get_json("listen/endpoints")) == ["tcp/127.0.0.1:0"]
    for config in (default_config(zenoh_endpoint, LISTEN), connect):
        assert json.loads(config.get_json("scouting/multicast/enabled")) is False
        assert json.loads(config.get_json("transport/link/tx/queue/congestion_control/drop/wait_before_drop")) == 0


@pytest.mark.parametrize("endpoint", ["127.0.0.1:7447", "tcp/127.0.0.1", "tcp//x:1", ""])
def test_a_malformed_endpoint_is_refused(endpoint):
    with pytest.raises(ZenohSetupError, match="is not PROTOCOL/HOST:PORT"):
        default_config(endpoint, LISTEN)


def test_a_listening_port_in_use_is_one_line(hub_session, zenoh_endpoint):
    with pytest.raises(ZenohSetupError, match="cannot open the Zenoh session") as caught:
        open_session(default_config(zenoh_endpoint, LISTEN))
    assert "\n" not in str(caught.value) and ".rs:" not in str(caught.value)


def test_config_files_are_zenohs_own_and_errors_name_the_file(tmp_path):
    good = tmp_path / "peer.json5"
    good.write_text('{mode: "peer", // a comment\n scouting: {multicast: {enabled: false}}, listen: {endpoints: []},}')
    assert json.loads(load_config(good).get_json("mode")) == "peer"
    with pytest.raises(ConfigError, match="no such Zenoh config file"):
        load_config(tmp_path / "missing.json5")
    bad = tmp_path / "bad.json5"
    bad.write_text('{mode: "peer", bogus_key: 1}')
    with pytest.raises(ConfigError, match=f"{bad}: not a valid Zenoh config: .*bogus_key"):
        load_config(bad)


def test_hil_router_carries_samples_between_two_clients(zenoh_endpoint):
    router = subprocess.Popen(
        [sys.executable, "-m", "hil", "router", "--listen", zenoh_endpoint], stderr=subprocess.PIPE, text=True
    )
    try:
        assert router.stderr is not None
        assert router.stderr.readline().startswith("hil router: ready")
        client = zenoh.Config()
        client.insert_json5("mode", '"client"')
        client.insert_json5("connect/endpoints", json.dumps([zenoh_endpoint]))
        client.insert_json5("scouting/multicast/enabled", "false")
        reader, writer = open_session(client), open_session(client)
        try:
            subscriber = reader.declare_subscriber("hil/test/**", zenoh.handlers.FifoChannel(64))
            time.sleep(0.3)
            writer.put("hil/test/x", b"through the router")
            deadline = time.monotonic() + 5.0
            sample = None
            while sample is None and time.monotonic() < deadline:
                sample = subscriber.try_recv()
                time.sleep(0.01)
            assert sample is not None and sample.payload.to_bytes() == b"through the router"
        finally:
            reader.close()
            writer.close()
    finally:
        router.send_signal(signal.SIGTERM)
        assert router.wait(timeout=10) == 0
