"""``hil cmd`` against a stand-in controller: a test-local queryable on ``hil/<rig>/cmd/*`` in
the hub session (the real service is not used here), answering like the service does:
``reply`` with the ok JSON, ``reply_err`` with the refusal JSON, inside ``with query:``."""

from __future__ import annotations

import json
import threading
import time
from typing import Any

import pytest
import zenoh

from hil.cli import main
from hil.cli.cmd import build_payload, parse_value
from hil.cli.common import UsageError
from hil.telemetry import messages
from hil.telemetry.keys import VERBS, RigKeys

RIG = "cmdrig"


class StandInController:
    """Answers ``hil/<rig>/cmd/*`` from a FifoChannel drained by a thread; records every query.

    Replies: a known verb is accepted (the message echoes the payload), except set-gains with a
    value that is not a number or a list of two (refused); an unknown verb is refused; a payload
    with ``"delay_s"`` is answered that late (to make the client time out).
    """

    def __init__(self, session: Any, rig: str = RIG, token: bool = True, queryable: bool = True) -> None:
        self.keys = RigKeys(rig)
        self.queries: list[tuple[str, Any]] = []
        self._token = session.liveliness().declare_token(self.keys.alive_token("controller")) if token else None
        if queryable:
            self._queryable = session.declare_queryable(self.keys.commands, zenoh.handlers.FifoChannel(16))
            threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self) -> None:
        while True:
            try:
                query = self._queryable.recv()
            except zenoh.ZError:  # the session closed
                return
            with query:
                verb = str(query.key_expr).rsplit("/", 1)[-1]
                raw = query.payload.to_bytes() if query.payload is not None else b""
                payload = json.loads(raw) if raw else {}
                self.queries.append((verb, payload))
                time.sleep(payload.get("delay_s", 0.0) if isinstance(payload, dict) else 0.0)
                reply = self._decide(verb, payload)
                try:
                    if reply["ok"]:
                        query.reply(query.key_expr, messages.dumps(reply))
                    else:
                        query.reply_err(messages.dumps(reply))
                except zenoh.ZError:
                    return

    @staticmethod
    def _decide(verb: str, payload: Any) -> dict[str, Any]:
        if verb not in VERBS:
            return messages.reply_refused(verb, f"unknown verb {verb!r}")
        if verb == "set-gains":
            for name, value in payload.items():
                if not (isinstance(value, (int, float)) or (isinstance(value, list) and len(value) == 2)):
                    return messages.reply_refused(verb, f"gain {name} must be a number or two, got {value!r}")
        return messages.reply_ok(verb, f"{verb} {json.dumps(payload, sort_keys=True)}", mode="idle")


def cmd(endpoint: str, *args: str) -> list[str]:
    return ["cmd", *args, "--zenoh-endpoint", endpoint]


# -- payloads, no Zenoh ---------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "value"),
    [
        ("12", 12),
        ("12.5", 12.5),
        ("-1e3", -1000.0),
        ("[2,3]", [2, 3]),
        ("[1.5, 2]", [1.5, 2]),
        ("true", True),
        ("false", False),
        ("null", None),
        ('"12"', "12"),
        ("circle", "circle"),
        ("bertol-wave", "bertol-wave"),
        ("NaN", "NaN"),
        ("Infinity", "Infinity"),
        ("", ""),
        ("[1,", "[1,"),
    ],
)
def test_values_are_json_when_they_parse_else_strings(text, value):
    assert parse_value(text) == value


