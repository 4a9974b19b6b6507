"""The console's session: the simulated site and the master, paced to the wall clock.

:class:`ConsoleSession` wraps a :class:`~teletwin.missions.runtime.Session` (site, delayed
link, master station on one simulated clock) and advances it in a background thread only as
far as wall time has progressed (:class:`~teletwin.console.pacing.RealtimePacer`). The
browser's callbacks run on other threads: they never step the simulation, they queue what
the operator did (a target, the gripper, the smoke) and read a :class:`ConsoleSnapshot`
taken under the lock. Like a hand controller, the console streams the operator's current
target to the site at a steady rate; without it the site's watchdog would hold the arm.

With :attr:`ConsoleConfig.site` the console is a master of a site on another machine
(``teletwin console --site ENDPOINT``): the session is a
:class:`~teletwin.missions.RemoteSession` on the wall clock, without the site's ground truth
(a real deployment has none). It commands if nobody does when it starts, else it observes;
:meth:`ConsoleSession.take_control` and :meth:`ConsoleSession.release_control` hand control
over. Whenever this console starts to command (at start, after taking control, after the site
came back) its target becomes where the site's arm is, so the arm never jumps to a target
set while someone else commanded. A remote site streams no camera by itself: the console asks
for images of the shown camera at its image rate, a few requests in flight at most, none while
an image of that camera is still on its way. :class:`RemoteView` says who commands, whether
the site is lost, and how far images and RGB-D frames on their way have come.
"""

from __future__ import annotations

import collections
import math
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from teletwin.calibrate import CalibrationResult, Correspondence
from teletwin.clock import Clock
from teletwin.console.pacing import PaceReport, RealtimePacer
from teletwin.console.recording import ConsoleTape, estimate_json, remote_json
from teletwin.console.status import finger_force_components
from teletwin.errors import ConsoleError, LinkError, MissionError
from teletwin.link import CameraImage, RgbdFrame, SiteState, TransferProgress
from teletwin.master import ForceSample, MasterStation, PhantomEstimate, grip_opening_m
from teletwin.missions import (
    MissionName,
    RemoteSession,
    RemoteSite,
    Session,
    SessionConfig,
    SiteServerConfig,
    get_mission,
)
from teletwin.perception import BallEstimate
from teletwin.scene import Scene, load_world, tcp_pitch_rad

__all__ = [
    "ConsoleConfig",
    "ConsoleSession",
    "ConsoleSnapshot",
    "RemoteView",
    "check_camera",
    "check_control",
    "check_rgbd",
    "check_smoke",
    "check_target",
    "preview_phantom",
]

FloatArray = npt.NDArray[np.float64]

_MAX_IMAGE_REQUESTS = 4  # in flight at once: bounds the backlog a slow link can build


@dataclass(frozen=True)
class ConsoleConfig:
    """Settings of a console session.

    Attributes:
        mission: the world to run.
        delay_s: one-way link delay τ, s (None: the mission's default).
        site_lag_s: the phantom's model of the site's tracking lag, s (None: the mission's
            default, as its scripted run; 0: Zhu eq. 7 alone, which lets the page draw a
            new target's phantom before the site loop takes it, see :func:`preview_phantom`).
        seed: reproduces sensor noise and link jitter.
        image_rate_hz: frames per second streamed from the selected site camera.
        stream_period_s: how often the operator's target is re-sent to the site, s.
        force_history_s: length of the force plot, s.
        grip_force_n: force per finger the closed gripper squeezes the twin's ball with, N.
        site: a site on another machine (``teletwin site serve``) serving this mission's
            world; None: the embedded simulated site. Its ``judge`` is ignored: a console
            never reads the site's ground truth. With a site, ``delay_s`` is the delay the
            phantom and the commands' lifetime are set for; the link's own delay is what it
            is, plus ``site.emulate``'s.
        record_path: record the session to this MCAP file (:mod:`teletwin.console.recording`);
            None: no recording.
    """

    mission: MissionName = "smoke-lever"
    delay_s: float | None = None
    site_lag_s: float | None = None
    seed: int = 0
    image_rate_hz: float = 10.0
    stream_period_s: float = 0.02
    force_history_s: float = 10.0
    grip_force_n: float = 6.0
    site: RemoteSite | None = None
    record_path: Path | None = None

    def __post_init__(self) -> None:
        try:
            get_mission(self.mission)
        except MissionError as exc:
            raise ConsoleError(str(exc)) from None
        if self.delay_s is not None and not (
            math.isfinite(self.delay_s) and 0.0 <= self.delay_s <= 30.0
        ):
            raise ConsoleError(f"--delay must be between 0 and 30 s, got {self.delay_s}")
        if self.site_lag_s is not None and not (
            math.isfinite(self.site_lag_s) and 0.0 <= self.site_lag_s <= 1.0
        ):
            raise ConsoleError(f"site lag must be between 0 and 1 s, got {self.site_lag_s}")
        if not (math.isfinite(self.image_rate_hz) and 0.0 < self.image_rate_hz <= 60.0):
            raise ConsoleError(f"image rate must be in (0, 60] Hz, got {self.image_rate_hz}")

    def session_config(self) -> SessionConfig:
        """The session settings: the mission's own (as its scripted run), with this
        console's delay and lag model where given."""
        cfg = SessionConfig.for_mission(self.mission, delay_s=self.delay_s)
        return replace(cfg, site_lag_s=self.effective_site_lag_s)

    @property
    def effective_delay_s(self) -> float:
        d = get_mission(self.mission).defaults
        return d.delay_s if self.delay_s is None else self.delay_s

    @property
    def effective_site_lag_s(self) -> float:
        d = get_mission(self.mission).defaults
        return d.site_lag_s if self.site_lag_s is None else self.site_lag_s


