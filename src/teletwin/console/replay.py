"""A recorded console session as the console's session: ``teletwin console --replay FILE``.

:class:`ReplaySession` reads a recording made by the console (:mod:`teletwin.console.recording`)
and answers :meth:`~ReplaySession.snapshot` with the :class:`ConsoleSnapshot` of a playhead
time — the same type the live session gives, so :class:`~teletwin.console.app.ConsoleApp`
draws it unchanged: the twin (its calibration and perception updates replayed), phantom and
ghost, the camera images, the force plot, the status. The playhead plays at the wall clock's
pace, pauses, and seeks anywhere in the recording (the replay panel's slider).

At a playhead time t every field is the newest recorded value with log time ≤ t: the
operator's target, the phantom estimate, the smoke and the streamed camera at 50 Hz
(``/console/view``); the site state and the virtual force at 100 Hz; images, events, twin
updates as they arrived; the link counters at 10 Hz. The RGB-D frames the operator scanned
are there as the cloud the recording holds (:meth:`ReplaySession.rgbd_at`); the frame itself
(its depth image) is not recorded, so ``rgbd`` stays None. A console of a site on another
machine recorded who commanded, the site's presence and the transfers on their way
(``/console/remote``): ``remote`` is that view, and the page shows its Site panel. A replay
takes no commands.

The file is read by index (:class:`~teletwin.record.RecordingIndex`): opening reads the
index, the settings, the twin's updates and the events; a snapshot reads the few messages it
shows, the force plot the blocks of force messages its window spans (a few kept). A 30-minute
session (≈ 300 MB) replays in bounded memory and scrubs by seeking.
"""

from __future__ import annotations

import bisect
import math
import threading
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from teletwin.calibrate import CalibrationResult, Correspondence
from teletwin.clock import Clock
from teletwin.console.pacing import PaceReport
from teletwin.console.session import ConsoleConfig, ConsoleSnapshot, RemoteView
from teletwin.errors import ConsoleError, TeletwinError
from teletwin.geometry import SE3
from teletwin.link import CameraImage, SiteState, TransferProgress
from teletwin.master import ContactCase, ForceSample, PhantomEstimate
from teletwin.perception import BallEstimate
from teletwin.record import (
    DecodedMesh,
    RecordingIndex,
    decode_compressed_image,
    decode_frame_transforms,
    decode_point_cloud,
    decode_scene_meshes,
)
from teletwin.scene import Scene, load_world

__all__ = ["ReplaySession", "RgbdView"]

FloatArray = npt.NDArray[np.float64]

_SETTINGS = "/console/settings"
_VIEW = "/console/view"
_STATE = "/site/state"
_FORCE = "/master/force"
_EVENTS = "/master/events"
_TWIN = "/twin/updates"
_CALIBRATION = "/calibration"
_LINK = "/link/stats"
_REMOTE = "/console/remote"
_SCENE = "/twin/scene"
_IMAGES = "/site/camera/"
_CLOUD = "/site/rgbd/cloud"
_TF = "/tf"
_SPEEDS = (0.25, 0.5, 1.0, 2.0, 4.0)
_DECODED_IMAGES = 16  # camera images kept decoded (a few per camera)
_BLOCK = 512  # force messages decoded together for the force plot (5 s at 100 Hz)
_FORCE_BLOCKS = 8  # blocks kept: the plot's 10 s window and more


def _arr(v: Any) -> FloatArray:
    """A recorded list as float64 (None, JSON's NaN, back to NaN)."""
    return np.asarray([math.nan if x is None else x for x in v], dtype=np.float64)


def _mean(v: list[float | None]) -> float:
    """The mean of a recorded force pair, as numpy's (None, JSON's NaN, is NaN)."""
    return float(np.mean(_arr(v))) if len(v) != 2 else (_num(v[0]) + _num(v[1])) / 2


def _num(v: Any) -> float:
    return math.nan if v is None else float(v)


