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
updates as they arrived; the link counters at 10 Hz. A replay shows no RGB-D frame and no
remote site's control panel (``rgbd`` and ``remote`` are None), and takes no commands.
"""

from __future__ import annotations

import bisect
import itertools
import math
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from teletwin.calibrate import CalibrationResult
from teletwin.clock import Clock
from teletwin.console.pacing import PaceReport
from teletwin.console.session import ConsoleConfig, ConsoleSnapshot
from teletwin.errors import ConsoleError, TeletwinError
from teletwin.geometry import SE3
from teletwin.link import CameraImage, SiteState
from teletwin.master import ContactCase, ForceSample, PhantomEstimate
from teletwin.perception import BallEstimate
from teletwin.record import decode_compressed_image, read_recording
from teletwin.scene import Scene, load_world

__all__ = ["ReplaySession"]

FloatArray = npt.NDArray[np.float64]

_TOPICS = (
    "/console/settings",
    "/console/view",
    "/site/state",
    "/master/force",
    "/master/events",
    "/twin/updates",
    "/link/stats",
)
_IMAGES = "/site/camera/"
_SPEEDS = (0.25, 0.5, 1.0, 2.0, 4.0)


def _arr(v: Any) -> FloatArray:
    """A recorded list as float64 (None, JSON's NaN, back to NaN)."""
    return np.asarray([math.nan if x is None else x for x in v], dtype=np.float64)


def _num(v: Any) -> float:
    return math.nan if v is None else float(v)


class _Track:
    """One topic's messages in log-time order, looked up by time."""

    def __init__(self, rows: Sequence[tuple[float, Any]]) -> None:
        self.t_s = [t for t, _ in rows]
        self.values = [v for _, v in rows]

    def index(self, t_s: float) -> int:
        """Index of the newest message at or before ``t_s``, −1 before the first."""
        return bisect.bisect_right(self.t_s, t_s + 1e-12) - 1

    def at(self, t_s: float) -> Any | None:
        i = self.index(t_s)
        return self.values[i] if i >= 0 else None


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

    Raises:
        ConsoleError: the file cannot be read, or is not a console recording (the reason
            and the file named in one line).
    """

    def __init__(self, path: str | Path, *, wall: Clock) -> None:
        self.path = Path(path)
        self.wall = wall
        try:
            rec = read_recording(self.path, topics=_TOPICS, raw_prefixes=(_IMAGES,))
        except TeletwinError as exc:
            raise ConsoleError(f"cannot replay {self.path}: {exc}") from None
        self.recording = rec
        head = rec.last("/console/settings")
        views = rec.json("/console/view")
        if head is None or not views:
            raise ConsoleError(
                f"cannot replay {self.path}: it is not a recording of `teletwin console` "
                "(no /console/settings or /console/view messages)"
            )
        self.settings: dict[str, Any] = dict(head)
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
        self._view = _Track(views)
        self._states = _Track(rec.json("/site/state"))
        self._forces = _Track(rec.json("/master/force"))
        self._events = _Track(rec.json("/master/events"))
        self._links = _Track(rec.json("/link/stats"))
        self._images: dict[str, _Track] = {}
        for topic, rows in rec.raw.items():
            parts = topic.removeprefix(_IMAGES).split("/")
            if len(parts) == 2 and parts[1] == "image":
                self._images[parts[0]] = _Track(rows)
        self._force_t = np.asarray(self._forces.t_s, dtype=np.float64)
        self._force_v = np.asarray(
            [np.mean(_arr(m["virtual_finger_n"])) for m in self._forces.values], dtype=np.float64
        )
        self._force_m = np.asarray(
            [np.mean(_arr(m["measured_finger_n"])) for m in self._forces.values],
            dtype=np.float64,
        )
        self._scenes, self._sources = self._twin_scenes(rec.json("/twin/updates"))
        self._decoded: dict[tuple[str, int], CameraImage] = {}
        # The target as the page's gizmo follows it: a new "reset" whenever it moved.
        targets = [v["target_m"] for v in self._view.values]
        self._moves = np.cumsum([0] + [int(a != b) for a, b in itertools.pairwise(targets)])
        self.start_s = self._view.t_s[0]
        self.end_s = max(self._view.t_s[-1], rec.end_s or self._view.t_s[-1])
        self.phantom_event = threading.Event()  # never set: the snapshot draws the phantom
        self.latest_phantom: PhantomEstimate | None = None
        self._lock = threading.Lock()
        self._at_s = self.start_s
        self._playing_since: float | None = None
        self.speed = 1.0

    def _twin_scenes(
        self, updates: list[tuple[float, Any]]
    ) -> tuple[_Track, list[tuple[str, ...]]]:
        """The twin after each of its updates (one Scene object each, as live)."""
        scene: Scene = self.world.scene
        rows: list[tuple[float, Any]] = [(-math.inf, scene)]
        sources: list[tuple[str, ...]] = [()]
        for t_s, u in updates:
            where = "calibration result" if u["source"] == "calibration" else u["source"]
            scene = scene.with_values({k: float(v) for k, v in u["values"].items()}, where=where)
            rows.append((t_s, scene))
            sources.append((*sources[-1], str(u["source"])))
        return _Track(rows), sources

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
        self.pause()

    def snapshot(self, *, with_link: bool = False) -> ConsoleSnapshot:
        """The console as it was at the playhead."""
        return self.snapshot_at(self.t_s, with_link=with_link)

    def snapshot_at(self, t_s: float, *, with_link: bool = True) -> ConsoleSnapshot:
        """The console as it was at recording time ``t_s`` (clamped to the recording)."""
        t_s = min(max(t_s, self.start_s), self.end_s)
        iv = max(self._view.index(t_s), 0)
        view = self._view.values[iv]
        state = self._states.at(t_s)
        force = self._forces.at(t_s)
        link = self._links.at(t_s) if with_link else None
        n_events = self._events.index(t_s) + 1
        k = self._scenes.index(t_s)
        images: dict[str, tuple[float, CameraImage]] = {}
        for cam, track in self._images.items():
            i = track.index(t_s)
            if i >= 0:
                images[cam] = (track.t_s[i], self._image(cam, track, i))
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
            events=tuple((str(m["name"]), float(m["t_s"])) for m in self._events.values[:n_events]),
            twin_scene=self._scenes.values[k],
            twin_sources=self._sources[k],
            smoke_beta_per_m=float(view["smoke_beta_per_m"]),
            stream_camera=str(view["stream_camera"]),
            ball_lift_m=_num(view["ball_lift_m"]),
            link=None if link is None else dict(link),
            max_force_n=float(self.settings["max_force_n"]),
            target_pending=False,
            targets_taken=int(view["targets_taken"]),
            finger_force_xyz_n=_arr(view["finger_force_xyz_n"]),
            remote=None,
            target_resets=int(self._moves[iv]),
        )

    def _image(self, cam: str, track: _Track, i: int) -> CameraImage:
        key = (cam, i)
        img = self._decoded.get(key)
        if img is None:
            d = decode_compressed_image(track.values[i])
            fmt = "jpeg" if d.format == "jpeg" else "png"
            img = CameraImage(seq=i, t_s=d.t_s, camera=cam, encoding=fmt, data=d.data)
            if len(self._decoded) > 64:
                self._decoded.clear()
            self._decoded[key] = img
        return img

    def force_history(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(t_s, virtual, measured) mean finger force over the ``force_history_s`` up to the
        playhead, N (the recorded /master/force at 100 Hz)."""
        t = self.t_s
        hi = bisect.bisect_right(self._forces.t_s, t + 1e-12)
        lo = bisect.bisect_left(self._forces.t_s, t - self.config.force_history_s)
        return self._force_t[lo:hi], self._force_v[lo:hi], self._force_m[lo:hi]

    def force_limit_n(self) -> float:
        """Not recorded for the operator (a referee's number): NaN."""
        return math.nan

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
