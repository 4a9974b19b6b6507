"""Console benchmark (issue 6): target move → phantom on the page, camera frame rate, two clients.

A real Chromium (software WebGL) loads the console of the smoke-lever site running in real
time (τ = 0.1 s, camera streamed at 10 frames/s, 640×480). Everything is timed inside the
page, on its own clock (``performance.now()``), by a probe script injected before viser's
client starts (:data:`_PROBE_JS`):

- it wraps ``window.Worker`` so it sees every batch of decoded messages viser's websocket
  worker hands the page's main thread — the moment an update is on the page;
- it timestamps each key press (capture phase, before viser's handler);
- after a batch moves the phantom it waits for the next animation frame to finish — the
  moment the update is drawn;
- it counts the camera image's ``<img>`` source changes — frames actually shown.

Measurements:

- **target → phantom**: a keyboard nudge of the target (the I/K shortcut, the same path as
  a gizmo drag: client event → server → session → phantom → page) to the first batch that
  moves ``/phantom/finger_l`` (on the page), and to the end of the frame that draws it.
- **camera view**: camera images the page receives, and shows, per second while the site
  simulates.
- **two clients**: the same with a second page connected.

Nothing is relayed to Python per frame (an earlier version listened to Playwright's
websocket events; relaying every frame as base64 cost the benchmark process most of a core,
on a 2-core machine that also runs the site and the browser).

Writes ``bench/results/console.json``. Timing on a shared machine is noisy: rerun quietly.
"""

from __future__ import annotations

import json
import os
import platform
import shutil
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

RESULTS = Path(__file__).parent / "results" / "console.json"
_TRIALS = 40
_RATE_WINDOW_S = 10.0
_MOVE_M = 0.01

_PROBE_JS = """
(() => {
  const rec = { keys: [], phantom: [], drawn: [], images: [], shown: [] };
  window.__tt = rec;
  window.addEventListener("keydown", () => rec.keys.push(performance.now()), true);
  const Base = window.Worker;
  window.Worker = class extends Base {
    constructor(...args) {
      super(...args);
      this.addEventListener("message", (event) => {
        const d = event.data;
        if (!d || d.type !== "message_batch") return;
        const t = performance.now();
        for (const m of d.messages) {
          if (m.type === "SetPositionMessage" && m.name === "/phantom/finger_l") {
            const i = rec.phantom.length;
            rec.phantom.push([t, m.position[0]]);
            // Our frame callback runs first in the frame; the render happens in the
            // same frame, so the task queued from it runs once the frame is done.
            requestAnimationFrame(() => setTimeout(() => { rec.drawn[i] = performance.now(); }, 0));
          } else if (m.type === "GuiUpdateMessage" && m.uuid === window.__ttImage
                     && m.updates && "_data" in m.updates) {
            rec.images.push(t);
          }
        }
      });
    }
  };
  new MutationObserver((muts) => {
    for (const mu of muts) {
      const el = mu.target;
      if (el.tagName === "IMG" && el.src.startsWith("blob:")) rec.shown.push(performance.now());
    }
  }).observe(document, { subtree: true, attributes: true, attributeFilter: ["src"] });
})();
"""


def _now(page: Any) -> float:
    return float(page.evaluate("performance.now()"))


def _latencies(page: Any, x0: float) -> tuple[list[float], list[float]]:
    """Nudge the target ``_TRIALS`` times; (key → on the page, key → drawn), s."""
    for k in range(_TRIALS):
        page.keyboard.press("i" if k % 2 == 0 else "k")
        page.wait_for_timeout(300)
    rec = page.evaluate("window.__tt")
    keys = rec["keys"][-_TRIALS:]
    phantom, drawn = rec["phantom"], rec["drawn"]
    on_page, on_screen = [], []
    x = x0
    for k, t_key in enumerate(keys):
        sign = 1.0 if k % 2 == 0 else -1.0
        for i, (t, px) in enumerate(phantom):
            if t >= t_key and (px - x) * sign > _MOVE_M / 2:
                on_page.append((t - t_key) / 1000)
                if i < len(drawn) and drawn[i] is not None:
                    on_screen.append((drawn[i] - t_key) / 1000)
                x = px
                break
    return on_page, on_screen


def _rates(page: Any) -> dict[str, float]:
    """Camera images received and shown per second over ``_RATE_WINDOW_S``."""
    t0 = _now(page)
    page.wait_for_timeout(_RATE_WINDOW_S * 1000)
    t1 = _now(page)
    rec = page.evaluate("window.__tt")
    span_s = (t1 - t0) / 1000
    got = sum(t0 <= t <= t1 for t in rec["images"])
    shown = sum(t0 <= t <= t1 for t in rec["shown"])
    return {"received_fps": got / span_s, "shown_fps": shown / span_s}


def _stats(v: list[float]) -> dict[str, float]:
    a = 1000 * np.asarray(v)
    if a.size == 0:
        return {"n": 0}
    return {
        "n": int(a.size),
        "p50_ms": float(np.percentile(a, 50)),
        "p95_ms": float(np.percentile(a, 95)),
        "max_ms": float(a.max()),
    }


def _open(browser: Any, url: str, image_uuid: str) -> Any:
    page = browser.new_page(viewport={"width": 1280, "height": 800})
    page.add_init_script(f"window.__ttImage = {json.dumps(image_uuid)};")
    page.add_init_script(_PROBE_JS)
    page.goto(url)
    page.get_by_text("Ready.").wait_for(timeout=60_000)
    page.wait_for_timeout(3000)
    return page