@dataclass(frozen=True)
class RgbdView:
    """What the console showed of an RGB-D frame it scanned: the cloud, and the ball it fitted.

    Attributes:
        t_s: the frame's arrival, s (recording time).
        points_world_m: (N, 3) the recorded cloud (every 4th point of the frame's), world, m.
        rgb: (N, 3) uint8 colours, or None.
        ball: (centre (3,) world m, radius m) of the ball fitted to it and applied to the
            twin (the perception update that followed it), None if none followed by then.
    """

    t_s: float
    points_world_m: FloatArray
    rgb: npt.NDArray[np.uint8] | None
    ball: tuple[FloatArray, float] | None


def _state(m: dict[str, Any]) -> SiteState:
    return SiteState(
        seq=int(m["seq"]),
        t_s=float(m["stamp_s"]),
        q_rad=_arr(m["q_rad"]),
        qd_rad_per_s=_arr(m["qd_rad_per_s"]),
        T_world_ee=SE3(_arr(m["wxyz_xyz_world_ee"])),
        gripper_opening_m=float(m["gripper_opening_m"]),
        finger_force_n=_arr(m["finger_force_n"]),
        wrist_wrench_n_nm=_arr(m["wrist_wrench_n_nm"]),
        task_state=dict(m["task_state"]),
        executed_command_seq=m["executed_command_seq"],
        holding=bool(m["holding"]),
    )


def _force(m: dict[str, Any]) -> ForceSample:
    case = int(m["case"])
    return ForceSample(
        finger_n=_arr(m["virtual_finger_n"]),
        total_n=_arr(m["total_n"]),
        case=ContactCase(case) if case else None,
    )


def _ball(values: dict[str, float]) -> tuple[FloatArray, float] | None:
    """(centre, radius) of a perception update's ball (``<name>.position.x`` …)."""
    radius = [k for k in values if k.endswith(".radius")]
    if not radius:
        return None
    name = radius[0].removesuffix(".radius")
    try:
        c = np.array([values[f"{name}.position.{a}"] for a in "xyz"], dtype=np.float64)
    except KeyError:
        return None
    return c, values[radius[0]]


def _remote(m: dict[str, Any] | None) -> RemoteView | None:
    if m is None:
        return None
    return RemoteView(
        endpoint=str(m["endpoint"]),
        me=str(m["me"]),
        announced=bool(m["announced"]),
        commander=m["commander"],
        commanding=bool(m["commanding"]),
        site_lost=bool(m["site_lost"]),
        back_s=m["back_s"],
        losses=int(m["losses"]),
        transfers=tuple((str(what), TransferProgress(**p)) for what, p in m["transfers"]),
        withheld={str(k): int(v) for k, v in m["withheld"].items()},
        note=str(m["note"]),
    )


def _same_mesh(obj: Any, m: DecodedMesh) -> bool:
    """Whether a scene's mesh object is the recorded triangle list (same vertices, faces)."""
    mesh = obj.mesh
    return (
        mesh.faces.shape == m.faces.shape
        and np.array_equal(mesh.faces, m.faces)
        and mesh.vertices_m.shape == m.vertices_m.shape
        and np.array_equal(mesh.vertices_m, m.vertices_m)
    )


def _estimate(m: dict[str, Any] | None) -> PhantomEstimate | None:
    if m is None:
        return None
    ghost = m["ghost_position_m"]
    return PhantomEstimate(
        t_s=float(m["t_s"]),
        position_m=_arr(m["position_m"]),
        gripper_m=float(m["gripper_m"]),
        correction_m=_arr(m["correction_m"]),
        ghost_position_m=None if ghost is None else _arr(ghost),
        ghost_gripper_m=m["ghost_gripper_m"],
        ghost_t_s=m["ghost_t_s"],
        tau_s=m["tau_s"],
    )