@dataclass(frozen=True)
class RemoteView:
    """What the console knows of a site on another machine (copied under the lock).

    Attributes:
        endpoint: the site's endpoint.
        me: this console's master name.
        announced: the site has said who commands.
        commander: the name of who commands, None for nobody (or before the site said).
        commanding: this console commands.
        site_lost: the site's presence is gone: every command is withheld.
        back_s: master time the site came back after its last loss, None if never lost.
        losses: how many times the site was lost.
        transfers: (what, progress) of each image or RGB-D frame on its way, oldest first;
            what is ``"RGB-D frame"`` or ``"<camera> image"``.
        withheld: commands not sent, by reason (``observer``, ``suspended``).
        note: the newest thing the session said (control refused, site back …), or "".
    """

    endpoint: str
    me: str
    announced: bool
    commander: str | None
    commanding: bool
    site_lost: bool
    back_s: float | None
    losses: int
    transfers: tuple[tuple[str, TransferProgress], ...]
    withheld: dict[str, int]
    note: str = ""


def check_control(view: RemoteView | None, *, take: bool) -> None:
    """Raises ConsoleError: control cannot be taken (``take``) or released now, saying why.

    Taking control is granted by the site only when nobody commands; a console asks only
    then. Releasing needs this console to command.
    """
    if view is None:
        raise ConsoleError(
            "the embedded site has one master, this console: it always commands "
            "(control is handed over with --site)"
        )
    if view.site_lost:
        raise ConsoleError(f"the site at {view.endpoint} is lost; wait until it is back")
    if take:
        if view.commanding:
            raise ConsoleError("you command already")
        if not view.announced:
            raise ConsoleError("the site has not said yet who commands; try again in a moment")
        if view.commander is not None:
            raise ConsoleError(
                f"{view.commander} commands; control is granted only when nobody does: "
                f"ask {view.commander} to release it"
            )
    elif not view.commanding:
        raise ConsoleError("you do not command: there is nothing to release")