@pytest.mark.parametrize(
    ("verb", "args", "json_payload", "payload"),
    [
        ("stop", [], None, {}),
        ("set-gains", ["kp_per_s=12.0", "kd=[2,3]"], None, {"kp_per_s": 12.0, "kd": [2, 3]}),
        ("start", ["circle", "duration_s=20"], None, {"trajectory": "circle", "duration_s": 20}),
        ("set-controller", ["pd-mbt"], None, {"controller": "pd-mbt"}),
        ("set-trajectory", ["trajectory=kelly-joint"], None, {"trajectory": "kelly-joint"}),
        ("estop", ["operator pressed it"], None, {"reason": "operator pressed it"}),
        ("set-gains", ["kp_per_s=3"], '{"kp_per_s": 1, "ki": 2}', {"kp_per_s": 3, "ki": 2}),
        ("start", [], '{"trajectory": "bertol-wave"}', {"trajectory": "bertol-wave"}),
        ("set-gains", ["note=a=b"], None, {"note": "a=b"}),
    ],
)
def test_payload_from_pairs_bare_value_and_json(verb, args, json_payload, payload):
    assert build_payload(verb, args, json_payload) == payload


@pytest.mark.parametrize(
    ("verb", "args", "json_payload", "words"),
    [
        ("stop", ["now"], None, "key=value arguments only"),
        ("start", ["a", "b"], None, "one bare value"),
        ("start", ["circle", "trajectory=kelly"], None, "given twice"),
        ("set-gains", ["kp=1", "kp=2"], None, "given twice"),
        ("set-gains", ["=1"], None, "no key"),
        ("start", [], "[1, 2]", "must be a JSON object"),
        ("start", [], "{bad", "not JSON"),
    ],
)
def test_malformed_arguments_are_usage_errors(verb, args, json_payload, words):
    with pytest.raises(UsageError, match=words):
        build_payload(verb, args, json_payload)


# -- against the stand-in controller --------------------------------------------------------


def test_accepted_command_prints_ok_and_exits_0(hub_session, zenoh_endpoint, capsys):
    controller = StandInController(hub_session)
    assert main(cmd(zenoh_endpoint, "set-gains", "kp_per_s=12", "kd=[2,3]", "--rig", RIG)) == 0
    out = capsys.readouterr().out
    assert out.startswith("ok: set-gains ") and out.count("\n") == 1
    assert controller.queries == [("set-gains", {"kp_per_s": 12, "kd": [2, 3]})]


def test_json_prints_the_reply_object(hub_session, zenoh_endpoint, capsys):
    controller = StandInController(hub_session)
    assert (
        main(cmd(zenoh_endpoint, "start", "circle", "--json-payload", '{"duration_s": 2.5}', "--rig", RIG, "--json"))
        == 0
    )
    reply = json.loads(capsys.readouterr().out)
    assert reply["ok"] is True and reply["verb"] == "start" and reply["mode"] == "idle"
    assert controller.queries == [("start", {"duration_s": 2.5, "trajectory": "circle"})]


def test_empty_command_sends_an_empty_object(hub_session, zenoh_endpoint, capsys):
    controller = StandInController(hub_session)
    assert main(cmd(zenoh_endpoint, "stop", "--rig", RIG)) == 0
    assert controller.queries == [("stop", {})]
    assert capsys.readouterr().out == "ok: stop {}\n"


def test_refused_command_prints_the_reason_and_exits_1(hub_session, zenoh_endpoint, capsys):
    StandInController(hub_session)
    assert main(cmd(zenoh_endpoint, "set-gains", "kp_per_s=fast", "--rig", RIG)) == 1
    assert capsys.readouterr().out == "refused: gain kp_per_s must be a number or two, got 'fast'\n"


def test_refusal_as_json_has_ok_false(hub_session, zenoh_endpoint, capsys):
    StandInController(hub_session)
    assert main(cmd(zenoh_endpoint, "set-gains", "kd=[1,2,3]", "--rig", RIG, "--json")) == 1
    reply = json.loads(capsys.readouterr().out)
    assert reply == {"ok": False, "verb": "set-gains", "reason": "gain kd must be a number or two, got [1, 2, 3]"}


