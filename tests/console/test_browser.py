"""The console in a real browser: Playwright driving Debian's Chromium with software WebGL.

Skipped, with how to install Chromium, on a machine without it — except when ``CI=true``,
where these tests must run. Screenshots of every step go to ``test-artifacts/console/``.
Each page is a context of its own (its own cookies): the pages opened with the console's URL
hold its token, the others must be refused.
"""

from __future__ import annotations

import os
import shutil
import time
from pathlib import Path

import numpy as np
import pytest

from teletwin.scene.visibility import visible_features

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
ARTIFACTS = Path(__file__).resolve().parents[2] / "test-artifacts" / "console"
LEVER_DELAY_S = 1.0
_INSTALL = (
    "Chromium is not installed: the browser tests of the console need it. Install it with "
    "`sudo apt-get install -y chromium` (Debian) and `pip install 'playwright>=1.40'`."
)


def _require_browser() -> str:
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        missing = "playwright is not installed: pip install 'playwright>=1.40'"
    else:
        missing = None if CHROMIUM else _INSTALL
    if missing is None:
        return CHROMIUM  # type: ignore[return-value]
    if os.environ.get("CI") == "true":
        pytest.fail(f"CI=true requires the browser tests to run. {missing}")
    pytest.skip(missing)


@pytest.fixture(scope="module")
def browser():
    exe = _require_browser()
    from playwright.sync_api import sync_playwright

    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    with sync_playwright() as p:
        b = p.chromium.launch(
            executable_path=exe,
            args=[
                "--no-sandbox",
                "--disable-gpu",
                "--enable-unsafe-swiftshader",
                "--disable-background-networking",
            ],
        )
        yield b
        b.close()


def _console(mission: str, delay_s: float):
    from teletwin.console.app import ConsoleApp
    from teletwin.console.process import SessionProcess
    from teletwin.console.session import ConsoleConfig

    # Software WebGL on a shared CI core repaints slowly; 2 camera frames per second keep the
    # page responsive to the test's clicks (the 10 frames/s are measured in bench/).
    config = ConsoleConfig(mission=mission, delay_s=delay_s, image_rate_hz=2.0)
    session = SessionProcess(config)  # as `teletwin console` runs it
    session.start()
    app = ConsoleApp(session, port=0)
    app.start()
    return app


def _open(browser, app, name: str):
    page = browser.new_page(viewport={"width": 1100, "height": 700})
    page.goto(app.url)
    # connected once the server sees the client and the panel shows our first message
    deadline = time.monotonic() + 30
    while not app.server.get_clients() and time.monotonic() < deadline:
        time.sleep(0.1)
    page.get_by_text("Ready.").wait_for(timeout=30_000)
    client = next(iter(app.server.get_clients().values()))
    while client.camera.update_timestamp == 0.0 and time.monotonic() < deadline:
        time.sleep(0.1)
    time.sleep(1.0)
    page.screenshot(path=str(ARTIFACTS / f"{name}_loaded.png"))
    return page, client


def _canvas_shot(page) -> np.ndarray:
    import cv2

    png = page.locator("canvas").first.screenshot()
    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    return img


def _click_pixel(page, app, client, camera: str, uv) -> None:
    box = page.locator("canvas").first.bounding_box()
    x, y = app.screen_position(client, camera, (float(uv[0]), float(uv[1])))
    page.mouse.move(box["x"] + x * box["width"], box["y"] + y * box["height"])
    page.mouse.down()
    page.mouse.up()


@pytest.fixture(scope="module")
def lever(browser):
    app = _console("smoke-lever", LEVER_DELAY_S)
    page, client = _open(browser, app, "smoke_lever")
    yield app, page, client
    page.close()
    app.stop()


