"""Who may open the console: a per-start token and a same-origin websocket, as in Jupyter.

Any web page the operator visits can make the browser connect to ``ws://127.0.0.1:8080``;
without a check it could move the robot. So:

- a random token per start (:func:`new_token`, or one read with :func:`read_token_file`),
  printed in the console's URL (``/?token=…``);
- every HTTP request (``GET /`` and any other path) and the websocket are refused
  (403) without the right token, compared in constant time (:func:`hmac.compare_digest`);
- the first authorised page load sets a cookie holding the token (``HttpOnly``,
  ``SameSite=Strict``, named per port): viser's page opens its websocket on the page's
  location *without* its query string (``getDefaultServerFromUrl`` in viser's
  ``client/src/App.tsx`` drops everything after ``?``), so the cookie is what carries the
  token there;
- the websocket's ``Origin`` must be the console's own (``http://HOST:PORT``; for a loopback
  host its ``127.0.0.1``, ``localhost`` and ``[::1]`` spellings; for a wildcard bind the
  page's own ``Host``). A missing ``Origin`` (a script, not a browser) needs the token alone,
  as in Jupyter: only browsers send one, and only a browser can be tricked by a page.

**How the check is hooked into viser.** viser serves its page and its websocket on one port
with ``websockets.asyncio.server.serve``, whose ``process_request`` hook (see websockets'
``basic_auth``) is the supported place for such a check — but viser occupies it with its
file server (``viser_http_server`` in ``viser/infra/_infra.py``) and offers no way to add to
it, and it creates, binds and starts the server inside ``ViserServer.__init__``, so the
server object cannot be reached before it accepts connections. :func:`start_gated` therefore
replaces ``websockets.asyncio.server.serve`` *only while* ``ViserServer.__init__`` runs (under
a lock, restored in ``finally``), and only for viser's own call (its handler lives in
``viser.infra._infra``): the replacement passes viser's ``process_request`` through the
:func:`gate` in front of it (and asks for ``reuse_address``, asyncio's default on Unix)
and changes nothing else. The check is in place before the
socket listens, so no connection can slip in first. If viser ever stops calling ``serve``
that way the console refuses to start (fail closed) rather than serve without the check.
"""

from __future__ import annotations

import contextlib
import hmac
import http
import http.cookies
import re
import secrets
import threading
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, TypeVar
from urllib.parse import parse_qs, urlsplit

from teletwin.console.listen import is_loopback, is_wildcard, netloc
from teletwin.errors import ConsoleError

__all__ = [
    "TOKEN_MIN_CHARS",
    "Decision",
    "allowed_origins",
    "cookie_name",
    "decide",
    "gate",
    "new_token",
    "read_token_file",
    "start_gated",
]

TOKEN_MIN_CHARS = 16
_TOKEN_RE = re.compile(r"[A-Za-z0-9_.~-]+")  # RFC 3986 unreserved: no quoting in URL or cookie
_TOKEN_FILE_MAX_BYTES = 4096
_MAKE_TOKEN = 'python -c "import secrets; print(secrets.token_urlsafe())"'


class _Server(Protocol):
    def stop(self) -> None: ...


S = TypeVar("S", bound=_Server)


# ------------------------------------------------------------------------- the token
def new_token() -> str:
    """A fresh random token (43 URL-safe characters, 256 bits) from the OS's entropy."""
    return secrets.token_urlsafe(32)


def read_token_file(path: Path) -> str:
    """The token written in ``path``: one line of at least :data:`TOKEN_MIN_CHARS` letters,
    digits or ``- _ . ~`` (surrounding whitespace ignored).

    Raises:
        ConsoleError: the file is missing, unreadable, empty, has more than one line, or its
            token is too short or has other characters.
    """
    where = f"--token-file {path}"
    try:
        if not path.exists():
            raise ConsoleError(f"{where}: no such file; write a token into it, e.g. {_MAKE_TOKEN}")
        if path.is_dir():
            raise ConsoleError(f"{where}: is a folder, not a file holding the token")
        if not path.is_file():  # a FIFO or a terminal would block the start
            raise ConsoleError(f"{where}: is not a regular file; write the token into one")
        with path.open("rb") as f:
            raw = f.read(_TOKEN_FILE_MAX_BYTES + 1)
    except OSError as exc:
        raise ConsoleError(f"{where}: cannot be read ({exc.strerror})") from None
    if len(raw) > _TOKEN_FILE_MAX_BYTES:
        raise ConsoleError(
            f"{where}: is longer than {_TOKEN_FILE_MAX_BYTES} bytes; it holds one token"
        )
    try:
        text = raw.decode("ascii").strip()
    except UnicodeDecodeError:
        raise ConsoleError(
            f"{where}: not ASCII text; the token is letters, digits and - _ . ~ only"
        ) from None
    if not text:
        raise ConsoleError(f"{where}: is empty; write a token into it, e.g. {_MAKE_TOKEN}")
    if "\n" in text or "\r" in text:
        raise ConsoleError(f"{where}: has more than one line; the token is one line")
    if not _TOKEN_RE.fullmatch(text):
        raise ConsoleError(
            f"{where}: the token may hold only letters, digits and - _ . ~ (no spaces)"
        )
    if len(text) < TOKEN_MIN_CHARS:
        raise ConsoleError(
            f"{where}: the token has {len(text)} characters, fewer than {TOKEN_MIN_CHARS} "
            f"(too easy to guess); make one with {_MAKE_TOKEN}"
        )
    return text


def cookie_name(port: int) -> str:
    """The cookie carrying the token: one per port, since cookies ignore ports and two
    consoles on one machine have two tokens."""
    return f"teletwin-console-{port}"