def test_unknown_verb_is_refused_locally_with_exit_2(capsys):
    assert main(["cmd", "launch", "--zenoh-endpoint", "tcp/127.0.0.1:1"]) == 2
    err = capsys.readouterr().err
    assert "unknown verb 'launch'" in err and all(verb in err for verb in VERBS) and "--raw" in err


def test_raw_sends_an_unknown_verb_and_shows_the_service_refusal(hub_session, zenoh_endpoint, capsys):
    controller = StandInController(hub_session)
    assert main(cmd(zenoh_endpoint, "launch", "--raw", "--rig", RIG)) == 1
    assert capsys.readouterr().out == "refused: unknown verb 'launch'\n"
    assert controller.queries == [("launch", {})]


@pytest.mark.parametrize(
    "argv",
    [
        ["cmd", "cmd/x", "--raw"],
        ["cmd", "stop", "--timeout", "0"],
        ["cmd", "stop", "--wait", "-1"],
        ["cmd", "stop", "--timeout", "nan"],
        ["cmd", "stop", "--rig", "a/b"],
        ["cmd", "stop", "now"],
        ["cmd", "start", "--json-payload", "3"],
    ],
)
def test_bad_input_exits_2_with_one_line(argv, capsys):
    assert main([*argv, "--zenoh-endpoint", "tcp/127.0.0.1:1"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("hil cmd: error: ") and err.count("\n") == 1


def test_no_controller_alive_exits_3_after_the_wait(hub_session, zenoh_endpoint, capsys):
    t0 = time.monotonic()
    assert main(cmd(zenoh_endpoint, "stop", "--rig", RIG, "--wait", "0.5")) == 3
    assert 0.4 < time.monotonic() - t0 < 3.0
    assert f"no controller alive on hil/{RIG}/alive/controller" in capsys.readouterr().err


def test_alive_but_no_queryable_exits_3_no_controller_answering(hub_session, zenoh_endpoint, capsys):
    controller = StandInController(hub_session, queryable=False)  # held: dropping it withdraws the token
    t0 = time.monotonic()
    assert main(cmd(zenoh_endpoint, "stop", "--rig", RIG, "--timeout", "5")) == 3
    assert time.monotonic() - t0 < 2.0  # zenoh answers "no queryable" at once, not after the timeout
    captured = capsys.readouterr()
    assert captured.out == "" and f"no controller answering on hil/{RIG}/cmd/stop" in captured.err
    assert controller.queries == []


def test_a_reply_later_than_the_timeout_exits_3(hub_session, zenoh_endpoint, capsys):
    StandInController(hub_session)
    t0 = time.monotonic()
    assert main(cmd(zenoh_endpoint, "stop", "delay_s=1.5", "--rig", RIG, "--timeout", "0.4")) == 3
    assert time.monotonic() - t0 < 1.4
    assert f"no reply from hil/{RIG}/cmd/stop within 0.4 s" in capsys.readouterr().err


def test_without_rig_the_alive_controller_is_asked(hub_session, zenoh_endpoint, capsys):
    controller = StandInController(hub_session, rig="otherrig")
    assert main(cmd(zenoh_endpoint, "clear-fault")) == 0
    assert controller.queries == [("clear-fault", {})]


def test_without_rig_several_alive_controllers_are_a_usage_error(hub_session, zenoh_endpoint, capsys):
    controllers = [StandInController(hub_session, rig=rig, queryable=False) for rig in ("rig-a", "rig-b")]
    assert main(cmd(zenoh_endpoint, "stop", "--wait", "1")) == 2
    err = capsys.readouterr().err
    assert "rig-a, rig-b" in err and "--rig" in err
    assert all(c.queries == [] for c in controllers)


def test_the_console_script_runs_it(hub_session, zenoh_endpoint):
    import subprocess
    import sys

    StandInController(hub_session)
    done = subprocess.run(
        [sys.executable, "-m", "hil", *cmd(zenoh_endpoint, "estop", "test", "--rig", RIG)],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout == 'ok: estop {"reason": "test"}\n'