@dataclass(frozen=True)
class ConsoleSnapshot:
    """Everything the page shows, copied under the lock (messages are immutable).

    Attributes:
        t_s: master time, s.
        pace: how the simulation keeps up with the wall clock.
        target_m, pitch_rad, gripper_m, gripper_closed: the operator's current target.
        estimate: phantom and ghost (Zhu eq. 7), None before the first command.
        state: newest site state (τ old), or None.
        force: virtual force at the last tick, or None.
        images: camera → (arrival time, image message).
        rgbd: (arrival time, frame) of the newest RGB-D frame, or None.
        events: (name, site time) of the site's events so far.
        twin_scene: the twin's current scene; twin_sources: what updated it.
        smoke_beta_per_m: smoke density last asked for, 1/m.
        stream_camera: camera streamed at the image rate.
        ball_lift_m: referee: true ball's height above its start, m (NaN without a ball).
        link: link, guard and decoder counters (only when asked for).
        max_force_n: the hand controller's saturation, N (the bars' full scale).
        target_pending: a target the operator gave is queued, not yet in ``estimate``.
        targets_taken: how many of the operator's target commands the station has taken.
        finger_force_xyz_n: (3,) finger 1's virtual force along the twin ball's outward
            normal, world frame, N (Zhu eqs. 11–13); zeros without a ball or a force.
        remote: who commands a site on another machine, its presence, transfers; None on
            the embedded site.
        target_resets: how many times the target was set to where the site's arm is (this
            console began to command); the page moves its gizmo when this changes.
    """

    t_s: float
    pace: PaceReport
    target_m: FloatArray
    pitch_rad: float
    gripper_m: float
    gripper_closed: bool
    estimate: PhantomEstimate | None
    state: SiteState | None
    force: ForceSample | None
    images: dict[str, tuple[float, CameraImage]]
    rgbd: tuple[float, RgbdFrame] | None
    events: tuple[tuple[str, float], ...]
    twin_scene: Scene
    twin_sources: tuple[str, ...]
    smoke_beta_per_m: float
    stream_camera: str
    ball_lift_m: float
    link: dict[str, Any] | None
    max_force_n: float
    target_pending: bool
    targets_taken: int
    finger_force_xyz_n: FloatArray
    remote: RemoteView | None = None
    target_resets: int = 0


def check_target(p_world: npt.ArrayLike | None, pitch_rad: float | None) -> FloatArray | None:
    """The operator's target as a (3,) array (None: unchanged).

    Raises:
        ConsoleError: a non-finite target or pitch.
    """
    p = None
    if p_world is not None:
        p = np.asarray(p_world, dtype=np.float64).reshape(3)
        if not np.all(np.isfinite(p)):
            raise ConsoleError(f"target must be finite, got {p}")
    if pitch_rad is not None and not math.isfinite(pitch_rad):
        raise ConsoleError(f"hand pitch must be finite, got {pitch_rad}")
    return p


def check_smoke(beta_per_m: float) -> float:
    """Raises ConsoleError: a smoke density outside [0, 50] per metre."""
    if not (math.isfinite(beta_per_m) and 0.0 <= beta_per_m <= 50.0):
        raise ConsoleError(f"smoke density must be in [0, 50] per metre, got {beta_per_m}")
    return float(beta_per_m)


def check_camera(scene: Scene, camera: str) -> None:
    """Raises ConsoleError: ``camera`` is not one of the site's."""
    if camera not in scene.cameras:
        raise ConsoleError(f"unknown camera {camera!r}; valid: {sorted(scene.cameras)}")


def check_rgbd(scene: Scene, mission: str) -> None:
    """Raises ConsoleError: the site has no RGB-D sensor."""
    if "rgbd" not in scene.cameras:
        raise ConsoleError(
            f"the {mission} site has no RGB-D sensor; the space-ball mission has one"
        )


def preview_phantom(
    site_lag_s: float, estimate: PhantomEstimate | None, p_world: npt.ArrayLike
) -> tuple[FloatArray, float] | None:
    """Where the phantom goes for a new target ``p_world``, from the current ``estimate``.

    Zhu eq. 7 is x(t) = x1(t) + (x2(t − τ) − x1(t − 2τ)); the bracket does not depend on
    the new command, so with no lag model the station's next estimate is exactly the
    target plus the current correction. Returns (position (3,), gripper opening), or None
    when the mission's phantom models the site's lag (then the station's next estimate is
    the one to draw) or before the first estimate.

    Args:
        site_lag_s: the phantom's lag model, s (:attr:`ConsoleConfig.effective_site_lag_s`).
        estimate: the station's current estimate.
        p_world: (3,) the new target, world, m.
    """
    if estimate is None or site_lag_s > 0.0:
        return None
    return np.asarray(p_world, dtype=np.float64) + estimate.correction_m, estimate.gripper_m


