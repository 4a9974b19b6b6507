"""Zenoh configuration for teletwin: peer mode, explicit endpoints, no scouting, auth, TLS.

:func:`build_zenoh_config` returns the JSON-able dict Zenoh reads; :func:`open_zenoh_session`
opens a session from it. A side listens and/or connects only where told (no default
listener, multicast and gossip scouting off: nothing is discovered or announced), with a
lease of at most 1 s so that a vanished peer is noticed quickly. Authentication is Zenoh's
``usrpwd`` (a site lists the masters it accepts in a dictionary file, a master presents one
``user:password``) and mutual TLS (both sides present a certificate the deployment's CA
signed; see :mod:`teletwin.link.keys`).

Zenoh reports a refused peer (wrong password, certificate of another CA) to neither side's
API: the connecting side keeps retrying and never sees a peer, and the accepting side logs
``Invalid password`` at debug level only (``RUST_LOG=zenoh_transport=debug``). So a refusal
shows as "no peer within N s", which :meth:`ZenohEndpoint.wait_for_peer` turns into an
error naming what to check.
"""

from __future__ import annotations

import ipaddress
import json
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import zenoh

from teletwin.errors import LinkError

__all__ = [
    "DEFAULT_LEASE_S",
    "Role",
    "TlsFiles",
    "UserPassword",
    "build_zenoh_config",
    "check_endpoint",
    "open_zenoh_session",
    "read_users",
]

# Zenoh priorities of the control traffic (commands, states, events): see QOS in zenoh_link.
_CONTROL_PRIORITIES = ("real_time", "interactive_high", "interactive_low")

DEFAULT_LEASE_S = 1.0
"""Zenoh lease: a peer silent this long is declared gone (issue 11 asks ≤ 1 s)."""

Role = Literal["site", "master"]

_ENDPOINT = re.compile(r"(tcp|tls)/(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9.-]+):([0-9]{1,5})")


@dataclass(frozen=True)
class UserPassword:
    """Zenoh ``usrpwd`` credentials this side presents (``user:password``)."""

    user: str
    password: str

    def __post_init__(self) -> None:
        for name in ("user", "password"):
            value = getattr(self, name)
            if not isinstance(value, str) or not value or ":" in value or "\n" in value:
                raise LinkError(f"usrpwd {name} must be a non-empty string without ':' or newline")

    @staticmethod
    def from_file(path: Path) -> UserPassword:
        """Read one ``user:password`` line (as ``teletwin keys init`` writes ``master.auth``).

        Raises:
            LinkError: naming the file if it is unreadable or not one such line.
        """
        try:
            lines = [ln for ln in Path(path).read_text().splitlines() if ln.strip()]
        except (OSError, UnicodeDecodeError) as exc:
            raise LinkError(f"{path}: cannot read the credentials file ({exc})") from exc
        if len(lines) != 1 or lines[0].count(":") != 1:
            raise LinkError(f"{path}: expected one line 'user:password', got {len(lines)} line(s)")
        user, password = lines[0].strip().split(":")
        return UserPassword(user, password)


@dataclass(frozen=True)
class TlsFiles:
    """PEM files for Zenoh TLS; both sides verify the other against ``root_ca`` (mTLS).

    Attributes:
        root_ca: the CA certificate peers must be signed by.
        certificate: this side's certificate, signed by that CA.
        private_key: this side's private key (PKCS#8 PEM).
    """

    root_ca: Path
    certificate: Path
    private_key: Path

    @staticmethod
    def in_dir(directory: Path, role: Role) -> TlsFiles:
        """The files ``teletwin keys init DIR`` writes for ``role``."""
        d = Path(directory)
        return TlsFiles(d / "ca.pem", d / f"{role}.pem", d / f"{role}.key")


def read_users(path: Path) -> tuple[str, ...]:
    """The user names of a Zenoh usrpwd dictionary file (``user:password`` lines).

    Raises:
        LinkError: naming the file and line if it is unreadable or a line is not
            ``user:password``.
    """
    try:
        text = Path(path).read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise LinkError(f"{path}: cannot read the allowed-users file ({exc})") from exc
    users: list[str] = []
    for n, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        user, sep, password = line.strip().partition(":")
        if not (sep and user and password):
            raise LinkError(f"{path}:{n}: expected 'user:password'")
        users.append(user)
    return tuple(users)


def check_endpoint(endpoint: str, *, where: str = "endpoint") -> tuple[str, str, int]:
    """Split a Zenoh endpoint ``tcp/HOST:PORT`` or ``tls/HOST:PORT`` into its parts.

    Raises:
        LinkError: naming ``where`` if ``endpoint`` is not of that form with a port 0–65535.
    """
    m = _ENDPOINT.fullmatch(endpoint) if isinstance(endpoint, str) else None
    if m is None or int(m.group(3)) > 65535:
        raise LinkError(
            f"{where} {endpoint!r} is not valid; expected tcp/HOST:PORT or tls/HOST:PORT "
            "(e.g. tcp/127.0.0.1:7447)"
        )
    return m.group(1), m.group(2).strip("[]"), int(m.group(3))