# ------------------------------------------------------------------------- origins
def allowed_origins(host: str, port: int) -> frozenset[str] | None:
    """The websocket origins of a console bound to ``host:port``, lower case; None for a
    wildcard bind (0.0.0.0, ::), whose origin is the page's own ``Host``."""
    if is_wildcard(host):
        return None
    hosts = {host.lower()}
    if is_loopback(host):
        hosts |= {"127.0.0.1", "localhost", "::1"}
    return frozenset(f"http://{netloc(h, port)}" for h in hosts)


# ------------------------------------------------------------------------- the decision
@dataclass(frozen=True)
class Decision:
    """What to do with one request.

    Attributes:
        allowed: serve it (the page's file, or the websocket handshake).
        reason: why it is refused (the 403's text); empty when allowed.
        set_cookie: a ``Set-Cookie`` value to add to the page's response, or None.
    """

    allowed: bool
    reason: str = ""
    set_cookie: str | None = None


def _same(given: str, token: str) -> bool:
    return hmac.compare_digest(given.encode("utf-8", "replace"), token.encode("ascii"))


def _cookie_token(cookie_headers: Iterable[str], name: str) -> str | None:
    for header in cookie_headers:
        jar = http.cookies.SimpleCookie()
        with contextlib.suppress(http.cookies.CookieError):
            jar.load(header)
        if name in jar:
            return jar[name].value
    return None


def decide(
    *,
    token: str,
    host: str,
    port: int,
    path: str,
    headers: Mapping[str, str],
    cookie_headers: Iterable[str] = (),
) -> Decision:
    """Whether the console bound to ``host:port`` serves a request.

    Args:
        token: the console's token.
        host: the host it was bound to (``--host``); port: the port it listens on.
        path: the request's target, query included (``/?token=…``).
        headers: the request's headers (case-insensitive names, as websockets' ``Headers``).
        cookie_headers: every ``Cookie`` header of the request.
    """
    query = parse_qs(urlsplit(path).query, keep_blank_values=True).get("token")
    from_query = query is not None
    given = query[-1] if query else _cookie_token(cookie_headers, cookie_name(port))
    is_websocket = headers.get("Upgrade", "").lower() == "websocket"
    url = f"http://{netloc(host, port)}/?token=…"
    if is_websocket:
        origin = headers.get("Origin")
        allowed = allowed_origins(host, port)
        if allowed is None:  # a wildcard bind: the origin of the page the browser loaded
            allowed = frozenset({f"http://{headers.get('Host', '')}".lower()})
        if origin is not None and origin.lower() not in allowed:
            return Decision(
                False,
                f"teletwin console: a websocket from {origin} is refused; only the "
                f"console's own page (http://{netloc(host, port)}) may connect",
            )
    if given is None:
        return Decision(
            False,
            f"teletwin console: a token is needed; open the URL the console printed when it "
            f"started ({url})",
        )
    if not _same(given, token):
        return Decision(
            False,
            f"teletwin console: wrong token; open the URL the console printed when it started "
            f"({url}) — a restarted console has a new one",
        )
    cookie = None
    if from_query and not is_websocket:
        cookie = f"{cookie_name(port)}={token}; Path=/; HttpOnly; SameSite=Strict"
    return Decision(True, set_cookie=cookie)


ProcessRequest = Callable[[Any, Any], Any]


def gate(inner: ProcessRequest | None, *, token: str, host: str) -> ProcessRequest:
    """A websockets ``process_request`` that applies :func:`decide` before ``inner``
    (viser's file server): a refused request gets a 403 with the reason, an allowed page
    load through ``?token=`` gets the cookie."""

    def process_request(connection: Any, request: Any) -> Any:
        port = int(connection.local_address[1])
        d = decide(
            token=token,
            host=host,
            port=port,
            path=request.path,
            headers=request.headers,
            cookie_headers=request.headers.get_all("Cookie"),
        )
        if not d.allowed:
            return connection.respond(http.HTTPStatus.FORBIDDEN, d.reason + "\n")
        response = inner(connection, request) if inner is not None else None
        if response is not None and d.set_cookie is not None:
            response.headers["Set-Cookie"] = d.set_cookie
        return response

    return process_request


# A lock, not state: it keeps two consoles started at once in one process from restoring
# each other's replacement of websockets' ``serve`` (see the module docstring).
_SERVE_SWAP = threading.Lock()


def start_gated(start: Callable[[], S], *, token: str, host: str) -> S:
    """``start()`` (``viser.ViserServer(...)``) with :func:`gate` in front of viser's
    ``process_request`` on every server it starts meanwhile (see the module docstring).

    Raises:
        ConsoleError: viser served without going through websockets' ``serve`` (the check
            could not be installed; the server is stopped).
    """
    import websockets.asyncio.server as ws_server

    real = ws_server.serve
    gated: list[int] = []

    def serve(handler: Any, *args: Any, process_request: Any = None, **kwargs: Any) -> Any:
        if getattr(handler, "__module__", None) == "viser.infra._infra":
            process_request = gate(process_request, token=token, host=host)
            # asyncio's default on Unix, said here: a restart binds the port its predecessor
            # left with connections in TIME_WAIT (see teletwin.console.listen)
            kwargs.setdefault("reuse_address", True)
            gated.append(1)
        return real(handler, *args, process_request=process_request, **kwargs)

    with _SERVE_SWAP:
        ws_server.serve = serve  # type: ignore[misc, assignment]
        try:
            server = start()
        finally:
            ws_server.serve = real  # type: ignore[misc]
    if not gated:
        server.stop()
        raise ConsoleError(
            "this viser does not serve through websockets.asyncio.server.serve, so the "
            "console cannot check its token; install the viser version in pyproject.toml"
        )
    return server