def test_without_the_token_the_page_shows_nothing_and_moves_nothing(browser, lever):
    app, _, _ = lever
    port = app.server.get_port()
    before = app.session.snapshot()
    clients = len(app.server.get_clients())
    page = browser.new_page(viewport={"width": 1100, "height": 700})  # no cookie
    try:
        response = page.goto(f"http://127.0.0.1:{port}/")
        assert response is not None and response.status == 403
        assert "a token is needed" in page.inner_text("body")
        assert page.locator("canvas").count() == 0
        # viser's page connects and takes shortcuts within a second or two: give a page
        # without the token 3 s, then press the target shortcut, and wait 2 s more
        time.sleep(3.0)
        for _ in range(5):
            page.keyboard.press("k")
        time.sleep(2.0)
        page.screenshot(path=str(ARTIFACTS / "no_token.png"))
        after = app.session.snapshot()
        assert len(app.server.get_clients()) == clients
        assert after.targets_taken == before.targets_taken
        assert np.array_equal(after.target_m, before.target_m)
    finally:
        page.close()


def _serve_page(html: bytes):
    """Serve ``html`` at ``http://127.0.0.1:PORT/`` (a free port) from a thread; the server."""
    import http.server
    import threading

    class Page(http.server.BaseHTTPRequestHandler):
        def do_GET(self) -> None:
            self.send_response(200)
            self.send_header("Content-Type", "text/html")
            self.send_header("Content-Length", str(len(html)))
            self.end_headers()
            self.wfile.write(html)

        def log_message(self, format: str, *args: object) -> None:
            del format, args  # quiet: no line per request

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Page)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    return server


def test_a_foreign_page_cannot_open_the_websocket_even_with_the_token(browser, lever):
    # What another site's page could do: open the console's websocket from its own origin.
    # It is served from 127.0.0.1 (another port): Chromium itself blocks a public page's
    # connection to 127.0.0.1 (Local Network Access), other browsers do not, and only a
    # local page shows that the console's own check refuses it.
    import viser

    app, _, _ = lever
    port = app.server.get_port()
    clients = len(app.server.get_clients())
    html = f"""<html><body><script>
      window.result = "pending";
      const ws = new WebSocket("ws://127.0.0.1:{port}/?token={app.token}",
                               ["viser-v{viser.__version__}"]);
      ws.onopen = () => {{ window.result = "open"; }};
      ws.onclose = (e) => {{ if (window.result === "pending") window.result = "closed"; }};
    </script></body></html>"""
    other = _serve_page(html.encode())
    page = browser.new_page()
    try:
        page.goto(f"http://127.0.0.1:{other.server_address[1]}/")
        page.wait_for_function("window.result !== 'pending'", timeout=15_000)
        assert page.evaluate("window.result") == "closed"
        assert len(app.server.get_clients()) == clients
    finally:
        page.close()
        other.shutdown()
        other.server_close()