def build_zenoh_config(
    *,
    listen: Sequence[str] = (),
    connect: Sequence[str] = (),
    lease_s: float = DEFAULT_LEASE_S,
    credentials: UserPassword | None = None,
    allowed_users: Path | None = None,
    tls: TlsFiles | None = None,
    insecure: bool = False,
    access_control: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The Zenoh configuration (as a JSON-able dict) of one teletwin side.

    Peer mode, only the endpoints given (no default listener), multicast and gossip scouting
    off, lease ``lease_s``; connecting retries every 0.1–0.5 s, so a master started before
    its site connects once the site is up.

    Args:
        listen: endpoints to accept peers on.
        connect: endpoints to connect to.
        lease_s: Zenoh lease, seconds, in [0.1, 1]; keep-alives are sent 4 times per lease.
        credentials: ``user:password`` this side presents (usrpwd authentication).
        allowed_users: Zenoh's dictionary file (``user:password`` lines) of peers this side
            accepts; with it, a peer presenting other credentials is refused at connect.
        tls: certificates for ``tls/`` endpoints; peers must present one signed by its CA.
        insecure: allow listening on a non-loopback address without both TLS and
            ``allowed_users``.
        access_control: Zenoh's ``access_control`` section (see
            :func:`~teletwin.link.zenoh_link.site_access_control`); its subjects are user names,
            so it needs ``allowed_users``.

    Raises:
        LinkError: on a malformed endpoint, a ``tls/`` endpoint without ``tls``, an
            insecure non-loopback listener, a ``lease_s`` out of range, or access control
            without ``allowed_users``.
    """
    if not (isinstance(lease_s, int | float) and math.isfinite(lease_s) and 0.1 <= lease_s <= 1.0):
        raise LinkError(f"lease_s={lease_s!r} must be a number of seconds in [0.1, 1]")
    if not listen and not connect:
        raise LinkError("a Zenoh side needs at least one listen or connect endpoint")
    for kind, endpoints in (("listen", listen), ("connect", connect)):
        for ep in endpoints:
            proto, host, _ = check_endpoint(ep, where=f"{kind} endpoint")
            if proto == "tls" and tls is None:
                raise LinkError(f"{kind} endpoint {ep!r} is tls/ but no certificates were given")
            if (
                kind == "listen"
                and not _is_loopback(host)
                and not (proto == "tls" and allowed_users is not None)
                and not insecure
            ):
                raise LinkError(
                    f"listen endpoint {ep!r} is not loopback; listening on it needs tls/ with "
                    "certificates and an allowed-users file (or --insecure)"
                )
    lease_ms = round(lease_s * 1000)
    config: dict[str, Any] = {
        "mode": "peer",
        "listen": {"endpoints": list(listen)},
        "connect": {
            "endpoints": list(connect),
            "exit_on_failure": False,
            "timeout_ms": -1,
            "retry": {"period_init_ms": 100, "period_max_ms": 500, "period_increase_factor": 2},
        },
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {
            "link": {
                "tx": {
                    "lease": lease_ms,
                    "keep_alive": 4,
                    # Zenoh queues 2 batches per priority and drops a DROP-mode put that finds
                    # its queue full for 1 ms. A burst of commands or states (express: one
                    # batch each) on a CPU-starved machine then loses all but two; 16 batches
                    # (Zenoh's maximum) of these small control messages cost little memory.
                    "queue": {"size": dict.fromkeys(_CONTROL_PRIORITIES, 16)},
                }
            }
        },
    }
    usrpwd: dict[str, str] = {}
    if credentials is not None:
        usrpwd |= {"user": credentials.user, "password": credentials.password}
    if allowed_users is not None:
        usrpwd["dictionary_file"] = str(allowed_users)
    if usrpwd:
        config["transport"]["auth"] = {"usrpwd": usrpwd}
    if access_control is not None:
        if allowed_users is None:
            raise LinkError(
                "access control names users, so it needs an allowed-users file (site.auth)"
            )
        config["access_control"] = access_control
    if tls is not None:
        config["transport"]["link"]["tls"] = {
            "root_ca_certificate": str(tls.root_ca),
            "listen_certificate": str(tls.certificate),
            "listen_private_key": str(tls.private_key),
            "connect_certificate": str(tls.certificate),
            "connect_private_key": str(tls.private_key),
            "enable_mtls": True,
            "verify_name_on_connect": True,
        }
    return config


def open_zenoh_session(config: dict[str, Any]) -> zenoh.Session:
    """Open a Zenoh session from a :func:`build_zenoh_config` dict.

    Raises:
        LinkError: with Zenoh's reason, if the session cannot open (port in use, unreadable
            certificate, bad configuration).
    """
    try:
        return zenoh.open(zenoh.Config.from_json5(json.dumps(config)))
    except zenoh.ZError as exc:
        listen = config.get("listen", {}).get("endpoints", [])
        raise LinkError(f"cannot open the Zenoh session (listen {listen}): {exc}") from exc


def _is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False
