"""An authenticated bench: a throw-away CA, the router's TLS certificate, a password file and the
Zenoh configs of ``configs/zenoh/deploy/`` filled in (``hil router --make-deployment DIR``).

The router (``router.json5``) listens on TLS only, refuses sessions without a user name and
password from ``passwords.txt``, and applies an access-control policy per user:

- ``service``: publishes the telemetry, answers ``hil/<rig>/cmd/*`` and ``hil/<rig>/config``,
  declares its liveliness tokens (``hil serve``, ``hil emulate``);
- ``operator``: watches the telemetry and liveliness tokens and queries ``hil/<rig>/cmd/**`` and
  ``hil/<rig>/config`` (``hil cmd``, ``hil monitor``);
- ``reader``: watches only; the router drops its queries (``hil monitor``);
- ``recorder``: watches everything under ``hil/<rig>/``, asks for ``hil/<rig>/config`` and
  declares ``hil/<rig>/alive/recorder``; cannot command either (``hil record``).

Every other node is a client of the router (``service.json5``, ``operator.json5``,
``reader.json5``, ``recorder.json5``), with multicast scouting and gossip off.

Certificates are made with the ``openssl`` command (OpenSSL 1.1.1 or later): a P-256 CA whose
key is discarded once it has signed the router's certificate (no further certificate can be
issued under it), and a P-256 server certificate naming the router's host. Private keys,
passwords and the filled configs (which hold the passwords) are written readable by their owner
only.
"""

from __future__ import annotations

import ipaddress
import json
import os
import re
import secrets
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

from hil_common import CONFIG_DIR

#: The templates filled in by :func:`make_deployment`.
TEMPLATE_DIR = CONFIG_DIR / "zenoh" / "deploy"

#: The users of the password file, each with a client config ``<user>.json5``.
USERS = ("service", "operator", "reader", "recorder")

#: How long the certificates are valid by default [days].
DEFAULT_DAYS = 90

#: The files a deployment directory holds.
CA_CERT, ROUTER_CERT, ROUTER_KEY, PASSWORDS, ROUTER_CONFIG = (
    "ca-cert.pem",
    "router-cert.pem",
    "router-key.pem",
    "passwords.txt",
    "router.json5",
)

_TLS_ENDPOINT = re.compile(r"^tls/(?P<host>\[[0-9A-Fa-f:.]+\]|[^:/\[\]]+):(?P<port>\d{1,5})$")


class DeploymentError(RuntimeError):
    """The deployment cannot be made (bad endpoint, no openssl, files in the way); one line."""


@dataclass(frozen=True)
class Deployment:
    """The files of an authenticated bench.

    Attributes
    ----------
    directory
        Where they are.
    endpoint
        The router's ``tls/HOST:PORT``: it listens there and the clients connect there.
    router
        ``router.json5``, for ``hil router --zenoh-config``.
    clients
        User name → its client config (``<user>.json5``, one per :data:`USERS`).
    passwords
        User name → password, as in ``passwords.txt``.
    ca_certificate
        The CA certificate the clients verify the router with.
    """

    directory: Path
    endpoint: str
    router: Path
    clients: dict[str, Path]
    passwords: dict[str, str]
    ca_certificate: Path


def tls_host(endpoint: str) -> str:
    """The host of ``tls/HOST:PORT`` (brackets of an IPv6 address removed).

    Raises
    ------
    DeploymentError
        When ``endpoint`` is not a TLS endpoint with a host the clients can connect to.
    """
    match = _TLS_ENDPOINT.match(endpoint)
    if match is None:
        raise DeploymentError(f"the router's endpoint {endpoint!r} is not tls/HOST:PORT, e.g. tls/127.0.0.1:7447")
    host = match["host"].strip("[]")
    if host in ("0.0.0.0", "::"):
        raise DeploymentError(
            f"the router's endpoint {endpoint!r} must name the address the clients connect to "
            "(its certificate names it), not a wildcard address"
        )
    return host


def make_deployment(
    directory: str | Path,
    endpoint: str = "tls/127.0.0.1:7447",
    days: int = DEFAULT_DAYS,
    template_dir: Path = TEMPLATE_DIR,
) -> Deployment:
    """Write an authenticated bench's certificates, passwords and Zenoh configs into ``directory``.

    Parameters
    ----------
    directory
        Created if missing; must not hold any of the files already.
    endpoint
        ``tls/HOST:PORT`` where the router listens and the clients connect; the router's
        certificate names HOST (an IP address or a DNS name; ``127.0.0.1`` and ``localhost``
        get both).
    days
        Validity of the certificates [days].
    template_dir
        The templates (``configs/zenoh/deploy/``).

    Raises
    ------
    DeploymentError
        For a bad endpoint, files already there, or openssl missing or failing.
    """
    host = tls_host(endpoint)
    directory = Path(directory).resolve()
    names = [CA_CERT, ROUTER_CERT, ROUTER_KEY, PASSWORDS, ROUTER_CONFIG, *(f"{user}.json5" for user in USERS)]
    taken = [name for name in names if (directory / name).exists()]
    if taken:
        raise DeploymentError(f"{directory} already holds {', '.join(taken)}: choose an empty directory")
    directory.mkdir(parents=True, exist_ok=True)
    try:
        make_certificates(directory, host, days)
        passwords = {user: secrets.token_urlsafe(18) for user in USERS}
        _write_private(directory / PASSWORDS, "".join(f"{user}:{password}\n" for user, password in passwords.items()))
        fill = {
            "@DIR@": _json_text(str(directory)),
            "@LISTEN@": _json_text(endpoint),
            "@CONNECT@": _json_text(endpoint),
        }
        router = directory / ROUTER_CONFIG
        _write_private(router, _filled(template_dir / ROUTER_CONFIG, fill))
        clients = {}
        for user in USERS:
            clients[user] = directory / f"{user}.json5"
            _write_private(
                clients[user],
                _filled(template_dir / f"{user}.json5", {**fill, "@PASSWORD@": _json_text(passwords[user])}),
            )
    except BaseException:
        for name in names:  # none was there before: leave no half-made bench behind
            (directory / name).unlink(missing_ok=True)
        raise
    return Deployment(directory, endpoint, router, clients, passwords, directory / CA_CERT)


