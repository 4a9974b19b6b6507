"""Where the console listens: a ``--host`` that is an address of this machine, a free port.

:func:`check_host` says what is wrong with a ``--host`` (not an IPv4 address, not a host
name, cannot be resolved) before anything tries to bind it — a name lookup's "Name or service
not known" said the *port* was taken, and with ``--port 0`` viser retried a thousand ports
and then waited forever. :func:`check_port_free` binds the port as the server will, with
``SO_REUSEADDR`` as asyncio's ``create_server`` (hence viser) sets it: the connections of a
console just stopped, still in ``TIME_WAIT``, do not make a restart fail, while a port with a
listener is still taken. Binding anything but a loopback address makes the console reachable
from the network (:func:`bind_warning`).
"""

from __future__ import annotations

import errno
import ipaddress
import re
import socket
from collections.abc import Callable
from typing import Any

from teletwin.errors import ConsoleError

__all__ = [
    "bind_warning",
    "check_host",
    "check_port_free",
    "is_loopback",
    "is_wildcard",
    "netloc",
]

_NAME_RE = re.compile(r"(?=.{1,253}$)([A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?\.?)+")
_VALID = "give an address of this machine: 127.0.0.1 (the default), or 0.0.0.0 for every interface"


def is_loopback(host: str) -> bool:
    """``host`` is only reachable from this machine (``localhost``, 127.0.0.0/8, ``::1``)."""
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def bind_warning(host: str) -> str | None:
    """The warning to print before serving on ``host``, or None for a loopback host."""
    if is_loopback(host):
        return None
    return (
        f"serving on {host}: the console is reachable from the network, and anyone with its "
        "URL (token included, sent in clear over http) can move the robot"
    )


def netloc(host: str, port: int) -> str:
    """``host:port`` as in a URL (an IPv6 address in brackets)."""
    return f"[{host}]:{port}" if ":" in host else f"{host}:{port}"


def is_wildcard(host: str) -> bool:
    """``host`` stands for every interface (0.0.0.0, ::)."""
    return host in ("0.0.0.0", "::")


Resolver = Callable[..., list[tuple[Any, ...]]]


def check_host(host: str, *, resolve: Resolver = socket.getaddrinfo) -> None:
    """Raise :class:`ConsoleError` saying what is wrong with ``host`` (``--host``).

    An IP address is taken as is; a name must be a valid host name and resolve
    (``resolve`` is :func:`socket.getaddrinfo`, injected for tests).
    """
    if not host:
        raise ConsoleError(f"--host is empty; {_VALID}")
    try:
        ipaddress.ip_address(host)
        return
    except ValueError:
        pass
    if re.fullmatch(r"[0-9.]+", host):
        raise ConsoleError(
            f"--host {host} is not a valid IPv4 address (four numbers from 0 to 255 "
            f"separated by dots); {_VALID}"
        )
    if not _NAME_RE.fullmatch(host):
        raise ConsoleError(f"--host {host!r} is neither an IP address nor a host name; {_VALID}")
    try:
        resolve(host, None, type=socket.SOCK_STREAM)
    except (socket.gaierror, UnicodeError) as exc:
        why = exc.strerror if isinstance(exc, socket.gaierror) else str(exc)
        raise ConsoleError(f"--host {host} cannot be resolved ({why}); {_VALID}") from None


def _bind_probe(family: int, addr: tuple[Any, ...]) -> None:
    with socket.socket(family, socket.SOCK_STREAM) as s:
        # As asyncio's create_server (and so viser) binds: a port whose last connections
        # are in TIME_WAIT is free for a new listener; one with a listener is not.
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        if family == socket.AF_INET6:
            s.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_V6ONLY, 1)
        s.bind(addr)


def check_port_free(host: str, port: int) -> None:
    """Raise :class:`ConsoleError` unless the console can listen on ``host:port``.

    Checks ``host`` (:func:`check_host`), then binds every address it stands for as the
    server will; port 0 (any free port) checks the host only. viser would silently move to
    the next port, and a second console end up where nobody looks.
    """
    check_host(host)
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
    except socket.gaierror as exc:
        raise ConsoleError(f"--host {host} cannot be resolved ({exc.strerror})") from None
    bound = 0
    for family, _, _, _, addr in infos:
        try:
            _bind_probe(family, addr)
            bound += 1
        except OSError as exc:
            if exc.errno == errno.EADDRINUSE:
                raise ConsoleError(
                    f"port {port} on {host} is taken ({exc.strerror}) — is another console "
                    f"running? Stop it, or start this one with --port {port + 1} (or --port 0 "
                    "for any free port)"
                ) from None
            if exc.errno == errno.EADDRNOTAVAIL and family == socket.AF_INET6 and len(infos) > 1:
                continue  # IPv6 off: asyncio skips that address too
            if exc.errno == errno.EADDRNOTAVAIL:
                raise ConsoleError(
                    f"--host {host} is not an address of this machine ({exc.strerror}); give "
                    "one of its own addresses: 127.0.0.1 (the default), or 0.0.0.0 for every "
                    "interface"
                ) from None
            if exc.errno == errno.EACCES:
                raise ConsoleError(
                    f"port {port} needs more privileges than this user has; use a port from "
                    "1024 to 65535, or --port 0 for any free port"
                ) from None
            raise ConsoleError(f"cannot listen on {host} port {port} ({exc.strerror})") from None
    if not bound:
        raise ConsoleError(f"--host {host}: none of its addresses can be bound on this machine")
