"""What a Zenoh router refused, from zenoh's own log: one line per denial for a bench operator.

Zenoh (1.10) logs nothing above DEBUG when it refuses something: a message dropped by access
control is a TRACE line of :data:`ACL_TARGET`, a session refused for its credentials a DEBUG
line of :data:`ACCEPT_TARGET`, a connection that does not speak TLS (or a client that does not
trust the router's certificate) a WARN line of :data:`TLS_TARGET`. ``hil router`` turns those targets on (:data:`DIRECTIVES`) and feeds every
line zenoh prints to a :class:`DenialLog`, which returns the lines worth showing:

- ``denied: user reader (session c7264fb7): Query (ingress) on hil/scara/cmd/start``
- ``refused a session: wrong password``
- ``refused a connection that is not TLS (received corrupt message of type InvalidContentType)``
- ``a client broke off the TLS handshake (received fatal alert: UnknownCA: it does not trust the
  router's certificate)``

Two quirks of zenoh's log it has to undo: when a key expression is first declared, zenoh works
out (and logs, as if it had happened) the verdict on *every* kind of message for it, so lines
following ``ACL (ingress): caching permissions for `KEY` ...`` on the same thread are not
denials; and every allowed message is a TRACE line too, dropped here at the cost of a substring
test. A denial repeated within :data:`REPEAT_S` is counted, not shown again.

The log's wording is zenoh's, not an API: ``tests/telemetry/test_deployment.py`` runs a real
router and checks the lines come out.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

#: zenoh's access-control interceptor (a TRACE line per verdict).
ACL_TARGET = "zenoh::net::routing::interceptor::access_control"
#: zenoh's session establishment (a DEBUG line per session refused for its credentials).
ACCEPT_TARGET = "zenoh_transport::unicast::establishment::accept"
#: zenoh's TLS link (a WARN line per connection that is not TLS).
TLS_TARGET = "zenoh_link_tls"

#: What ``RUST_LOG`` gets appended for :class:`DenialLog` to see the refusals.
DIRECTIVES = (f"{ACL_TARGET}=trace", f"{ACCEPT_TARGET}=debug")

#: A denial repeated within this time is counted, not shown again [s].
REPEAT_S = 10.0

_ANSI = re.compile(r"\x1b\[[0-9;]*m")
_LINE = re.compile(
    r"^\S+\s+(?P<level>TRACE|DEBUG|INFO|WARN|ERROR)\s+(?:\S+\s+)?ThreadId\((?P<thread>\d+)\)\s+"
    r"(?P<target>[A-Za-z_]\w*(?:::\w+)*): (?P<message>.*)$"
)
_CACHING = re.compile(r"^ACL \((?P<flow>ingress|egress)\): caching permissions for `(?P<key>[^`]*)`")
_VERDICT = re.compile(
    r"^(?:Using cached result: )?(?P<zid>[0-9a-f]+)(?: on (?P<subject>\S+))? is "
    r"(?P<verdict>authorized|unauthorized) to (?P<action>.+?) \((?P<flow>ingress|egress)\) "
    r"on (?P<key>\S+)$"
)
_NO_SUBJECT = re.compile(r"^(?P<zid>[0-9a-f]+) did not match any configured ACL subject")
_USERNAME = re.compile(r"Username\(([^)]*)\)")
_SOURCE = re.compile(r"\s+at /\S+\.rs:\d+\.?")

#: zenoh's reason for refusing a session → what it means.
_SESSION_REFUSALS = (
    ("Invalid password", "wrong password"),
    ("Invalid user", "unknown user"),
    ("Expected extension", "no user name and password given"),
)


@dataclass
class DenialLog:
    """Turns zenoh's log lines into notices (see the module's docstring); not thread-safe.

    Attributes
    ----------
    users
        Session id (zid) → user name, learnt from the access-control lines.
    counts
        Notices shown or counted, per kind (``denied``, ``session``, ``tls``, ``no-subject``).
    """

    users: dict[str, str] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)
    _caching: dict[str, tuple[str, str]] = field(default_factory=dict)
    _last: dict[tuple[str, ...], tuple[float, int]] = field(default_factory=dict)

    def feed(self, line: str, now_s: float) -> tuple[str | None, bool]:
        """One line of zenoh's log.

        Parameters
        ----------
        line
            As zenoh printed it (colours are removed).
        now_s
            A monotonic time [s], for repeated denials.

        Returns
        -------
        notice, mine
            The line to show (None: nothing), and whether the line came from a target only
            :data:`DIRECTIVES` asked for (otherwise the caller passes it on as it is).
        """
        line = strip_colours(line).rstrip("\n")
        parsed = _LINE.match(line)
        if parsed is None:
            return None, False
        target, message, thread = parsed["target"], parsed["message"], parsed["thread"]
        if target == ACL_TARGET:
            return self._acl(message, thread, now_s), parsed["level"] not in ("WARN", "ERROR")
        if target == ACCEPT_TARGET:
            if "UsrPwd" in message:
                reason = next((meaning for text, meaning in _SESSION_REFUSALS if text in message), _short(message))
                return self._count("session", f"refused a session: {reason}"), True
            return None, parsed["level"] not in ("WARN", "ERROR")
        if target.startswith(TLS_TARGET):
            text = _short(message).split(". Hint")[0]  # zenoh's hint (the open file limit) is beside the point
            if "corrupt message" in text:
                return self._count("tls", f"refused a connection that is not TLS ({text})"), True
            if "fatal alert" in text:
                why = ": it does not trust the router's certificate" if "UnknownCA" in text else ""
                return self._count("tls", f"a client broke off the TLS handshake ({text}{why})"), True
        return None, False

    def _acl(self, message: str, thread: str, now_s: float) -> str | None:
        cached = message.startswith("Using cached result: ")
        if cached and " is authorized to " in message:  # by far the most frequent line: a message let through
            self._caching.pop(thread, None)
            return None
        caching = _CACHING.match(message)
        if caching is not None:
            self._caching[thread] = (caching["flow"], caching["key"])
            return None
        verdict = _VERDICT.match(message)
        if verdict is None:
            self._caching.pop(thread, None)
            unmatched = _NO_SUBJECT.match(message)
            if unmatched is not None:
                return self._count(
                    "no-subject",
                    f"session {unmatched['zid'][:8]} matches no access-control subject: "
                    "every message from and to it is denied",
                )
            return None
        zid = verdict["zid"]
        if verdict["subject"] is not None:
            user = _USERNAME.search(verdict["subject"])
            if user is not None:
                self.users.setdefault(zid, user.group(1))
            if self._caching.get(thread) == (verdict["flow"], verdict["key"]):
                return None  # zenoh working out its cache for a new key, not a message let through or denied
        self._caching.pop(thread, None)
        if verdict["verdict"] == "authorized":
            return None
        who = f"user {self.users[zid]}" if zid in self.users else "a session"
        what = f"{verdict['action']} ({verdict['flow']}) on {verdict['key']}"
        return self._repeated(("denied", zid, what), now_s, f"denied: {who} (session {zid[:8]}): {what}")

    def _repeated(self, key: tuple[str, ...], now_s: float, notice: str) -> str | None:
        last = self._last.get(key)
        if last is not None and now_s - last[0] < REPEAT_S:
            self._last[key] = (last[0], last[1] + 1)
            return None
        if last is not None and last[1]:
            notice += f" (and {last[1]} more like it in the {now_s - last[0]:.0f} s before)"
        self._last[key] = (now_s, 0)
        return self._count(key[0], notice)

    def _count(self, kind: str, notice: str) -> str:
        self.counts[kind] = self.counts.get(kind, 0) + 1
        return notice


def strip_colours(line: str) -> str:
    """``line`` without the ANSI colour codes zenoh's log may hold."""
    return _ANSI.sub("", line)


def _short(message: str) -> str:
    """zenoh's message without the source location it appends."""
    return _SOURCE.sub("", message).strip()