def make_certificates(directory: Path, host: str, days: int = DEFAULT_DAYS) -> tuple[Path, Path, Path]:
    """A throw-away CA and a router certificate for ``host``, signed by it, with ``openssl``.

    Writes ``ca-cert.pem``, ``router-cert.pem`` and ``router-key.pem`` (owner-only) into
    ``directory``; the CA's key stays in a temporary directory and is deleted.

    Returns
    -------
    ca_cert, router_cert, router_key
        The three paths.

    Raises
    ------
    DeploymentError
        When openssl is missing or fails (with its last line of output).
    """
    openssl = shutil.which("openssl")
    if openssl is None:
        raise DeploymentError(
            "the openssl command is not installed (e.g. apt install openssl): it makes the certificates"
        )
    ca_cert, cert, key = directory / CA_CERT, directory / ROUTER_CERT, directory / ROUTER_KEY
    with tempfile.TemporaryDirectory(prefix="hil-ca-") as scratch:  # owner-only, removed with what it holds
        ca_key, new_key = Path(scratch, "ca-key.pem"), Path(scratch, "router-key.pem")
        request, extensions = Path(scratch, "router.csr"), Path(scratch, "ext.cnf")
        curve = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:P-256", "-nodes"]
        _openssl(
            openssl,
            "req",
            "-x509",
            *curve,
            "-keyout",
            ca_key,
            "-out",
            ca_cert,
            "-days",
            str(days),
            "-subj",
            "/CN=hil bench CA (throw-away)",
            "-addext",
            "basicConstraints=critical,CA:TRUE",
            "-addext",
            "keyUsage=critical,keyCertSign,cRLSign",
        )
        _openssl(openssl, "req", "-new", *curve, "-keyout", new_key, "-out", request, "-subj", f"/CN={host}")
        extensions.write_text(
            f"subjectAltName={_alt_names(host)}\nbasicConstraints=critical,CA:FALSE\n"
            "keyUsage=critical,digitalSignature\nextendedKeyUsage=serverAuth\n"
        )
        _openssl(
            openssl,
            "x509",
            "-req",
            "-in",
            request,
            "-CA",
            ca_cert,
            "-CAkey",
            ca_key,
            "-set_serial",
            str(secrets.randbits(63)),
            "-days",
            str(days),
            "-extfile",
            extensions,
            "-out",
            cert,
        )
        _write_private(key, new_key.read_text())
    return ca_cert, cert, key


def _alt_names(host: str) -> str:
    """``subjectAltName`` of the router's certificate: IP or DNS, both forms for loopback."""
    names = {
        "127.0.0.1": ["IP:127.0.0.1", "DNS:localhost"],
        "localhost": ["DNS:localhost", "IP:127.0.0.1"],
        "::1": ["IP:::1", "DNS:localhost"],
    }.get(host)
    if names is None:
        try:
            names = [f"IP:{ipaddress.ip_address(host)}"]
        except ValueError:
            names = [f"DNS:{host}"]
    return ",".join(names)


def _openssl(openssl: str, *args: str | Path) -> None:
    done = subprocess.run([openssl, *map(str, args)], capture_output=True, text=True, timeout=60, check=False)
    if done.returncode != 0:
        last = (done.stderr.strip().splitlines() or ["no output"])[-1]
        raise DeploymentError(f"openssl {args[0]} failed (exit {done.returncode}): {last}")


def _json_text(text: str) -> str:
    """``text`` escaped for the inside of a JSON5 string."""
    return json.dumps(text)[1:-1]


def _filled(template: Path, fill: dict[str, str]) -> str:
    """The template with its placeholders filled in and its ``//@`` lines (how to fill it) left out."""
    try:
        lines = template.read_text().splitlines(keepends=True)
    except OSError as error:
        raise DeploymentError(f"{template}: cannot read the template: {error.strerror}") from None
    text = "".join(line for line in lines if not line.startswith("//@"))
    for placeholder, value in fill.items():
        text = text.replace(placeholder, value)
    left = sorted(set(re.findall(r"@[A-Z]+@", text)))
    if left:
        raise DeploymentError(f"{template}: placeholder(s) {', '.join(left)} not filled")
    return text


def _write_private(path: Path, text: str) -> None:
    """Write ``text`` to a new file readable and writable by its owner only."""
    descriptor = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(descriptor, "w") as file:
        file.write(text)
