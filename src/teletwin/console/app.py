"""The operator console in the browser (viser): wires the session, the 3D view and the panels.

The page offers the 3D view (twin, phantom, translucent ghost, camera images on their image
planes, RGB-D cloud and fitted ball, a gizmo on the end-effector target), the camera view in
the paper's display modes with an opacity and a smoke control, the calibration workflow,
the force bars and plot, and the status. Only a browser holding the console's token, on the
console's own origin, may load the page or open its websocket
(:mod:`~teletwin.console.access`). viser's callbacks run on its threads; they queue
operator input into the :class:`~teletwin.console.session.ConsoleSession` and never step the
simulation. One UI thread redraws from snapshots at 30 Hz, and at once when a new target has
reached the phantom; a target move draws its phantom at once on the callback's thread (Zhu
eq. 7 needs no simulation step for it, see
:meth:`~teletwin.console.session.ConsoleSession.preview_phantom`).
"""

from __future__ import annotations

import collections
import math
import threading
import time
from collections.abc import Sequence
from typing import Any

import cv2
import numpy as np

from teletwin.console.access import new_token, start_gated
from teletwin.console.calibration import CalibrationWorkflow
from teletwin.console.calibration_panel import CalibrationPanel
from teletwin.console.display import DISPLAY_MODES, Compositor, DisplayMode, draw_markers
from teletwin.console.image_plane import ImagePlane, ViewerCamera, viewer_camera_for
from teletwin.console.listen import check_port_free, netloc
from teletwin.console.panels import Panels
from teletwin.console.process import SessionProcess
from teletwin.console.replay import ReplaySession
from teletwin.console.replay_panel import ReplayPanel
from teletwin.console.robot_view import robot_pose, robot_pose_from_tcp
from teletwin.console.scene_view import SceneView
from teletwin.console.session import ConsoleSession, ConsoleSnapshot
from teletwin.errors import ConsoleError

__all__ = ["ConsoleApp"]

_UI_PERIOD_S = 1.0 / 30.0
_STATUS_PERIOD_S = 0.25
_DEFAULT_VIEW = ((-0.9, -1.3, 1.5), (0.6, 0.0, 0.45))


