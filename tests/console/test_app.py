"""The console app without a browser: its URL, and the phantom the page is sent.

The session is built on this thread and advanced by hand, so the order of a target move,
the sim thread's step and the UI thread's redraw is the test's to choose.
"""

import numpy as np
import pytest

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


def test_the_url_carries_the_pixel_ratio(console):
    app, _ = console
    assert app.url.startswith("http://127.0.0.1:")
    assert app.url.endswith("/?fixedDpr=0.5")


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
