"""The console's session in a process of its own: the simulated site and the master's loop
off the console's interpreter.

:class:`SessionProcess` runs a :class:`~teletwin.console.session.ConsoleSession` in a child
process (``spawn``) and offers the same methods to the console. The 1 kHz loop of the site,
the link and the master station is Python: sharing one interpreter lock with viser's
websocket thread, it held every message to and from the page (measured in
``bench/README.md``: target → phantom sent, server side, p95 72 → 20 ms; on the page, p95
660 → 175 ms). Here the child sends a snapshot whenever a new target reaches the phantom and
otherwise at 60 Hz; images, the RGB-D frame and the twin travel only when they change.
Commands go the other way, checked here first so a bad one raises at once, as with the
in-process session. The child is started with ``spawn``: a script that creates a
:class:`SessionProcess` needs the usual ``if __name__ == "__main__":`` guard.
"""

from __future__ import annotations

import contextlib
import math
import multiprocessing as mp
import threading
import time
from collections.abc import Sequence
from dataclasses import replace
from multiprocessing.connection import Connection
from typing import Any

import numpy as np
import numpy.typing as npt

from teletwin.calibrate import CalibrationResult, Correspondence
from teletwin.console.session import (
    ConsoleConfig,
    ConsoleSession,
    ConsoleSnapshot,
    check_camera,
    check_control,
    check_rgbd,
    check_smoke,
    check_target,
    preview_phantom,
)
from teletwin.errors import ConsoleError
from teletwin.master import PhantomEstimate
from teletwin.perception import BallEstimate
from teletwin.scene import load_world

__all__ = ["SessionProcess"]

FloatArray = npt.NDArray[np.float64]

_SNAPSHOT_PERIOD_S = 1.0 / 60.0
_SLOW_PERIOD_S = 0.1  # link counters and the force plot


def _serve(config: ConsoleConfig, conn: Connection) -> None:
    """The child: build the session, then advance it on the wall clock, take commands and
    send snapshots until told to stop or the parent goes away."""
    import os
    import signal

    # Ctrl-C reaches the whole process group; the console stops this child itself.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.environ.setdefault("MUJOCO_GL", "egl")
    from teletwin.clock import WallClock

    cs = ConsoleSession(config, wall=WallClock())
    try:
        cs.start(threaded=False)
    except BaseException as exc:  # reported by the parent's start()
        conn.send(("failed", f"{type(exc).__name__}: {exc}"))
        return
    conn.send(("ready", {"force_limit_n": cs.force_limit_n()}))
    sent_scene: object = None
    sent_images: dict[str, int] = {}
    sent_rgbd_t: float | None = None
    next_snap = next_slow = 0.0
    try:
        while True:
            while conn.poll():
                op, args, kwargs = conn.recv()
                if op == "stop":
                    return
                try:
                    getattr(cs, op)(*args, **kwargs)
                except ConsoleError as exc:  # checked by the parent; a race at most
                    conn.send(("error", str(exc)))
            steps = cs.advance().steps
            now = time.perf_counter()
            moved = cs.phantom_event.is_set()
            if moved or now >= next_snap:
                cs.phantom_event.clear()
                next_snap = now + _SNAPSHOT_PERIOD_S
                slow = now >= next_slow
                if slow:
                    next_slow = now + _SLOW_PERIOD_S
                snap = cs.snapshot(with_link=slow)
                images = {c: v for c, v in snap.images.items() if sent_images.get(c) != v[1].seq}
                sent_images.update({c: v[1].seq for c, v in images.items()})
                rgbd = snap.rgbd if snap.rgbd is not None and snap.rgbd[0] != sent_rgbd_t else None
                if rgbd is not None:
                    sent_rgbd_t = rgbd[0]
                scene = snap.twin_scene if snap.twin_scene is not sent_scene else None
                sent_scene = snap.twin_scene
                light = replace(snap, images=images, rgbd=rgbd, twin_scene=scene)  # type: ignore[arg-type]
                history = cs.force_history() if slow else None
                conn.send(("snap", (light, moved, history)))
            if steps == 0:
                time.sleep(0.0005)
    except (BrokenPipeError, EOFError, ConnectionResetError):
        return  # the console went away
    finally:
        cs.stop()