class ConsoleSession:
    """A simulated site and the master station, advanced in real time.

    Args:
        config: the session settings.
        wall: the wall clock (a :class:`~teletwin.clock.WallClock`; tests inject one). With
            a remote site it is the master's clock too.
    """

    def __init__(self, config: ConsoleConfig, *, wall: Clock) -> None:
        self.config = config
        self.wall = wall
        self.world = load_world(config.mission)
        cams = [c for c in ("left", "right") if c in self.world.scene.cameras]
        if not cams:
            raise ConsoleError(f"mission {config.mission!r} has no left/right camera")
        self._stream_camera = cams[0]
        self.lock = threading.RLock()
        self._pace = PaceReport(0, 0.0, 0.0)
        self._closed = False
        self._grip_cap_n = 10.0
        self._smoke = 0.0
        self._streaming = True
        self._next_stream_s = -math.inf
        self._next_trim_s = 0.0
        self._pending: collections.deque[tuple[str, Any]] = collections.deque()
        self._count_lock = threading.Lock()
        self._targets_given = 0
        self._targets_taken = 0
        n = max(2, int(config.force_history_s / 0.02))
        self._hist: collections.deque[tuple[float, float, float]] = collections.deque(maxlen=n)
        self._next_hist_s = -math.inf
        self._ball0_z: float | None = None
        # What the referee's lift is of: the ball, or the object the design data lacks.
        self._lifted = next(iter(self.world.unmodelled), "ball")
        self.phantom_event = threading.Event()
        self.latest_phantom: PhantomEstimate | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._failure: BaseException | None = None
        self._session: Session | RemoteSession | None = None
        # A remote session: the console's loop time (a tick per millisecond of wall time, as
        # the pacer grants them), the image requests in flight, what changed.
        self._loop_s = 0.0
        self._paced = False
        self._image_asks: collections.deque[float] = collections.deque()
        self._image_seq: int | None = None
        self._next_image_s = -math.inf
        self._was_commanding = False
        self._was_lost = False
        self._back_s: float | None = None
        self._target_resets = 0
        self._note = ""
        self._releasing = False
        self.tape: ConsoleTape | None = None

    def _record(self, session: Session | RemoteSession) -> None:
        """Tape ``session`` to :attr:`ConsoleConfig.record_path` (when set), from now on."""
        path = self.config.record_path
        if path is None:
            return
        cfg = self.config
        settings = {
            "mission": cfg.mission,
            "seed": cfg.seed,
            "delay_s": cfg.effective_delay_s,
            "site_lag_s": cfg.effective_site_lag_s,
            "image_rate_hz": cfg.image_rate_hz,
            "force_history_s": cfg.force_history_s,
            "max_force_n": session.station.device.max_force_n,
            # the status panel judges against it (NaN: a remote site does not tell it)
            "force_limit_n": math.nan if cfg.site is not None else session.force_limit_n,
            "site": None if cfg.site is None else cfg.site.endpoint,
        }
        remote = (lambda: remote_json(self.remote_view())) if cfg.site is not None else None
        self.tape = ConsoleTape(
            path, mission=cfg.mission, settings=settings, view=self._view, remote=remote
        )
        session.taps.append(self.tape)

    def _view(self) -> dict[str, Any]:
        """The console's own state for ``/console/view`` (inside a step, under the lock)."""
        p, pitch, g = self._target
        return {
            "target_m": p,
            "pitch_rad": pitch,
            "gripper_m": g,
            "gripper_closed": self._closed,
            "estimate": estimate_json(self.station.estimate),
            "smoke_beta_per_m": self._smoke,
            "stream_camera": self._stream_camera,
            "ball_lift_m": self._ball_lift_m(),
            "finger_force_xyz_n": self._finger_force_xyz(),
            "targets_taken": self._targets_taken,
            "target_resets": self._target_resets,
        }

    def _close_session(self) -> None:
        """Close the recording (its summary written), then the session."""
        tape, self.tape = self.tape, None
        try:
            if tape is not None:
                if self._session is not None:
                    tape.catch_up(self._session)  # the last rows too
                tape.close()
        finally:
            if self._session is not None:
                self._session.close()

    def _build(self) -> None:
        if self.config.site is not None:
            self._build_remote(self.config.site)
            return
        # The site's renderer holds an EGL context bound to the thread that made it, so the
        # session is built (and stepped, and closed) on one thread.
        session = Session(
            self.world,
            seed=self.config.seed,
            config=self.config.session_config(),
            server=SiteServerConfig(
                image_rate_hz=self.config.image_rate_hz,
                stream_cameras=(self._stream_camera,),
                image_encoding="jpeg",
                watchdog_s=0.5,
            ),
        )
        with self.lock:
            self._session = session
            p, pitch, g = session.current_target()
            self._target = (np.asarray(p, dtype=np.float64).copy(), float(pitch), float(g))
            self._open_m = float(g)
            self._record(session)
            self._send_target()
            for cam in self.world.scene.cameras:
                if cam != "rgbd":
                    session.station.request("request.image", camera=cam)
            session.step()
            self.pacer = RealtimePacer(
                step_s=session.step_s, start_wall_s=self.wall.now_s(), start_sim_s=session.now_s
            )

    def _build_remote(self, site: RemoteSite) -> None:
        session = RemoteSession(
            self.world,
            replace(site, judge=False),  # a console sees what a deployment gives: no truth
            seed=self.config.seed,
            config=self.config.session_config(),
            clock=self.wall,
            sleep=self._pause,
            note=self._say,
        )
        try:
            session.start(take_control=False)
            c = session.station.control
            if c is not None and c.commander is None:
                try:
                    session.start(take_control=True)
                except LinkError as exc:  # another master was quicker: observe
                    self._say(f"observing: {exc}")
        except BaseException:
            session.close()
            raise
        with self.lock:
            self._session = session
            p, pitch, g = session.current_target()  # where the site's arm is
            self._target = (np.asarray(p, dtype=np.float64).copy(), float(pitch), float(g))
            self._open_m = 0.8 * self.world.scene.robot.gripper_max_opening_m  # as at home
            self._record(session)
            self._was_commanding = session.station.commanding
            if self._was_commanding:
                self._send_target()
            for cam in self.world.scene.cameras:
                if cam != "rgbd":
                    session.stream_cameras((cam,))
            self._next_image_s = session.now_s + 1.0 / self.config.image_rate_hz
            # From here the pacer keeps the 1 ms ticks; the session's own wait would hold
            # the lock for up to a tick after a burst.
            self._paced = True
            self.pacer = RealtimePacer(step_s=session.step_s, start_wall_s=self.wall.now_s())

    def _pause(self, seconds: float) -> None:
        if not self._paced:
            time.sleep(seconds)

    def _say(self, text: str) -> None:
        self._note = text

    @property
    def remote(self) -> bool:
        """Whether the site is on another machine (:attr:`ConsoleConfig.site`)."""
        return self.config.site is not None

    @property
    def session(self) -> Session | RemoteSession:
        if self._session is None:
            raise ConsoleError("the console session has not been started; call start() first")
        return self._session

    @property
    def station(self) -> MasterStation:
        return self.session.station

    # ----------------------------------------------------------------- lifecycle
    def start(self, *, threaded: bool = True, timeout_s: float = 60.0) -> None:
        """Build the session and run it in a background thread paced to the wall clock
        (``threaded=False``: build it here; the caller drives :meth:`advance`).

        Raises:
            ConsoleError: the simulated site could not be built (the cause is chained).
        """
        if self._session is not None:
            return
        if not threaded:
            self._build()
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="teletwin-sim", daemon=True)
        self._thread.start()
        if not self._ready.wait(timeout_s) or self._failure is not None:
            raise ConsoleError(
                f"the simulated site did not start: {self._failure or 'timed out'}"
            ) from self._failure

    def stop(self) -> None:
        """Stop the simulation thread and release the site's renderer."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        elif self._session is not None:
            self._close_session()

    def _run(self) -> None:
        try:
            self._build()
        except BaseException as exc:  # reported by start()
            self._failure = exc
            self._ready.set()
            return
        self._ready.set()
        try:
            while not self._stop.is_set():
                if self.advance().steps == 0:
                    time.sleep(self.session.step_s)  # about until the next step is due
        finally:
            self._close_session()

    def advance(self) -> PaceReport:
        """One pacing round: run the steps the wall clock allows (tests call this directly)."""
        with self.lock:
            remote = self.remote
            at_s = self._loop_s if remote else self.session.now_s
            pace = self.pacer.plan(self.wall.now_s(), at_s)
            for _ in range(pace.steps):
                drained = self._drain()
                self._stream()
                self.session.step()
                if remote:
                    self._loop_s += self.session.step_s
                    self._follow_control()
                    self._ask_images()
                self._sample()
                if drained:
                    self.latest_phantom = self.station.estimate
                    self.phantom_event.set()
            self._pace = pace
        return pace

    # ----------------------------------------------------------------- operator input
    def command_target(
        self,
        p_world: npt.ArrayLike | None = None,
        *,
        pitch_rad: float | None = None,
        closed: bool | None = None,
    ) -> None:
        """The operator moved the target (TCP position, hand pitch) or the gripper.

        Raises:
            ConsoleError: a non-finite target.
        """
        p = check_target(p_world, pitch_rad)
        with self._count_lock:
            self._targets_given += 1
            self._pending.append(("target", (self._targets_given, p, pitch_rad, closed)))

    def target_pending(self) -> bool:
        """Whether a target the operator gave is still queued for the sim thread (the
        station's estimate does not include it yet)."""
        return self._targets_taken < self._targets_given

    def preview_phantom(self, p_world: npt.ArrayLike) -> tuple[FloatArray, float] | None:
        """Where the phantom goes for a new target ``p_world``, at once, without the lock
        (see the module function :func:`preview_phantom`)."""
        est = self._session.station.estimate if self._session is not None else None
        return preview_phantom(self.config.effective_site_lag_s, est, p_world)

    def set_smoke(self, beta_per_m: float) -> None:
        self._pending.append(("smoke", check_smoke(beta_per_m)))

    def set_streaming(self, on: bool) -> None:
        """Stream the target (on) or stop sending, so the site's watchdog holds (off)."""
        self._pending.append(("streaming", bool(on)))

    def stream_camera(self, camera: str) -> None:
        check_camera(self.world.scene, camera)
        self._pending.append(("camera", camera))

    def request_rgbd(self) -> None:
        check_rgbd(self.world.scene, self.config.mission)
        self._pending.append(("rgbd", None))

    def take_control(self) -> None:
        """Ask the remote site for control (granted only when nobody commands).

        Raises:
            ConsoleError: the embedded site, the site lost, or someone commands (named).
        """
        check_control(self.remote_view(), take=True)
        self._pending.append(("control", True))

    def release_control(self) -> None:
        """Stop commanding the remote site: it holds the arm; another master may ask.

        Raises:
            ConsoleError: the embedded site, the site lost, or this console does not command.
        """
        check_control(self.remote_view(), take=False)
        self._pending.append(("control", False))

    def apply_calibration(self, result: CalibrationResult) -> None:
        with self.lock:
            self.station.twin.apply_calibration(result, t_s=self.session.now_s)
            self.station.refresh_twin()

    def record_calibration(
        self, result: CalibrationResult, clicks: Sequence[Correspondence], *, applied: bool
    ) -> None:
        """Record a calibration on ``/calibration`` in full, as the demo does, with the
        clicks it used (none for Auto) and whether it was applied to the twin: each
        estimate when made, again when applied. Nothing without a recording."""
        with self.lock:
            if self.tape is None:
                return
            record = {
                "result": result.to_json(),
                "clicks": [c.to_json() for c in clicks],
                "applied": applied,
            }
            self.tape.recorder.calibration(self.session.now_s, record)

    def apply_ball(self, ball: BallEstimate) -> None:
        with self.lock:
            self.station.twin.apply_ball(ball, t_s=self.session.now_s)
            self.station.refresh_twin()

    # ----------------------------------------------------------------- inside the lock
    def _drain(self) -> bool:
        moved = False
        while self._pending:
            kind, value = self._pending.popleft()
            if kind == "target":
                n, p, pitch, closed = value
                self._targets_taken = n
                tp, tpitch, _ = self._target
                if closed is not None:
                    self._closed = bool(closed)
                self._target = (
                    tp if p is None else p,
                    tpitch if pitch is None else float(pitch),
                    self._gripper_target(),
                )
                self._send_target()
                moved = True
            elif kind == "smoke":
                if self.remote and not self.station.commanding:
                    self._say("observing: the smoke is for the commander to set")
                    continue
                self._smoke = value
                self.station.request("set.smoke", beta_per_m=value)
            elif kind == "streaming":
                self._streaming = value
            elif kind == "camera":
                self._stream_camera = value
                self.session.stream_cameras((value,))
            elif kind == "rgbd":
                self.station.request("request.rgbd")
            elif kind == "control":
                self._control(bool(value))
        return moved

    def _control(self, take: bool) -> None:
        st = self.station
        assert isinstance(self.session, RemoteSession)
        if not take:
            if st.commanding:
                st.release_control()
                self._releasing = True  # stream no more, whenever the site's answer comes
                self._say("control released: the site holds the arm")
        elif not st.commanding and st.request_control(self.session.name):
            self._releasing = False
            self._say("control asked for; the site grants it if nobody commands")

    def _follow_control(self) -> None:
        """Take the arm's pose as the target when this console begins to command; mark when
        the site comes back (remote sessions, every tick)."""
        session = self.session
        assert isinstance(session, RemoteSession)
        commanding = self.station.commanding
        if commanding and not self._was_commanding:
            self._adopt_arm()
        self._was_commanding = commanding
        lost = session.site_lost
        if self._was_lost and not lost:
            self._back_s = session.now_s
        self._was_lost = lost

    def _adopt_arm(self) -> None:
        st = self.station.state
        if st is None:
            return
        T = st.T_world_ee
        spec = self.world.scene.robot
        self._target = (T.translation().copy(), tcp_pitch_rad(spec, T), st.gripper_opening_m)
        self._target_resets += 1
        self._send_target()

    def _ask_images(self) -> None:
        """Ask for the shown camera's next image at the image rate, with at most a few
        requests in flight, and none while one of its images is on its way."""
        session = self.session
        assert isinstance(session, RemoteSession)
        now = session.now_s
        cam = self._stream_camera
        got = self.station.images.get(cam)
        seq = None if got is None else got[1].seq
        if seq != self._image_seq:
            self._image_seq = seq
            if self._image_asks:
                self._image_asks.popleft()
        tau = self.station.tau_s
        expiry_s = 2.0 * max(tau or 0.0, self.config.effective_delay_s) + 2.0
        while self._image_asks and self._image_asks[0] < now - expiry_s:
            self._image_asks.popleft()  # lost, or answered by an image already replaced
        if now < self._next_image_s or len(self._image_asks) >= _MAX_IMAGE_REQUESTS:
            return
        if any(what == f"{cam} image" for what, _ in self._transfers()):
            return
        self._next_image_s = now + 1.0 / self.config.image_rate_hz
        self._image_asks.append(now)
        session.stream_cameras((cam,))

    def _transfers(self) -> tuple[tuple[str, TransferProgress], ...]:
        session = self.session
        assert isinstance(session, RemoteSession)
        keys = session.zenoh.keys
        image_prefix = f"{keys.prefix}/image/"
        out = []
        for p in session.endpoint.progress():
            if p.key == keys.rgbd:
                out.append(("RGB-D frame", p))
            elif p.key.startswith(image_prefix):
                out.append((f"{p.key.removeprefix(image_prefix)} image", p))
        return tuple(out)

    def remote_view(self) -> RemoteView | None:
        """Who commands the remote site, its presence, transfers; None on the embedded site
        (or before :meth:`start`)."""
        session = self._session
        if not isinstance(session, RemoteSession):
            return None
        with self.lock:
            st = session.station
            c = st.control
            return RemoteView(
                endpoint=session.site_spec.endpoint,
                me=session.name,
                announced=c is not None,
                commander=None if c is None or c.commander is None else c.commander.name,
                commanding=st.commanding,
                site_lost=session.site_lost,
                back_s=self._back_s,
                losses=session.losses,
                transfers=self._transfers(),
                withheld=dict(st.withheld),
                note=self._note,
            )

    def _gripper_target(self) -> float:
        twin = self.station.twin
        spec = twin.scene.robot
        if not self._closed:
            self._grip_cap_n = 10.0
            if twin.ball_name is not None:
                r = twin.scene.objects[twin.ball_name].values["radius"]
                return min(spec.gripper_max_opening_m * 0.95, 2 * r + 0.025)
            return self._open_m
        self._grip_cap_n = 2.5 * self.config.grip_force_n
        if twin.ball_name is not None:
            o = twin.scene.objects[twin.ball_name]
            return grip_opening_m(
                twin.scene,
                radius_m=o.values["radius"],
                stiffness_n_per_m=o.stiffness_n_per_m,
                force_n=self.config.grip_force_n,
            )
        return 0.0

    def _send_target(self) -> None:
        p, pitch, g = self._target
        self.station.command(p, pitch, gripper_m=g, gripper_force_n=self._grip_cap_n)
        self._next_stream_s = self.session.now_s + self.config.stream_period_s

    def _stream(self) -> None:
        if self.remote and (self._releasing or not self.station.commanding):
            # An observer, a lost site, or control given up: nothing to keep alive.
            self._releasing = self._releasing and self.station.commanding
            return
        if self._streaming and self.session.now_s >= self._next_stream_s:
            self._send_target()

    def _sample(self) -> None:
        now = self.session.now_s
        if now >= self._next_hist_s:
            self._next_hist_s = now + 0.02
            f = self.station.force
            st = self.station.state
            v = float(np.mean(f.finger_n)) if f is not None else math.nan
            m = float(np.mean(st.finger_force_n)) if st is not None else math.nan
            self._hist.append((now, v, m))
        if now >= self._next_trim_s:
            # The station and the referee log every tick for reports; a console runs for
            # hours, so keep only the recent past.
            self._next_trim_s = now + 1.0
            if self.tape is not None:
                self.tape.catch_up(self.session)  # every row recorded before trimming
            for lst in vars(self.station.log).values():
                del lst[:-2000]
            tr = self.session.truth
            lifted = tr.objects.get(self._lifted)
            if self._ball0_z is None and lifted:
                self._ball0_z = float(lifted[0][2])
            for lst in (tr.t_s, tr.tcp_m, tr.finger_n, tr.wrist_force_n, tr.lever_angle_rad):
                del lst[:-200]
            for lst in tr.objects.values():
                del lst[:-200]

    # ----------------------------------------------------------------- reading
    def snapshot(self, *, with_link: bool = False) -> ConsoleSnapshot:
        with self.lock:
            t_s = self.session.now_s  # raises before start()
            p, pitch, g = self._target
            st = self.station
            lift = self._ball_lift_m()
            return ConsoleSnapshot(
                t_s=t_s,
                pace=self._pace,
                target_m=p.copy(),
                pitch_rad=pitch,
                gripper_m=g,
                gripper_closed=self._closed,
                estimate=st.estimate,
                state=st.state,
                force=st.force,
                images=dict(st.images),
                rgbd=st.rgbd,
                events=tuple((e.name, e.t_s) for e in st.events),
                twin_scene=st.twin.scene,
                twin_sources=tuple(u.source for u in st.twin.history),
                smoke_beta_per_m=self._smoke,
                stream_camera=self._stream_camera,
                ball_lift_m=lift,
                link=self.session.link_counters() if with_link else None,
                max_force_n=st.device.max_force_n,
                target_pending=self.target_pending(),
                targets_taken=self._targets_taken,
                finger_force_xyz_n=self._finger_force_xyz(),
                remote=self.remote_view(),
                target_resets=self._target_resets,
            )

    def _ball_lift_m(self) -> float:
        """The referee's true height of the ball (or the unmodelled object) above its
        start, m (NaN without one)."""
        balls = self.session.truth.objects.get(self._lifted)
        if not balls:
            return math.nan
        z0 = self._ball0_z if self._ball0_z is not None else float(balls[0][2])
        return float(balls[-1][2]) - z0

    def _finger_force_xyz(self) -> FloatArray:
        st = self.station
        f, est, ball = st.force, st.estimate, st.twin.ball
        if f is None or est is None or ball is None:
            return np.zeros(3)
        p1, _ = st.finger_points(est.position_m, self._target[2], self._target[1])
        return finger_force_components(float(f.finger_n[0]), p1, ball.centre_m)

    def force_history(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(t_s, virtual, measured) mean finger force over the last ``force_history_s``, N;
        the measured force is the site's reading as it arrives (τ late)."""
        with self.lock:
            rows = list(self._hist)
        if not rows:
            z = np.zeros(0)
            return z, z, z
        a = np.asarray(rows, dtype=np.float64)
        return a[:, 0], a[:, 1], a[:, 2]

    def force_limit_n(self) -> float:
        """The site's contact force limit, N; NaN for a remote site (it is told only to a
        judge, with the ground truth)."""
        if self.remote:
            return math.nan
        return self.session.force_limit_n
