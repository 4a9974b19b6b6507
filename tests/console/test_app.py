"""The console app without a browser: its URL, who may connect, and the phantom it sends.

The session is built on this thread and advanced by hand, so the order of a target move,
the sim thread's step and the UI thread's redraw is the test's to choose. HTTP and websocket
clients talk to the real server on 127.0.0.1, each with a 5 s timeout.
"""

import http.client
import socket
from pathlib import Path

import numpy as np
import pytest
import viser
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

from teletwin.clock import SimClock
from teletwin.console.app import ConsoleApp
from teletwin.console.session import ConsoleConfig, ConsoleSession
from teletwin.errors import ConsoleError


@pytest.fixture(scope="module")
def console():
    wall = SimClock(100.0)
    # Zhu eq. 7 alone (no lag model): the page draws a new target's phantom at once
    config = ConsoleConfig(mission="smoke-lever", delay_s=0.2, site_lag_s=0.0)
    cs = ConsoleSession(config, wall=wall)
    cs.start(threaded=False)
    app = ConsoleApp(cs, port=0, pixel_ratio=0.5)
    yield app, wall
    app.server.stop()
    cs.stop()


def _run(app, wall, seconds, dt=0.005):
    for _ in range(round(seconds / dt)):
        wall.advance(dt)
        app.session.advance()


def _get(port: int, path: str, headers: dict[str, str] | None = None):
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=5)
    try:
        conn.request("GET", path, headers=headers or {})
        r = conn.getresponse()
        return r.status, r.getheader("Set-Cookie"), r.read()
    finally:
        conn.close()


def _websocket(port: int, path: str, origin: str | None, headers: dict[str, str] | None = None):
    """Open viser's websocket as its page does; the first message, or the refusal's status."""
    try:
        with connect(
            f"ws://127.0.0.1:{port}{path}",
            origin=origin,  # type: ignore[arg-type]
            additional_headers=headers,
            subprotocols=[f"viser-v{viser.__version__}"],  # type: ignore[list-item]
            open_timeout=5,
        ) as ws:
            return ws.recv(timeout=5)
    except InvalidStatus as exc:
        return exc.response.status_code


def test_the_url_carries_the_token_and_the_pixel_ratio(console):
    app, _ = console
    port = app.server.get_port()
    assert app.url == f"http://127.0.0.1:{port}/?token={app.token}&fixedDpr=0.5"
    assert len(app.token) >= 43  # secrets.token_urlsafe(32)
    status, cookie, body = _get(port, app.url.removeprefix(f"http://127.0.0.1:{port}"))
    assert status == 200 and b"<html" in body.lower()
    assert cookie == f"teletwin-console-{port}={app.token}; Path=/; HttpOnly; SameSite=Strict"


@pytest.mark.parametrize("path", ["/", "/index.html", "/favicon.ico", "/?token=guess"])
def test_the_page_is_refused_without_the_token(console, path):
    app, _ = console
    status, cookie, body = _get(app.server.get_port(), path)
    assert (status, cookie) == (403, None)
    assert b"open the URL the console printed" in body


def test_the_cookie_opens_the_page_and_the_websocket(console):
    app, _ = console
    port = app.server.get_port()
    cookie = {"Cookie": f"teletwin-console-{port}={app.token}"}
    assert _get(port, "/", cookie)[0] == 200
    first = _websocket(port, "/", f"http://127.0.0.1:{port}", cookie)
    assert isinstance(first, bytes) and len(first) > 100  # viser's scene replay


def test_a_websocket_from_a_foreign_origin_is_refused_even_with_the_token(console):
    app, _ = console
    port = app.server.get_port()
    clients = len(app.server.get_clients())
    assert _websocket(port, f"/?token={app.token}", "http://evil.example.com") == 403
    assert _websocket(port, "/", f"http://127.0.0.1:{port}") == 403  # own origin, no token
    assert _websocket(port, "/?token=guess", f"http://localhost:{port}") == 403
    assert len(app.server.get_clients()) == clients


def _time_wait(port: int) -> bool:
    for line in Path("/proc/net/tcp").read_text().splitlines()[1:]:
        f = line.split()
        if f[3] == "06" and int(f[1].split(":")[1], 16) == port:
            return True
    return False


def test_a_console_restarts_at_once_on_the_port_it_just_left(console):
    # A browser connected while the console stops leaves the server's side of its
    # connection in TIME_WAIT for a minute; the restart must not call the port taken.
    app, _ = console
    first = ConsoleApp(app.session, port=0)
    port = first.server.get_port()
    assert isinstance(_websocket(port, f"/?token={first.token}", None), bytes)
    _get(port, f"/?token={first.token}")  # the server closes an HTTP reply's connection
    first.server.stop()
    assert _time_wait(port)
    second = ConsoleApp(app.session, port=port)
    try:
        assert second.server.get_port() == port
        assert _get(port, f"/?token={second.token}")[0] == 200
        assert second.token != first.token
    finally:
        second.server.stop()


def test_a_port_in_use_is_still_taken(console):
    app, _ = console
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(ConsoleError, match=f"port {port} on 127.0.0.1 is taken"):
            ConsoleApp(app.session, port=port)


@pytest.mark.parametrize("bad", [0.0, 5.0, float("nan")])
def test_a_bad_pixel_ratio_is_refused(console, bad):
    app, _ = console
    with pytest.raises(ConsoleError, match="pixel ratio"):
        ConsoleApp(app.session, port=0, pixel_ratio=bad)


def test_a_redraw_before_the_sim_step_keeps_the_new_target(console):
    # The UI thread's snapshot can come between the operator's move (whose preview is
    # drawn at once) and the sim thread's step that takes the command: its estimate is the
    # old one and must not be sent over the preview.
    app, wall = console
    _run(app, wall, 0.3)
    app._redraw(status=False)
    p_old = app.view.drawn_pose("phantom").tcp_world.copy()
    target = app.session.snapshot().target_m + np.array([0.03, 0.0, 0.0])
    app.set_target(target)
    assert app.session.snapshot().target_pending
    p_preview = app.view.drawn_pose("phantom").tcp_world.copy()
    assert p_preview[0] - p_old[0] == pytest.approx(0.03, abs=1e-3)
    app._redraw(status=False)  # no sim step yet
    assert app.view.drawn_pose("phantom").tcp_world == pytest.approx(p_preview, abs=1e-9)
    _run(app, wall, 0.01)
    assert not app.session.snapshot().target_pending
    app._redraw(status=False)
    assert app.view.drawn_pose("phantom").tcp_world == pytest.approx(p_preview, abs=5e-4)