class _Sweep:
    """Drives the target around a 4 cm circle at 30 Hz (0.25 rev/s) from a thread, so the
    arm moves in the camera's view and every camera frame differs: viser sends an image
    only when it changed, so a still scene would measure nothing."""

    def __init__(self, app: Any, centre_m: np.ndarray) -> None:
        self.app, self.centre_m = app, centre_m
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> _Sweep:
        self._thread.start()
        return self

    def __exit__(self, *_exc: object) -> None:
        self._stop.set()
        self._thread.join()
        self.app.set_target(self.centre_m)

    def _run(self) -> None:
        t0 = time.perf_counter()
        while not self._stop.wait(1 / 30):
            a = 2 * np.pi * 0.25 * (time.perf_counter() - t0)
            self.app.set_target(self.centre_m + 0.04 * np.array([np.cos(a) - 1, np.sin(a), 0]))


def _run(
    exe: str, pixel_ratio: float | None, *, site: bool = True, in_process: bool = False
) -> dict[str, Any]:
    """One console, one or two pages. ``site=False``: the simulated site is stopped once the
    page has loaded (the phantom still answers the target, the ghost stands still) and only
    the one-client latency is measured — the floor of the browser and the console server
    on this machine, without the simulation competing for its cores. ``in_process``: the
    session runs on a thread of the console's process (as before the split), not in its
    own process."""
    from playwright.sync_api import sync_playwright

    from teletwin.clock import WallClock
    from teletwin.console.app import ConsoleApp
    from teletwin.console.process import SessionProcess
    from teletwin.console.session import ConsoleConfig, ConsoleSession

    config = ConsoleConfig(mission="smoke-lever", delay_s=0.1)
    session: Any = (
        SessionProcess(config) if in_process is False else ConsoleSession(config, wall=WallClock())
    )
    session.start()
    app = ConsoleApp(session, port=0, pixel_ratio=pixel_ratio)
    app.start()
    image_uuid = app.panels.camera_image._impl.uuid
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(
                executable_path=exe,
                args=[
                    "--no-sandbox",
                    "--disable-gpu",
                    "--enable-unsafe-swiftshader",
                    "--disable-background-networking",
                ],
            )
            page = _open(browser, app.url, image_uuid)
            x0 = float(session.snapshot().estimate.position_m[0])  # type: ignore[union-attr]
            home = np.asarray(session.snapshot().target_m, dtype=np.float64)
            if not site:
                session.stop()
                one, one_drawn = _latencies(page, x0)
                browser.close()
                return {
                    "pixel_ratio": pixel_ratio,
                    "site": "stopped after the page loaded",
                    "target_to_phantom_on_page_one_client": _stats(one),
                    "target_to_phantom_drawn_one_client": _stats(one_drawn),
                }
            one, one_drawn = _latencies(page, x0)
            with _Sweep(app, home):
                page.wait_for_timeout(1000)
                rate_one = _rates(page)
            sim_rate = _sim_rate(session)
            page2 = _open(browser, app.url, image_uuid)
            x1 = float(session.snapshot().estimate.position_m[0])  # type: ignore[union-attr]
            n2 = len(page2.evaluate("window.__tt.phantom"))
            two, two_drawn = _latencies(page, x1)
            seen_by_second = len(page2.evaluate("window.__tt.phantom")) - n2
            with _Sweep(app, home):
                page.wait_for_timeout(1000)
                rate_two = _rates(page2)
            browser.close()
        snap = session.snapshot()
        return {
            "pixel_ratio": pixel_ratio,
            "site": "simulating in real time",
            "session": "in the console's process" if in_process else "own process",
            "url": app.url,
            "target_to_phantom_on_page_one_client": _stats(one),
            "target_to_phantom_drawn_one_client": _stats(one_drawn),
            "target_to_phantom_on_page_two_clients": _stats(two),
            "target_to_phantom_drawn_two_clients": _stats(two_drawn),
            "camera_fps_one_client": rate_one,
            "camera_fps_second_page_two_clients": rate_two,
            "site_camera_rate_hz": session.config.image_rate_hz,
            "sim_real_time_factor": sim_rate,
            "second_page_phantom_updates_during_trials": seen_by_second,
            "sim_dropped_s": snap.pace.dropped_s,
            "server_side_target_to_phantom": _stats(list(app.gizmo_latency_s)),
        }
    finally:
        app.stop()


def main() -> dict[str, Any]:
    os.environ.setdefault("MUJOCO_GL", "egl")
    exe = shutil.which("chromium")
    if exe is None:
        raise SystemExit("bench console needs Chromium: sudo apt-get install -y chromium")
    result: dict[str, Any] = {
        "machine": platform.platform(),
        "cpus": os.cpu_count(),
        "browser": "Debian Chromium, --disable-gpu: WebGL in SwiftShader on the same cores",
        "runs": [_run(exe, None), _run(exe, 0.5), _run(exe, 0.5, in_process=True)],
        "floor_without_site": _run(exe, 0.5, site=False, in_process=True),
        "targets": {"p95_ms": 50.0, "camera_fps": 10.0},
        "method": "keyboard nudge of the target (I/K) in Chromium; timed in the page by an "
        "injected probe: key press → first decoded batch moving /phantom/finger_l (on page) → "
        "end of the frame drawing it (drawn); camera frames counted while the target sweeps",
    }
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))
    return result


def _sim_rate(session: Any) -> float:
    """Simulated seconds per wall second over 3 s (1.0 = keeping up with real time)."""
    t0, s0 = time.perf_counter(), session.snapshot().t_s
    time.sleep(3.0)
    return (session.snapshot().t_s - s0) / (time.perf_counter() - t0)


if __name__ == "__main__":
    main()