def test_page_shows_the_twin_and_a_camera_image(lever, wait_until):
    app, page, _ = lever

    # WebGL can fail silently: a blank canvas is one colour. The twin's solids, the robots
    # and the grid give hundreds of distinct colours (a slow machine draws them later).
    def colours() -> int:
        return len(np.unique(_canvas_shot(page).reshape(-1, 3) // 8, axis=0))

    assert wait_until(lambda: colours() > 100, 30), f"canvas looks blank ({colours()} colours)"
    assert len(app.view._twin_nodes) == len(app.session.snapshot().twin_scene.geoms())
    img = page.get_by_role("img").last
    assert wait_until(lambda: app.frames_shown > 3, 10)
    import cv2

    cam = cv2.imdecode(np.frombuffer(img.screenshot(), np.uint8), cv2.IMREAD_COLOR)
    assert cam.std() > 10, "the camera view is blank"
    page.screenshot(path=str(ARTIFACTS / "smoke_lever_camera.png"))


def test_six_clicked_pairs_estimate_and_apply_align_the_wireframe(lever, wait_until):
    app, page, client = lever
    world = app.session.world
    truth, nominal = world.true_scene(), world.scene
    page.get_by_role("button", name="Look through camera").click()
    assert wait_until(
        lambda: np.allclose(
            client.camera.position, nominal.camera("left").position_world, atol=1e-3
        ),
        10,
    )
    time.sleep(1.0)
    feats = {n: truth.feature(n) for n in nominal.features() if n.startswith("lever.base_corner")}
    names = [f.name for f in visible_features(feats, truth.camera("left"))][:6]
    assert len(names) == 6
    for i, name in enumerate(names):
        real_uv = truth.camera("left").project_pixels(truth.feature(name).p_world[None])[0]
        model_uv = nominal.camera("left").project_pixels(nominal.feature(name).p_world[None])[0]
        _click_pixel(page, app, client, "left", real_uv)
        assert wait_until(lambda: app.workflow.pending_real is not None, 10), f"click {i} lost"
        _click_pixel(page, app, client, "left", model_uv)
        assert wait_until(lambda i=i: len(app.workflow.pairs) == i + 1, 10), f"pair {i + 1} lost"
        assert app.workflow.pairs[-1].feature == name
    page.screenshot(path=str(ARTIFACTS / "smoke_lever_pairs.png"))
    before = app.workflow.misalignment_px(app.session.snapshot().twin_scene)
    page.get_by_role("button", name="Estimate").click()
    assert wait_until(lambda: app.workflow.result is not None, 60)
    page.get_by_text("estimate ± σ").first.wait_for(timeout=10_000)
    result = app.workflow.result
    assert result is not None and result.rms_px_after < 0.5 * result.rms_px_before
    page.screenshot(path=str(ARTIFACTS / "smoke_lever_estimate.png"))
    page.get_by_role("button", name="Apply to twin").click()
    assert wait_until(lambda: app.session.snapshot().twin_sources == ("calibration",), 10)
    after = app.workflow.misalignment_px(app.session.snapshot().twin_scene)
    # the clicks are the true corners (to the mouse's 0.3 px): the overlay lands on them
    assert before > 3.0 and after < 1.0
    assert wait_until(lambda: app.panels.mode.value == "wireframe" and not app._camera_dirty, 5)
    time.sleep(1.0)
    page.screenshot(path=str(ARTIFACTS / "smoke_lever_applied.png"))
    page.get_by_text("Overlay off the clicked points").first.wait_for(timeout=10_000)


def test_clicks_off_the_image_say_what_to_do(lever, wait_until):
    app, page, _ = lever
    box = page.locator("canvas").first.bounding_box()
    page.get_by_role("button", name="Free 3D view").click()
    time.sleep(1.0)
    page.mouse.move(box["x"] + 0.35 * box["width"], box["y"] + 0.93 * box["height"])  # floor
    page.mouse.down()
    page.mouse.up()
    assert wait_until(lambda: "not on the left camera image" in app.panels.message.content, 10), (
        app.panels.message.content
    )


def test_the_phantom_moves_at_once_and_the_ghost_after_the_delay(lever, wait_until):
    app, page, client = lever
    page.get_by_role("button", name="Free 3D view").click()
    time.sleep(0.5)
    s0 = app.session.snapshot()
    p0, g0 = s0.estimate.position_m.copy(), s0.estimate.ghost_position_m.copy()
    view0 = np.asarray(client.camera.position).copy()
    for _ in range(5):
        page.keyboard.press("k")  # target −x by 1 cm (a keyboard shortcut)
    assert wait_until(lambda: app.session.snapshot().target_m[0] < p0[0] - 0.04, 20)
    # the shortcut moves the target only, not the viewer (viser flies it on W/A/S/D/Q/E
    # and the arrows)
    time.sleep(0.3)
    assert np.linalg.norm(np.asarray(client.camera.position) - view0) < 1e-6
    # the phantom has moved 4 cm (its lag model follows within ~0.1 s), the ghost not yet:
    # its newest state is stamped before the site could have had the first nudge, sent
    # after s0 and τ = 1 s on the way (simulated time: a slow machine only simulates less)
    assert wait_until(lambda: p0[0] - app.session.snapshot().estimate.position_m[0] > 0.04, 20)
    s1 = app.session.snapshot()
    assert s1.estimate.ghost_t_s < s0.t_s + LEVER_DELAY_S
    assert abs(g0[0] - s1.estimate.ghost_position_m[0]) < 0.005
    page.screenshot(path=str(ARTIFACTS / "target_moved.png"))

    def ghost_moved() -> bool:
        return g0[0] - app.session.snapshot().estimate.ghost_position_m[0] > 0.04

    assert wait_until(ghost_moved, 20)
    page.screenshot(path=str(ARTIFACTS / "ghost_followed.png"))


@pytest.fixture(scope="module")
def ball(browser):
    app = _console("space-ball", 0.2)
    page, client = _open(browser, app, "space_ball")
    yield app, page, client
    page.close()
    app.stop()


def _bar_values(page) -> list[float]:
    bars = page.get_by_role("progressbar")
    return [float(bars.nth(i).get_attribute("aria-valuenow") or "nan") for i in range(bars.count())]


def test_force_bars_react_when_the_gripper_closes_on_the_ball(ball, wait_until):
    app, page, _ = ball
    twin = app.session.snapshot().twin_scene
    centre = twin.T_world_object("ball").translation()
    app.set_target(centre)  # as a gizmo drag would
    assert wait_until(
        lambda: np.linalg.norm(app.session.snapshot().estimate.position_m - centre) < 0.003, 10
    )
    time.sleep(0.5)
    open_bars = _bar_values(page)
    assert open_bars and all(abs(v - 50.0) < 1.0 for v in open_bars)
    page.get_by_text("Contact:").first.scroll_into_view_if_needed()
    page.screenshot(path=str(ARTIFACTS / "ball_open.png"))
    page.get_by_role("button", name="Close").click()
    assert wait_until(lambda: app.session.snapshot().force.case == 4, 10)
    # the bars are 50 % at zero force; a 6 N squeeze on ±10 N bars moves one by ~30 %
    assert wait_until(lambda: max(abs(v - 50.0) for v in _bar_values(page)) > 15.0, 10)
    page.get_by_text("grasped").first.wait_for(timeout=10_000)
    page.get_by_text("grasped").first.scroll_into_view_if_needed()
    page.screenshot(path=str(ARTIFACTS / "ball_closed.png"))


def test_a_console_on_a_served_site_shows_who_commands_and_the_site_lost(
    browser, served_site, wait_until
):
    # `teletwin console --site`: the page says who commands, hands control over with its
    # buttons, and shows the site lost after kill -9 of the site's process.
    from teletwin.console.app import ConsoleApp
    from teletwin.console.process import SessionProcess
    from teletwin.console.session import ConsoleConfig
    from teletwin.missions import RemoteSite

    site = served_site("smoke-lever")
    remote = RemoteSite(site.endpoint, site_id="t", name="ann", connect_timeout_s=30.0)
    session = SessionProcess(
        ConsoleConfig(mission="smoke-lever", delay_s=0.1, image_rate_hz=2.0, site=remote)
    )
    session.start(timeout_s=120.0)
    app = ConsoleApp(session, port=0)
    app.start()
    page = None
    try:
        page, _ = _open(browser, app, "remote")
        page.get_by_text("you command").first.wait_for(timeout=30_000)
        page.screenshot(path=str(ARTIFACTS / "remote_you_command.png"))
        page.get_by_role("button", name="Release control").click()
        page.get_by_text("nobody commands").first.wait_for(timeout=30_000)
        page.get_by_role("button", name="Take control").click()
        page.get_by_text("you command").first.wait_for(timeout=30_000)
        site.kill()
        page.get_by_text("site lost — commands withheld").first.wait_for(timeout=30_000)
        page.screenshot(path=str(ARTIFACTS / "remote_site_lost.png"))
    finally:
        if page is not None:
            page.close()
        app.stop()
