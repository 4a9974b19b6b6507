"""Console benchmark (issue 6): target move → phantom on the page, camera frame rate, two clients.

A real Chromium (software WebGL) loads the console of the smoke-lever site running in real
time (τ = 0.1 s, camera streamed at 10 frames/s, 640×480). What the page receives is read
from the websocket frames Playwright observes, decoded as viser's wire format (16-byte
header, zstd msgpack), so each measurement ends when the page has the update:

- **target → phantom**: a keyboard nudge of the target (the W/S shortcut, the same path as
  a gizmo drag: client event → server → session → phantom → page) to the first frame moving
  ``/phantom/finger_l``. Start = just before Playwright sends the key; end = Playwright's
  relay of the frame to Python, an upper bound of its arrival in the page.
- **camera view**: frames of the camera image the page receives per second, while the
  site simulates.
- **two clients**: the same latency with a second browser page connected, and the frame
  rate the second page receives meanwhile.

Writes ``bench/results/console.json``. Timing on a shared machine is noisy: rerun quietly.
"""

from __future__ import annotations

import json
import os
import platform
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np

RESULTS = Path(__file__).parent / "results" / "console.json"
_TRIALS = 40
_RATE_WINDOW_S = 10.0


def _decode(payload: bytes) -> list[dict[str, Any]]:
    import msgspec
    import zstandard

    n_inner = int.from_bytes(payload[:8], "little")
    n_comp = int.from_bytes(payload[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(
        payload[16 : 16 + n_comp], max_output_size=n_inner
    )
    return msgspec.msgpack.decode(inner)["messages"]


class _Frames:
    """Websocket frames one page received: (relay time, decoded messages)."""

    def __init__(self, page: Any) -> None:
        self.rows: list[tuple[float, bytes]] = []
        page.on("websocket", lambda ws: ws.on("framereceived", self._got))

    def _got(self, payload: bytes | str) -> None:
        if isinstance(payload, bytes):
            self.rows.append((time.perf_counter(), payload))

    def since(self, t0: float) -> list[tuple[float, list[dict[str, Any]]]]:
        return [(t, _decode(p)) for t, p in self.rows if t >= t0]


def _phantom_x(msgs: list[dict[str, Any]]) -> float | None:
    for m in msgs:
        if m.get("type") == "SetPositionMessage" and m.get("name") == "/phantom/finger_l":
            return float(m["position"][0])
    return None


def _camera_updates(msgs: list[dict[str, Any]], image_uuid: str) -> int:
    n = 0
    for m in msgs:
        ours = m.get("type") == "GuiUpdateMessage" and m.get("uuid") == image_uuid
        if ours and "_data" in m.get("updates", {}):
            n += 1
    return n


def _latencies(page: Any, frames: _Frames, x0: float) -> list[float]:
    out = []
    x = x0
    for k in range(_TRIALS):
        key, dx = ("w", 0.01) if k % 2 == 0 else ("s", -0.01)
        t0 = time.perf_counter()
        page.keyboard.press(key)
        page.wait_for_timeout(250)
        got = None
        for t, msgs in frames.since(t0):
            px = _phantom_x(msgs)
            if px is not None and (px - x) * np.sign(dx) > 0.005:
                got = t - t0
                x = px
                break
        if got is not None:
            out.append(got)
    return out


def _rate(frames: _Frames, image_uuid: str, page: Any) -> float:
    t0 = time.perf_counter()
    page.wait_for_timeout(_RATE_WINDOW_S * 1000)
    n = sum(_camera_updates(m, image_uuid) for _, m in frames.since(t0))
    return n / (time.perf_counter() - t0)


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


def main() -> dict[str, Any]:
    os.environ.setdefault("MUJOCO_GL", "egl")
    from playwright.sync_api import sync_playwright

    from teletwin.console.app import ConsoleApp
    from teletwin.console.session import ConsoleConfig, ConsoleSession
    from teletwin.link.clock import WallClock

    exe = shutil.which("chromium")
    if exe is None:
        raise SystemExit("bench console needs Chromium: sudo apt-get install -y chromium")
    session = ConsoleSession(ConsoleConfig(mission="smoke-lever", delay_s=0.1), wall=WallClock())
    session.start()
    app = ConsoleApp(session, port=0)
    app.start()
    image_uuid = app.panels.camera_image._impl.uuid
    result: dict[str, Any] = {"machine": platform.platform(), "cpus": os.cpu_count()}
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(
                executable_path=exe,
                args=["--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader"],
            )
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            frames = _Frames(page)
            page.goto(app.url)
            page.get_by_text("Ready.").wait_for(timeout=60_000)
            page.wait_for_timeout(3000)
            x0 = float(session.snapshot().estimate.position_m[0])  # type: ignore[union-attr]
            one = _latencies(page, frames, x0)
            rate_one = _rate(frames, image_uuid, page)
            sim_rate = _sim_rate(session)
            page2 = browser.new_page(viewport={"width": 1280, "height": 800})
            frames2 = _Frames(page2)
            page2.goto(app.url)
            page2.get_by_text("Ready.").wait_for(timeout=60_000)
            page2.wait_for_timeout(3000)
            x1 = float(session.snapshot().estimate.position_m[0])  # type: ignore[union-attr]
            t_two = time.perf_counter()
            two = _latencies(page, frames, x1)
            seen_by_second = sum(_phantom_x(m) is not None for _, m in frames2.since(t_two))
            rate_two = _rate(frames2, image_uuid, page2)
            browser.close()
        snap = session.snapshot()
        result.update(
            {
                "target_to_phantom_one_client": _stats(one),
                "target_to_phantom_two_clients": _stats(two),
                "camera_fps_page_one_client": rate_one,
                "camera_fps_second_page_two_clients": rate_two,
                "site_camera_rate_hz": session.config.image_rate_hz,
                "sim_real_time_factor": sim_rate,
                "second_page_phantom_updates_during_trials": seen_by_second,
                "sim_dropped_s": snap.pace.dropped_s,
                "server_side_target_to_phantom": _stats(list(app.gizmo_latency_s)),
                "targets": {"p95_ms": 50.0, "camera_fps": 10.0},
                "method": "keyboard nudge of the target (W/S) in Chromium; end = first "
                "websocket frame moving /phantom/finger_l as relayed by Playwright",
            }
        )
    finally:
        app.stop()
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