class ReplaySession:
    """A console recording, played back (see the module docstring).

    Args:
        path: the ``.mcap`` file ``teletwin console`` recorded.
        wall: the clock playback is paced on (tests inject one).
        cache_bytes: decompressed chunks of the file kept for the next reads, bytes.

    Raises:
        ConsoleError: the file cannot be read, or is not a console recording (the reason
            and the file named in one line).
    """

    def __init__(self, path: str | Path, *, wall: Clock, cache_bytes: int = 8 << 20) -> None:
        self.path = Path(path)
        self.wall = wall
        try:
            self.index = RecordingIndex(self.path, cache_bytes=cache_bytes)
        except TeletwinError as exc:
            raise ConsoleError(f"cannot replay {self.path}: {exc}") from None
        try:
            self._open()
        except BaseException:
            self.index.close()
            raise
        self.phantom_event = threading.Event()  # never set: the snapshot draws the phantom
        self.latest_phantom: PhantomEstimate | None = None
        self._lock = threading.Lock()
        self._at_s = self.start_s
        self._playing_since: float | None = None
        self.speed = 1.0

    def _open(self) -> None:
        ix = self.index
        n_settings = len(ix.times_s(_SETTINGS))
        views = ix.times_s(_VIEW)
        if n_settings == 0 or not views:
            raise ConsoleError(
                f"cannot replay {self.path}: it is not a recording of `teletwin console` "
                "(no /console/settings or /console/view messages)"
            )
        self.settings: dict[str, Any] = dict(ix.json(_SETTINGS, n_settings - 1))
        try:
            self.config = ConsoleConfig(
                mission=self.settings["mission"],
                delay_s=_num(self.settings["delay_s"]),
                site_lag_s=_num(self.settings["site_lag_s"]),
                seed=int(self.settings["seed"]),
                force_history_s=float(self.settings["force_history_s"]),
            )
            self.world = load_world(self.config.mission)
        except (TeletwinError, KeyError, TypeError, ValueError) as exc:
            raise ConsoleError(f"cannot replay {self.path}: bad console settings ({exc})") from None
        self._force_t = np.asarray(ix.times_s(_FORCE), dtype=np.float64)
        self._force_blocks: OrderedDict[int, tuple[FloatArray, FloatArray]] = OrderedDict()
        self._events = [(t, str(m["name"]), float(m["t_s"])) for t, m in ix.iter_json(_EVENTS)]
        self._event_t = [t for t, _, _ in self._events]
        self._fits: list[tuple[float, dict[str, float]]] = []  # perception updates
        self._scene_t, self._scenes, self._sources = self._twin_scenes()
        self._clouds: dict[int, RgbdView] = {}
        self._T_world_sensor: dict[str, SE3] = {}
        self.cameras: dict[str, str] = {}  # camera → its image topic (the RGB-D sensor apart)
        rgbd = [c for c in self.world.scene.cameras if c == "rgbd"]
        for topic in ix.topics:
            parts = topic.removeprefix(_IMAGES).split("/")
            image = topic.startswith(_IMAGES) and len(parts) == 2 and parts[1] == "image"
            if image and parts[0] not in rgbd:
                self.cameras[parts[0]] = topic
        self._decoded: OrderedDict[tuple[str, int], CameraImage] = OrderedDict()
        self._last: dict[str, tuple[int, Any]] = {}
        self.start_s = views[0]
        self.end_s = max(views[-1], ix.end_s or views[-1])

    def _twin_scenes(self) -> tuple[list[float], list[Scene], list[tuple[str, ...]]]:
        """The twin after each of its changes (one Scene object each, as live): its updates
        (calibration, perception) from ``/twin/updates``, and the mesh objects the design
        data lacks (a reconstructed surface) from the ``/twin/scene`` recorded with them."""
        changes: list[tuple[float, int, Any]] = [
            (t_s, 0, u) for t_s, u in self.index.iter_json(_TWIN)
        ]
        for i, t_s in enumerate(self.index.times_s(_SCENE)):
            meshes = [
                m
                for m in decode_scene_meshes(self.index.data(_SCENE, i))
                if m.entity.startswith("twin/")
                and m.entity.removeprefix("twin/") not in self.world.scene.objects
            ]
            if meshes:
                changes.append((t_s, 1, meshes))
        changes.sort(key=lambda c: (c[0], c[1]))
        scene: Scene = self.world.scene
        times, scenes = [-math.inf], [scene]
        sources: list[tuple[str, ...]] = [()]
        for t_s, kind, change in changes:
            if kind == 0:
                u = change
                where = "calibration result" if u["source"] == "calibration" else u["source"]
                values = {k: float(v) for k, v in u["values"].items()}
                scene = scene.with_values(values, where=where)
                sources.append((*sources[-1], str(u["source"])))
                if u["source"] == "perception":
                    self._fits.append((t_s, values))
            else:
                for m in change:
                    name = m.entity.removeprefix("twin/")
                    old = scene.objects.get(name)
                    if old is not None and old.mesh is not None and _same_mesh(old, m):
                        continue  # the scene was recorded again for another change
                    scene = scene.with_mesh_object(
                        name, m.T_world_geom.apply(m.vertices_m), m.faces, rgba=m.rgba
                    )
                if scene is scenes[-1]:
                    continue
                sources.append(sources[-1])  # not a twin update: the live history has none
            times.append(t_s)
            scenes.append(scene)
        return times, scenes, sources

    def times_s(self, topic: str) -> list[float]:
        """Log times of a recorded topic's messages, s (``/console/view``, ``/site/state``,
        a camera's images …)."""
        return self.index.times_s(topic)

    def _at(self, topic: str, t_s: float) -> Any | None:
        """``topic``'s newest decoded message at or before ``t_s`` (the last one decoded is
        kept: a paused playhead decodes nothing again)."""
        i = self.index.index(topic, t_s)
        if i < 0:
            return None
        hit = self._last.get(topic)
        if hit is not None and hit[0] == i:
            return hit[1]
        value = self.index.json(topic, i)
        self._last[topic] = (i, value)
        return value

    # ----------------------------------------------------------------- the playhead
    @property
    def t_s(self) -> float:
        """The playhead, s (recording time)."""
        with self._lock:
            return self._now()

    def _now(self) -> float:
        if self._playing_since is None:
            return self._at_s
        t = self._at_s + self.speed * (self.wall.now_s() - self._playing_since)
        if t >= self.end_s:  # the end: stop there
            self._at_s, self._playing_since = self.end_s, None
            return self.end_s
        return t

    @property
    def playing(self) -> bool:
        with self._lock:
            self._now()
            return self._playing_since is not None

    def play(self) -> None:
        """Play from the playhead (from the start once at the end)."""
        with self._lock:
            if self._playing_since is None:
                if self._at_s >= self.end_s:
                    self._at_s = self.start_s
                self._playing_since = self.wall.now_s()

    def pause(self) -> None:
        with self._lock:
            self._at_s = self._now()
            self._playing_since = None

    def seek(self, t_s: float) -> None:
        """Move the playhead to ``t_s`` (clamped to the recording); playing goes on from there."""
        if not math.isfinite(t_s):
            raise ConsoleError(f"a replay time must be finite, got {t_s!r}")
        with self._lock:
            self._at_s = min(max(float(t_s), self.start_s), self.end_s)
            if self._playing_since is not None:
                self._playing_since = self.wall.now_s()

    def set_speed(self, speed: float) -> None:
        """Play at ``speed`` × the wall clock, one of 0.25, 0.5, 1, 2, 4."""
        if speed not in _SPEEDS:
            raise ConsoleError(f"replay speed must be one of {list(_SPEEDS)}, got {speed!r}")
        with self._lock:
            self._at_s = self._now()
            if self._playing_since is not None:
                self._playing_since = self.wall.now_s()
            self.speed = float(speed)

    # ----------------------------------------------------------------- the session's face
    def start(self) -> None:
        """Nothing to start: the recording is read."""

    def stop(self) -> None:
        """Pause and close the file."""
        self.pause()
        with self._lock:
            self.index.close()

    def snapshot(self, *, with_link: bool = False) -> ConsoleSnapshot:
        """The console as it was at the playhead."""
        return self.snapshot_at(self.t_s, with_link=with_link)

    def snapshot_at(
        self, t_s: float, *, with_link: bool = True, with_images: bool = True
    ) -> ConsoleSnapshot:
        """The console as it was at recording time ``t_s`` (clamped to the recording;
        ``with_images=False``: without the camera images, for the status alone)."""
        t_s = min(max(t_s, self.start_s), self.end_s)
        with self._lock:  # the UI thread and viser's callbacks share the file and the caches
            iv = max(self.index.index(_VIEW, t_s), 0)
            view = self._at(_VIEW, self.index.times_s(_VIEW)[iv])
            state = self._at(_STATE, t_s)
            force = self._at(_FORCE, t_s)
            link = self._at(_LINK, t_s) if with_link else None
            remote = self._at(_REMOTE, t_s)
            images: dict[str, tuple[float, CameraImage]] = {}
            for cam, topic in self.cameras.items() if with_images else ():
                i = self.index.index(topic, t_s)
                if i >= 0:
                    images[cam] = (self.index.times_s(topic)[i], self._image(cam, topic, i))
        assert view is not None
        n_events = bisect.bisect_right(self._event_t, t_s + 1e-12)
        k = bisect.bisect_right(self._scene_t, t_s + 1e-12) - 1
        return ConsoleSnapshot(
            t_s=t_s,
            pace=PaceReport(0, 0.0, 0.0, self.wall.now_s()),
            target_m=_arr(view["target_m"]),
            pitch_rad=float(view["pitch_rad"]),
            gripper_m=float(view["gripper_m"]),
            gripper_closed=bool(view["gripper_closed"]),
            estimate=_estimate(view["estimate"]),
            state=None if state is None else _state(state),
            force=None if force is None else _force(force),
            images=images,
            rgbd=None,
            events=tuple((name, site_t) for _t, name, site_t in self._events[:n_events]),
            twin_scene=self._scenes[k],
            twin_sources=self._sources[k],
            smoke_beta_per_m=float(view["smoke_beta_per_m"]),
            stream_camera=str(view["stream_camera"]),
            ball_lift_m=_num(view["ball_lift_m"]),
            link=None if link is None else dict(link),
            max_force_n=float(self.settings["max_force_n"]),
            target_pending=False,
            targets_taken=int(view["targets_taken"]),
            finger_force_xyz_n=_arr(view["finger_force_xyz_n"]),
            remote=_remote(remote),
            # The page moves its gizmo when this changes: whenever the recorded target does.
            target_resets=hash((*view["target_m"], view["pitch_rad"])),
        )

    def rgbd_at(self, t_s: float) -> RgbdView | None:
        """The newest RGB-D frame scanned at or before ``t_s`` as the console showed it (its
        cloud in the world, the ball fitted to it), None before the first."""
        with self._lock:
            i = self.index.index(_CLOUD, t_s)
            if i < 0:
                return None
            view = self._clouds.get(i)
            if view is None:
                self._clouds.clear()  # one cloud at a time: tens of thousands of points
                view = self._clouds[i] = self._cloud(i)
        ball = None
        nxt = self.index.times_s(_CLOUD)[i + 1 : i + 2]
        for t_fit, values in self._fits:  # the fit that followed this frame, by t_s
            if view.t_s <= t_fit <= t_s and not (nxt and t_fit >= nxt[0]):
                ball = _ball(values)
                break
        return RgbdView(view.t_s, view.points_world_m, view.rgb, ball)

    def _cloud(self, i: int) -> RgbdView:
        cloud = decode_point_cloud(self.index.data(_CLOUD, i))
        T = self._sensor_pose(cloud.frame_id)
        t = self.index.times_s(_CLOUD)[i]
        return RgbdView(t, T.apply(cloud.points_m), cloud.rgb, None)

    def _sensor_pose(self, frame_id: str) -> SE3:
        """The sensor's pose in the world: the /tf message the recording wrote with the
        sensor's first frame (at the same time), else the twin's camera of that name."""
        T = self._T_world_sensor.get(frame_id)
        if T is not None:
            return T
        clouds, tfs = self.index.times_s(_CLOUD), self.index.times_s(_TF)
        j = self.index.index(_TF, clouds[0]) if clouds else -1
        while j >= 0 and tfs[j] >= clouds[0] - 1e-9 and T is None:
            T = decode_frame_transforms(self.index.data(_TF, j)).get(frame_id)
            j -= 1
        if T is None:
            T = self.world.scene.camera(frame_id.removeprefix("camera/")).T_world_camera
        self._T_world_sensor[frame_id] = T
        return T

    def _image(self, cam: str, topic: str, i: int) -> CameraImage:
        key = (cam, i)
        img = self._decoded.get(key)
        if img is not None:
            self._decoded.move_to_end(key)
            return img
        d = decode_compressed_image(self.index.data(topic, i))
        fmt = "jpeg" if d.format == "jpeg" else "png"
        img = CameraImage(seq=i, t_s=d.t_s, camera=cam, encoding=fmt, data=d.data)
        self._decoded[key] = img
        if len(self._decoded) > _DECODED_IMAGES:
            self._decoded.popitem(last=False)
        return img

    def force_history(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(t_s, virtual, measured) mean finger force over the ``force_history_s`` up to the
        playhead, N (the recorded /master/force at 100 Hz)."""
        t = self.t_s
        hi = int(np.searchsorted(self._force_t, t + 1e-12, side="right"))
        lo = int(np.searchsorted(self._force_t, t - self.config.force_history_s, side="left"))
        if hi <= lo:
            z = np.zeros(0)
            return z, z, z
        with self._lock:
            blocks = [self._force_block(b) for b in range(lo // _BLOCK, (hi - 1) // _BLOCK + 1)]
        v = np.concatenate([b[0] for b in blocks])
        m = np.concatenate([b[1] for b in blocks])
        k = lo - (lo // _BLOCK) * _BLOCK
        return self._force_t[lo:hi], v[k : k + hi - lo], m[k : k + hi - lo]

    def _force_block(self, b: int) -> tuple[FloatArray, FloatArray]:
        """Mean virtual and measured finger force of /master/force messages ``b·512`` …
        ``b·512 + 511``, N (decoded once; the newest blocks kept)."""
        hit = self._force_blocks.get(b)
        if hit is not None:
            self._force_blocks.move_to_end(b)
            return hit
        v, m = [], []
        for i in range(b * _BLOCK, min((b + 1) * _BLOCK, len(self._force_t))):
            f = self.index.json(_FORCE, i)
            v.append(_mean(f["virtual_finger_n"]))
            m.append(_mean(f["measured_finger_n"]))
        got = self._force_blocks[b] = (np.asarray(v), np.asarray(m))
        if len(self._force_blocks) > _FORCE_BLOCKS:
            self._force_blocks.popitem(last=False)
        return got

    def force_limit_n(self) -> float:
        """The site's contact force limit the live console judged against, N (NaN: a
        remote site's, or a recording from before it was recorded)."""
        return _num(self.settings.get("force_limit_n"))

    def _read_only(self, *_args: Any, **_kwargs: Any) -> None:
        raise ConsoleError("this is a replay of a recorded session: it takes no commands")

    command_target = _read_only
    set_smoke = _read_only
    set_streaming = _read_only
    request_rgbd = _read_only
    take_control = _read_only
    release_control = _read_only

    def apply_calibration(self, result: CalibrationResult) -> None:
        self._read_only(result)

    def record_calibration(
        self, result: CalibrationResult, clicks: Sequence[Correspondence], *, applied: bool
    ) -> None:
        """Nothing: a replay records nothing."""
        del result, clicks, applied

    def calibration_at(self, t_s: float) -> tuple[float, CalibrationResult, bool] | None:
        """The newest calibration recorded on ``/calibration`` at or before ``t_s``: its
        time, the result and whether it was applied to the twin; None before the first
        (or in a recording without one).

        Raises:
            ConsoleError: that record is not a calibration result (the file and time named).
        """
        i = self.index.index(_CALIBRATION, t_s)
        if i < 0:
            return None
        at_s = self.index.times_s(_CALIBRATION)[i]
        record = self._at(_CALIBRATION, t_s) or {}
        try:
            result = CalibrationResult.from_json(record["result"])
        except (TeletwinError, KeyError, TypeError) as exc:
            raise ConsoleError(
                f"{self.path}: the calibration recorded at {at_s:.3f} s does not read: {exc}"
            ) from None
        return at_s, result, bool(record.get("applied", True))

    def apply_ball(self, ball: BallEstimate) -> None:
        self._read_only(ball)

    def stream_camera(self, camera: str) -> None:
        """Show ``camera``: every recorded camera's images are there already."""
        if camera not in self.world.scene.cameras:
            raise ConsoleError(
                f"unknown camera {camera!r}; valid: {sorted(self.world.scene.cameras)}"
            )

    def preview_phantom(self, p_world: npt.ArrayLike) -> None:
        del p_world

    def target_pending(self) -> bool:
        return False