class SessionProcess:
    """A :class:`~teletwin.console.session.ConsoleSession` running in a child process.

    Args:
        config: the session settings.

    The methods are those of :class:`ConsoleSession` that the console uses; they raise the
    same :class:`ConsoleError` for bad input, at once.
    """

    def __init__(self, config: ConsoleConfig) -> None:
        self.config = config
        self.world = load_world(config.mission)
        self.phantom_event = threading.Event()
        self.latest_phantom: PhantomEstimate | None = None
        self._lock = threading.Lock()
        self._snap: ConsoleSnapshot | None = None
        self._history: tuple[FloatArray, FloatArray, FloatArray] = (
            np.zeros(0),
            np.zeros(0),
            np.zeros(0),
        )
        self._force_limit_n = math.nan
        self._targets_given = 0
        self._conn: Connection | None = None
        self._proc: Any = None
        self._reader: threading.Thread | None = None
        self._failure: str | None = None

    # ----------------------------------------------------------------- lifecycle
    def start(self, *, timeout_s: float = 60.0) -> None:
        """Start the child and wait until its site is built and its first snapshot is in.

        Raises:
            ConsoleError: the simulated site could not be built or did not answer.
        """
        if self._proc is not None:
            return
        ctx = mp.get_context("spawn")
        here, there = ctx.Pipe()
        self._proc = ctx.Process(
            target=_serve, args=(self.config, there), name="teletwin-site", daemon=True
        )
        self._proc.start()
        there.close()
        what = "the session with the site" if self.config.site is not None else "the simulated site"
        self._conn = here
        if not here.poll(timeout_s):
            self.stop()
            raise ConsoleError(f"{what} did not start within {timeout_s:g} s")
        kind, info = here.recv()
        if kind != "ready":
            self.stop()
            raise ConsoleError(f"{what} did not start: {info}")
        self._force_limit_n = float(info["force_limit_n"])
        self._take(*self._recv_snap(timeout_s))
        self._reader = threading.Thread(target=self._read, name="teletwin-site-rx", daemon=True)
        self._reader.start()

    def stop(self) -> None:
        """Stop the child (it releases its renderer) and the reader."""
        conn, proc = self._conn, self._proc
        self._conn = None
        if conn is not None:
            with contextlib.suppress(BrokenPipeError, OSError):
                conn.send(("stop", (), {}))
        if proc is not None:
            proc.join(timeout=5.0)
            if proc.is_alive():
                proc.terminate()
                proc.join(timeout=2.0)
        if self._reader is not None:
            self._reader.join(timeout=2.0)
            self._reader = None
        if conn is not None:
            conn.close()

    def _recv_snap(self, timeout_s: float) -> tuple[Any, bool, Any]:
        assert self._conn is not None
        end = time.monotonic() + timeout_s
        while self._conn.poll(max(0.0, end - time.monotonic())):
            kind, payload = self._conn.recv()
            if kind == "snap":
                return payload
        raise ConsoleError("the simulated site sent no snapshot")

    def _read(self) -> None:
        conn = self._conn
        try:
            while conn is not None and not conn.closed:
                kind, payload = conn.recv()
                if kind == "snap":
                    self._take(*payload)
                elif kind == "error":
                    self._failure = payload
        except (EOFError, OSError):
            if self._conn is not None:  # not a stop() of ours
                self._failure = "the simulated site's process ended"

    def _take(
        self,
        light: ConsoleSnapshot,
        moved: bool,
        history: tuple[FloatArray, FloatArray, FloatArray] | None,
    ) -> None:
        with self._lock:
            old = self._snap
            if old is not None:
                images = {**old.images, **light.images}
                light = replace(
                    light,
                    images=images,
                    rgbd=light.rgbd if light.rgbd is not None else old.rgbd,
                    twin_scene=light.twin_scene if light.twin_scene is not None else old.twin_scene,
                    link=light.link if light.link is not None else old.link,
                )
            self._snap = light
            if history is not None:
                self._history = history
        if moved and light.targets_taken >= self._targets_given:
            self.latest_phantom = light.estimate
            self.phantom_event.set()

    # ----------------------------------------------------------------- operator input
    def _send(self, op: str, *args: Any, **kwargs: Any) -> None:
        conn = self._conn
        if conn is None:
            raise ConsoleError("the console session has not been started; call start() first")
        if self._failure is not None:
            raise ConsoleError(f"the simulated site stopped: {self._failure}")
        try:
            conn.send((op, args, kwargs))
        except (BrokenPipeError, OSError) as exc:
            raise ConsoleError(f"the simulated site's process is gone ({exc})") from exc

    def command_target(
        self,
        p_world: npt.ArrayLike | None = None,
        *,
        pitch_rad: float | None = None,
        closed: bool | None = None,
    ) -> None:
        """See :meth:`ConsoleSession.command_target`."""
        p = check_target(p_world, pitch_rad)
        with self._lock:
            self._targets_given += 1
            self._send("command_target", p, pitch_rad=pitch_rad, closed=closed)

    def preview_phantom(self, p_world: npt.ArrayLike) -> tuple[FloatArray, float] | None:
        snap = self._snap
        return preview_phantom(
            self.config.effective_site_lag_s, None if snap is None else snap.estimate, p_world
        )

    def target_pending(self) -> bool:
        snap = self._snap
        return snap is None or snap.targets_taken < self._targets_given

    def set_smoke(self, beta_per_m: float) -> None:
        self._send("set_smoke", check_smoke(beta_per_m))

    def set_streaming(self, on: bool) -> None:
        self._send("set_streaming", bool(on))

    def stream_camera(self, camera: str) -> None:
        check_camera(self.world.scene, camera)
        self._send("stream_camera", camera)

    def request_rgbd(self) -> None:
        check_rgbd(self.world.scene, self.config.mission)
        self._send("request_rgbd")

    def take_control(self) -> None:
        """See :meth:`ConsoleSession.take_control` (checked on the newest snapshot)."""
        snap = self._snap
        check_control(None if snap is None else snap.remote, take=True)
        self._send("take_control")

    def release_control(self) -> None:
        """See :meth:`ConsoleSession.release_control`."""
        snap = self._snap
        check_control(None if snap is None else snap.remote, take=False)
        self._send("release_control")

    def apply_calibration(self, result: CalibrationResult) -> None:
        self._send("apply_calibration", result)

    def record_calibration(
        self, result: CalibrationResult, clicks: Sequence[Correspondence], *, applied: bool
    ) -> None:
        """See :meth:`ConsoleSession.record_calibration` (the child holds the recording)."""
        self._send("record_calibration", result, tuple(clicks), applied=applied)

    def apply_ball(self, ball: BallEstimate) -> None:
        self._send("apply_ball", ball)

    # ----------------------------------------------------------------- reading
    def snapshot(self, *, with_link: bool = False) -> ConsoleSnapshot:
        """The newest snapshot from the child (its link counters are at most 0.1 s old,
        whatever ``with_link``)."""
        del with_link
        if self._failure is not None:
            raise ConsoleError(f"the simulated site stopped: {self._failure}")
        snap = self._snap
        if snap is None:
            raise ConsoleError("the console session has not been started; call start() first")
        pending = snap.targets_taken < self._targets_given
        return snap if pending == snap.target_pending else replace(snap, target_pending=pending)

    def force_history(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        with self._lock:
            return self._history

    def force_limit_n(self) -> float:
        return self._force_limit_n
