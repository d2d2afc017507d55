"""Zenoh's router log into one line per refusal: the lines below are zenoh 1.10's, as a router
with access control and user/password authentication printed them (colours removed)."""

from __future__ import annotations

import pytest

from hil.telemetry.router_log import REPEAT_S, DenialLog

READER = "c7264fb79aabc3bb477b3da1441b03be"
SERVICE = "5591ad657baa862970ca50a31e6ec9bc"
ACL = "zenoh::net::routing::interceptor::access_control"


def acl(thread: str, message: str) -> str:
    return f"2026-12-14T11:27:18.345358Z TRACE rx-0 ThreadId({thread}) {ACL}: {message}"


def verdict(zid: str, user: str, verdict: str, action: str, key: str) -> str:
    return f"{zid} on Interface(lo)+Username({user})+Transport(Tls)+{zid} is {verdict} to {action} on {key}"


def feed(log: DenialLog, lines: list[str], now_s: float = 0.0) -> list[str]:
    return [notice for line in lines if (notice := log.feed(line, now_s)[0]) is not None]


def test_a_query_denied_is_one_line_naming_user_action_and_key():
    log = DenialLog()
    line = acl("08", verdict(READER, "reader", "unauthorized", "Query (ingress)", "hil/scara/cmd/start"))
    assert feed(log, [line]) == ["denied: user reader (session c7264fb7): Query (ingress) on hil/scara/cmd/start"]
    assert log.users == {READER: "reader"} and log.counts == {"denied": 1}


def test_the_verdicts_zenoh_works_out_for_a_new_key_are_not_denials():
    # when a key is first declared zenoh logs its verdict on every kind of message for it
    lines = [acl("08", "ACL (ingress): caching permissions for `hil/scara/status` ...")]
    lines += [
        acl("08", verdict(READER, "reader", v, f"{a} (ingress)", "hil/scara/status"))
        for v, a in [
            ("unauthorized", "Query"),
            ("unauthorized", "Put"),
            ("authorized", "Declare/Undeclare Subscriber"),
            ("unauthorized", "Liveliness Query"),
        ]
    ]
    lines.append(acl("08", "ACL (egress): caching permissions for `hil/scara/status` ..."))
    lines.append(acl("08", verdict(READER, "reader", "unauthorized", "Query (egress)", "hil/scara/status")))
    # on another thread, meanwhile, a real denial
    lines.insert(3, acl("09", verdict(SERVICE, "service", "unauthorized", "Query (ingress)", "hil/scara/status")))
    # the block ends; then a denial on the same thread, of a key not cached
    lines.append(
        acl("08", f"Using cached result: {READER} is authorized to Declare Subscriber (ingress) on hil/scara/status")
    )
    lines.append(acl("08", verdict(READER, "reader", "unauthorized", "Query (ingress)", "hil/scara/cmd/stop")))
    assert feed(DenialLog(), lines) == [
        "denied: user service (session 5591ad65): Query (ingress) on hil/scara/status",
        "denied: user reader (session c7264fb7): Query (ingress) on hil/scara/cmd/stop",
    ]


def test_a_cached_denial_names_the_user_learnt_earlier():
    log = DenialLog()
    lines = [
        acl("09", verdict(SERVICE, "service", "authorized", "Put (ingress)", "hil/scara/status")),
        acl("09", f"Using cached result: {SERVICE} is unauthorized to Declare Subscriber (egress) on hil/scara/state"),
        acl("09", f"Using cached result: {READER} is unauthorized to Put (egress) on hil/scara/x"),
    ]
    assert feed(log, lines) == [
        "denied: user service (session 5591ad65): Declare Subscriber (egress) on hil/scara/state",
        "denied: a session (session c7264fb7): Put (egress) on hil/scara/x",
    ]


