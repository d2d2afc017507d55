"""Who is alive: the liveliness tokens ``hil/<rig>/alive/<process>`` seen from a client session.

A client in peer mode connects to the hub in the background, so a liveliness query made the
moment the session opens may see nothing yet. The helpers here poll ``liveliness().get``
until the token shows up or a deadline passes (a query takes ~0.2 ms on loopback).
"""

from __future__ import annotations

import time

import zenoh

from hil.telemetry.keys import RigKeys, rig_of

#: The rig used when no controller of any rig is alive and none was named.
DEFAULT_RIG = "scara"

#: Every rig's controller token.
ALL_CONTROLLERS = "hil/*/alive/controller"

#: Pause between two liveliness queries while waiting [s].
POLL_S = 0.02


class RigDiscoveryError(ValueError):
    """Controllers of several rigs are alive and none was named; lists them."""


def alive_keys(session: zenoh.Session, key_expr: str, timeout_s: float = 1.0) -> list[str]:
    """The key expressions of the liveliness tokens matching ``key_expr`` now, sorted.

    Parameters
    ----------
    session
        An open session.
    key_expr
        E.g. ``hil/scara/alive/*``.
    timeout_s
        Longest wait for the replies [s].
    """
    replies = session.liveliness().get(key_expr, timeout=timeout_s)
    return sorted({str(reply.ok.key_expr) for reply in replies if reply.ok is not None})


def wait_for_tokens(session: zenoh.Session, key_expr: str, timeout_s: float) -> list[str]:
    """Poll :func:`alive_keys` until at least one token matches or ``timeout_s`` passes.

    Parameters
    ----------
    session
        An open session.
    key_expr
        The tokens to wait for (may hold wildcards).
    timeout_s
        Longest wait [s]; at least one query is made.

    Returns
    -------
    list of str
        The matching tokens, empty when none appeared in time.
    """
    deadline = time.monotonic() + timeout_s
    while True:
        remaining = deadline - time.monotonic()
        found = alive_keys(session, key_expr, timeout_s=max(min(remaining, 1.0), 0.05))
        if found or time.monotonic() + POLL_S >= deadline:
            return found
        time.sleep(POLL_S)


def discover_rig(session: zenoh.Session, timeout_s: float) -> tuple[str, bool]:
    """The rig whose controller is alive, waiting up to ``timeout_s`` for one to show.

    Parameters
    ----------
    session
        An open session.
    timeout_s
        Longest wait for a controller token [s].

    Returns
    -------
    rig, alive
        The rig's name and whether its controller was seen; :data:`DEFAULT_RIG` and False when
        no controller of any rig answered.

    Raises
    ------
    RigDiscoveryError
        When controllers of several rigs are alive.
    """
    rigs = sorted({rig for key in wait_for_tokens(session, ALL_CONTROLLERS, timeout_s) if (rig := rig_of(key))})
    if len(rigs) > 1:
        raise RigDiscoveryError(f"controllers of several rigs are alive ({', '.join(rigs)}): choose one with --rig")
    if rigs:
        return rigs[0], True
    return DEFAULT_RIG, False


def process_of(key_expr: str) -> str:
    """The ``<process>`` chunk of ``hil/<rig>/alive/<process>``."""
    return str(key_expr).rsplit("/", 1)[-1]


def controller_alive(session: zenoh.Session, rig: str, timeout_s: float) -> bool:
    """Whether ``hil/<rig>/alive/controller`` shows up within ``timeout_s`` [s]."""
    return bool(wait_for_tokens(session, RigKeys(rig).alive_token("controller"), timeout_s))