class ConsoleApp:
    """The browser console around a running session.

    Args:
        session: a started :class:`~teletwin.console.process.SessionProcess` (what
            ``teletwin console`` runs) or in-process
            :class:`~teletwin.console.session.ConsoleSession` (tests that step it by hand),
            or a :class:`~teletwin.console.replay.ReplaySession` (``--replay``: the replay
            panel's slider, play and pause are added).
        host, port: where to serve (port 0: any free port).
        token: the token a browser needs (in :attr:`url`); None: a fresh random one.
        seed: seed of the calibration's random starts.
        pixel_ratio: canvas pixels per CSS pixel of the 3D view, carried in :attr:`url`
            (viser's ``fixedDpr``); None: the display's, adapted by viser. A browser that
            renders WebGL in software pays per pixel: 0.5 quarters its work.

    Raises:
        ConsoleError: the host is not an address of this machine, the port is taken, or
            ``pixel_ratio`` is not in [0.1, 4].
    """

    def __init__(
        self,
        session: ConsoleSession | SessionProcess | ReplaySession,
        *,
        host: str = "127.0.0.1",
        port: int = 8080,
        seed: int = 0,
        pixel_ratio: float | None = None,
        token: str | None = None,
    ) -> None:
        import viser

        if pixel_ratio is not None and not (
            math.isfinite(pixel_ratio) and 0.1 <= pixel_ratio <= 4.0
        ):
            raise ConsoleError(f"pixel ratio must be between 0.1 and 4, got {pixel_ratio}")
        self.pixel_ratio = pixel_ratio
        check_port_free(host, port)
        self.session = session
        self.token = new_token() if token is None else token
        self.server = start_gated(
            lambda: viser.ViserServer(
                host=host,
                port=port,
                label=f"teletwin console — {session.config.mission}",
                verbose=False,
            ),
            token=self.token,
            host=host,
        )
        if port and self.server.get_port() != port:
            self.server.stop()
            raise ConsoleError(f"port {port} on {host} was taken while starting; try --port 0")
        self.host = host
        # Dynamic shadows cost a software-rendered browser (no GPU) most of its frame time.
        self.server.scene.configure_default_lights(enabled=True, cast_shadow=False)
        snap = session.snapshot()
        scene = snap.twin_scene
        self.spec = scene.robot
        self.planes = {
            c: ImagePlane(scene.camera(c)) for c in ("left", "right") if c in scene.cameras
        }
        self.server.initial_camera.position = _DEFAULT_VIEW[0]
        self.server.initial_camera.look_at = _DEFAULT_VIEW[1]
        self.view = SceneView(self.server, scene, self.planes)
        self.compositor = Compositor()
        self.workflow = CalibrationWorkflow()
        self._ui_lock = threading.RLock()
        self._camera_dirty = True
        self._frame_key: tuple[str, int, int] | None = None
        self._target_resets = snap.target_resets
        self._decoded: dict[str, tuple[int, np.ndarray]] = {}
        self.frames_shown = 0
        self.gizmo_latency_s: collections.deque[float] = collections.deque(maxlen=2000)
        self._gizmo_in_s: float | None = None
        self.panels = Panels(self.server, self, snap)
        self.replay_panel = (
            ReplayPanel(self.server, session, view=self.view, panels=self.panels)
            if isinstance(session, ReplaySession)
            else None
        )
        self.calibration: CalibrationPanel
        with self.panels.calibration_folder:
            self.calibration = CalibrationPanel(
                self.server,
                self.workflow,
                twin=lambda: self.session.snapshot().twin_scene,
                apply=self.session.apply_calibration,
                notify=self.notify,
                changed=self.mark_camera_dirty,
                rng=np.random.default_rng(seed),
                applied=lambda: self.panels.set_mode("wireframe"),
                images=self.real_images,
                record=lambda r, clicks, applied: self.session.record_calibration(
                    r, clicks, applied=applied
                ),
            )
        self._shown_calibration_s: float | None = None  # a replay: the record shown
        self.calibration.next_click.on_update(lambda _e: self._follow_click_kind())
        self.gizmo = self.server.scene.add_transform_controls(
            "/target", scale=0.18, disable_rotations=True, position=snap.target_m
        )
        self.gizmo.on_update(self._on_gizmo)
        self.server.scene.on_click()(self._on_scene_click)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._looking_through = False
        self._next_plane_s = 0.0
        self._next_text_s = 0.0

    # ----------------------------------------------------------------- lifecycle
    @property
    def url(self) -> str:
        """The page's address, with the token (and the pixel ratio, if set)."""
        url = f"http://{netloc(self.host, self.server.get_port())}/?token={self.token}"
        return url if self.pixel_ratio is None else f"{url}&fixedDpr={self.pixel_ratio:g}"

    def start(self) -> None:
        """Start the UI thread (the session must be started already)."""
        self._thread = threading.Thread(target=self._loop, name="teletwin-ui", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        self.session.stop()
        self.server.stop()

    # ----------------------------------------------------------------- messages
    def notify(self, text: str, error: bool = False) -> None:
        """Show ``text`` on the page (the message line and a notification on every client)."""
        self.panels.message.content = ("⚠ " if error else "") + text
        for client in self.server.get_clients().values():
            client.add_notification(
                "Cannot do that" if error else "teletwin",
                text,
                auto_close_seconds=8.0 if error else 4.0,
                color="red" if error else "blue",
            )

    def mark_camera_dirty(self) -> None:
        self._camera_dirty = True

    # ----------------------------------------------------------------- operator input
    def _on_gizmo(self, _event: Any) -> None:
        self._target(np.asarray(self.gizmo.position, dtype=np.float64))

    def set_target(self, p_world: np.ndarray) -> None:
        """Move the gizmo and the target (keyboard nudges, Home)."""
        self.gizmo.position = p_world
        self._target(np.asarray(p_world, dtype=np.float64))

    def _target(self, p_world: np.ndarray) -> None:
        t_in = time.perf_counter()
        # Under the UI lock, so the UI thread cannot draw an estimate from before this
        # command over the preview (the page would get the old pose, not the new one).
        with self._ui_lock:
            self.session.command_target(p_world)
            preview = self.session.preview_phantom(p_world)
            if preview is None:
                self._gizmo_in_s = t_in  # the sim thread's next estimate draws it
                return
            self._draw_phantom(preview[0], self.panels.pitch_rad(), preview[1])
        self.gizmo_latency_s.append(time.perf_counter() - t_in)

    def nudge(self, d_world: tuple[float, float, float]) -> None:
        self.set_target(np.asarray(self.gizmo.position, dtype=np.float64) + np.asarray(d_world))

    def _on_scene_click(self, event: Any) -> None:
        cam = self.panels.camera.value
        plane = self.planes.get(cam)
        if plane is None:
            return
        uv = plane.ray_to_pixel(event.ray_origin, event.ray_direction)
        k = plane.camera.intrinsics
        if uv is None or not plane.in_image(uv):
            self.notify(
                f"that click is not on the {cam} camera image; press 'Look through camera' "
                "and click on the picture",
                True,
            )
            return
        self.calibration.click(cam, uv, size=(k.width, k.height))

    def _follow_click_kind(self) -> None:
        if not self.calibration.follow.value:
            return
        want: DisplayMode = "real" if self.calibration.click_kind() == "real point" else "virtual"
        if self.panels.mode.value != want:
            self.panels.mode.value = want
        self.mark_camera_dirty()

    def look_through_camera(self, client: Any) -> None:
        """Set ``client``'s view to the site camera's; hide the gizmo, whose handles would
        catch the clicks meant for the image (it sits in front of the camera)."""
        self.gizmo.visible = False
        self._looking_through = True
        self._camera_dirty = True
        cam = self.planes[self.panels.camera.value].camera
        pos, look_at, up, fov = viewer_camera_for(cam)
        with client.atomic():
            client.camera.fov = fov
            client.camera.position = pos
            client.camera.look_at = look_at
            client.camera.up_direction = up

    def free_view(self, client: Any) -> None:
        self.gizmo.visible = True
        self._looking_through = False
        with client.atomic():
            client.camera.fov = math.radians(50.0)
            client.camera.position = _DEFAULT_VIEW[0]
            client.camera.look_at = _DEFAULT_VIEW[1]
            client.camera.up_direction = (0.0, 0.0, 1.0)

    # ----------------------------------------------------------------- drawing
    def _loop(self) -> None:
        next_full = 0.0
        next_status = 0.0
        while not self._stop.is_set():
            if self.session.phantom_event.wait(timeout=_UI_PERIOD_S):
                self.session.phantom_event.clear()
                with self._ui_lock:
                    est = self.session.latest_phantom
                    if est is not None and not self.session.target_pending():
                        self._draw_phantom(est.position_m, self.panels.pitch_rad(), est.gripper_m)
                        if self._gizmo_in_s is not None:
                            self.gizmo_latency_s.append(time.perf_counter() - self._gizmo_in_s)
                            self._gizmo_in_s = None
            now = time.perf_counter()
            if now < next_full:
                continue
            next_full = now + _UI_PERIOD_S
            status = now >= next_status
            if status:
                next_status = now + _STATUS_PERIOD_S
            try:
                self._redraw(status=status)
            except ConsoleError as exc:
                self.notify(str(exc), True)

    def _draw_phantom(self, p: np.ndarray, pitch: float, opening: float) -> None:
        """Draw the phantom for a new target and send it now: viser otherwise holds a
        message pushed just after its last send for up to a 60 Hz window."""
        with self._ui_lock:
            sent = self.view.draw_robot(
                "phantom", robot_pose_from_tcp(self.spec, p, pitch, opening)
            )
        if sent:
            self.server.flush()

    def _show_recorded_calibration(self) -> None:
        """A replay: the calibration panel shows the estimate recorded by the playhead."""
        replay = self.session
        assert isinstance(replay, ReplaySession)
        try:
            recorded = replay.calibration_at(replay.t_s)
        except ConsoleError as exc:
            if self._shown_calibration_s != -math.inf:  # said once, not at 4 Hz
                self._shown_calibration_s = -math.inf
                self.notify(str(exc), True)
            return
        at_s = None if recorded is None else recorded[0]
        if at_s != self._shown_calibration_s:
            self._shown_calibration_s = at_s
            with self._ui_lock:
                self.calibration.show_recorded(recorded)

    def _redraw(self, *, status: bool) -> None:
        if self.replay_panel is not None:
            self.replay_panel.follow()
            self._show_recorded_calibration()
        with self._ui_lock:
            snap = self.session.snapshot(with_link=status)
            if snap.target_resets != self._target_resets:
                # This console began to command a remote site: its target is the arm's pose.
                self._target_resets = snap.target_resets
                self.gizmo.position = snap.target_m
                self.panels.pitch.value = round(math.degrees(snap.pitch_rad))
            if snap.twin_scene is not self.view._twin_scene:
                self.view.set_twin(snap.twin_scene)
                self._camera_dirty = True
            est = snap.estimate
            # A target still queued for the sim thread: the page shows its preview, which
            # this (older) estimate must not overwrite.
            if est is not None and not snap.target_pending:
                self.view.draw_robot(
                    "phantom",
                    robot_pose_from_tcp(self.spec, est.position_m, snap.pitch_rad, est.gripper_m),
                )
            if snap.state is not None:
                self.view.draw_robot(
                    "ghost", robot_pose(self.spec, snap.state.q_rad, snap.state.gripper_opening_m)
                )
        # Outside the lock: composing the camera view takes milliseconds, and an operator's
        # target move waits for this lock.
        self._redraw_camera(snap)
        now = time.perf_counter()
        if now >= self._next_text_s:
            self._next_text_s = now + 0.1
            self.panels.update_fast(snap)
        if status:
            self.panels.update_status(snap)

    def _frame(self, snap: ConsoleSnapshot, cam: str) -> np.ndarray | None:
        got = snap.images.get(cam)
        if got is None:
            return None
        msg = got[1]
        hit = self._decoded.get(cam)
        if hit is not None and hit[0] == msg.seq:
            return hit[1]
        img = msg.to_array()
        if img.ndim == 2:
            img = cv2.cvtColor(img, cv2.COLOR_GRAY2RGB)
        self._decoded[cam] = (msg.seq, img)
        return img

    def real_images(self, cameras: Sequence[str]) -> dict[str, np.ndarray]:
        """The latest real image of each of ``cameras`` that has one (for Auto)."""
        snap = self.session.snapshot()
        frames = {c: self._frame(snap, c) for c in cameras}
        return {c: img for c, img in frames.items() if img is not None}

    def _redraw_camera(self, snap: ConsoleSnapshot) -> None:
        cam = self.panels.camera.value
        got = snap.images.get(cam)
        seq = got[1].seq if got is not None else -1
        key = (cam, seq, id(snap.twin_scene))
        if key == self._frame_key and not self._camera_dirty:
            return
        self._frame_key = key
        self._camera_dirty = False
        mode = self.panels.mode.value
        if mode not in DISPLAY_MODES:
            mode = "real"
        scene = snap.twin_scene
        out = self.compositor.compose(
            mode,
            self._frame(snap, cam),
            scene,
            scene.camera(cam),
            opacity=float(self.panels.opacity.value),
        )
        marks = self.workflow.markers(cam, scene, virtual=mode == "virtual")
        out = draw_markers(out, marks)
        # The image plane in 3D matters when someone looks through the camera (to click on
        # it); otherwise once a second is enough and halves what the page must decode.
        now = time.perf_counter()
        if self._looking_through or now >= self._next_plane_s:
            self._next_plane_s = now + 1.0
            self.view.set_image(cam, out)
        self.panels.camera_image.image = out
        self.frames_shown += 1

    # ----------------------------------------------------------------- helpers for tests
    def screen_position(
        self, client: Any, camera: str, pixel: tuple[float, float]
    ) -> tuple[float, float]:
        """Where pixel ``pixel`` of ``camera``'s image plane appears on ``client``'s canvas,
        normalised to [0, 1] (x right, y down): multiply by the canvas size to click it."""
        cam = client.camera
        vc = ViewerCamera(
            np.asarray(cam.position), np.asarray(cam.wxyz), float(cam.fov), float(cam.aspect)
        )
        p = self.planes[camera].pixel_to_world(np.asarray(pixel, dtype=np.float64))
        xy = vc.project_normalised(p)
        return float(xy[0]), float(xy[1])

    def world_screen_position(self, client: Any, p_world: np.ndarray) -> tuple[float, float]:
        cam = client.camera
        vc = ViewerCamera(
            np.asarray(cam.position), np.asarray(cam.wxyz), float(cam.fov), float(cam.aspect)
        )
        xy = vc.project_normalised(p_world)
        return float(xy[0]), float(xy[1])