def test_messages_let_through_are_dropped_and_marked_as_asked_for():
    log = DenialLog()
    line = acl("08", f"Using cached result: {READER} is authorized to Put (egress) on hil/scara/state")
    assert log.feed(line, 0.0) == (None, True)
    assert log.feed(f"2026-12-14T11:27:16.820887Z DEBUG ThreadId(01) {ACL}: Access control is enabled", 0.0) == (
        None,
        True,
    )


def test_a_repeated_denial_is_counted_and_shown_again_after_a_while():
    log = DenialLog()
    line = acl("08", f"Using cached result: {READER} is unauthorized to Put (ingress) on hil/scara/state")
    assert len(feed(log, [line] * 5, now_s=100.0)) == 1
    assert feed(log, [line], now_s=100.0 + REPEAT_S / 2) == []
    again = feed(log, [line], now_s=100.0 + REPEAT_S + 1)
    assert again == [
        "denied: a session (session c7264fb7): Put (ingress) on hil/scara/state "
        f"(and 5 more like it in the {REPEAT_S + 1:.0f} s before)"
    ]


@pytest.mark.parametrize(
    ("line", "notice"),
    [
        (
            "2026-12-14T11:28:02.829424Z DEBUG acc-0 ThreadId(05) zenoh_transport::unicast::establishment::accept: "
            "UsrPwd extension - Recv OpenSyn. Invalid password. at /root/.cargo/git/checkouts/zenoh-9c599d5ef3e0480e/"
            "cc83980/io/zenoh-transport/src/unicast/establishment/ext/auth/usrpwd.rs:424.",
            "refused a session: wrong password",
        ),
        (
            "2026-12-14T11:28:02.831598Z DEBUG acc-0 ThreadId(05) zenoh_transport::unicast::establishment::accept: "
            "UsrPwd extension - Recv InitSyn. Expected extension. at /root/x/usrpwd.rs:380.",
            "refused a session: no user name and password given",
        ),
        (
            "2026-12-14T11:28:02.831598Z DEBUG acc-0 ThreadId(05) zenoh_transport::unicast::establishment::accept: "
            "UsrPwd extension - Recv OpenSyn. Invalid user. at /root/x/usrpwd.rs:418.",
            "refused a session: unknown user",
        ),
        (
            "2026-12-14T11:28:02.832477Z  WARN acc-0 ThreadId(05) zenoh_link_tls::unicast: received corrupt message of "
            "type InvalidContentType. Hint: increase the system open file limit.",
            "refused a connection that is not TLS (received corrupt message of type InvalidContentType)",
        ),
        (
            "2026-12-14T11:41:17.931710Z  WARN acc-1 ThreadId(07) zenoh_link_tls::unicast: received fatal alert: "
            "UnknownCA. Hint: increase the system open file limit.",
            "a client broke off the TLS handshake (received fatal alert: UnknownCA: it does not trust the router's "
            "certificate)",
        ),
        (
            f"2026-12-14T11:28:02.832477Z  INFO rx-1 ThreadId(09) {ACL}: 4bcddab264d38ef72e9f489922dcfd79 did not match "
            "any configured ACL subject. Default permission `Deny` will be applied on all messages",
            "session 4bcddab2 matches no access-control subject: every message from and to it is denied",
        ),
    ],
)
def test_refused_sessions_and_connections(line, notice):
    assert DenialLog().feed(line, 0.0) == (notice, True)


def test_other_lines_are_left_to_the_caller_colours_and_all():
    log = DenialLog()
    warning = "\x1b[2m2026-12-14T11:27:42.471390Z\x1b[0m \x1b[33m WARN\x1b[0m ThreadId(01) zenoh::net::runtime::orchestrator: x"
    assert log.feed(warning, 0.0) == (None, False)
    assert log.feed("not a log line", 0.0) == (None, False)
    assert log.feed(f"2026-12-14T11:27:42.471390Z ERROR ThreadId(01) {ACL}: Couldn't get Transport zid: x", 0.0) == (
        None,
        False,
    )
