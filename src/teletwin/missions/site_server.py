"""The site side of the link: commands in (guarded), sensor reports out.

:class:`SiteServer` owns nothing of the master: it decodes what arrives, passes commands
through the link guard (stale, expired, duplicate, out-of-order, implausible → dropped and
counted) and then the site's own guard (NaN, range, workspace); a command is adopted by the
link guard only when both accepted it, so a rejected command changes no state (DESIGN §10).
It holds on the watchdog, steps the site, and publishes site state, events, camera images
and RGB-D frames at their rates. Requests from the master (an image, an RGB-D frame, a smoke
density for the simulated site) arrive as :class:`~teletwin.link.messages.Event` messages.
No message stops the loop: one that a handler chokes on is dropped and counted in
:attr:`SiteServer.rejected` under ``handler_error.<exception>``.

Clocks (:mod:`teletwin.link.clock_sync`): the site answers the master's ``time.request`` in
the tick it arrives (``t1 = t2`` = the tick's time on the site clock) and sends its own at
``clock_sync_rate_hz``; the guard compares command times with the site's estimate of the
master's clock, site time plus the estimated master − site offset (0 before the first echo).

Control (:mod:`teletwin.link.control`). On the embedded default one master commands and the
guard follows its session. A site served to several masters (``explicit_control``) lets
only the commander its :class:`~teletwin.link.control.ControlArbiter` granted reach the
guard, announces who commands (``control.commander``, with this process's epoch) when it
changes and once a second, holds the arm at every change, and starts its clock estimate
afresh for the new commander's clock (a station answers the site's ``time.request`` only
while it commands). A commander's commands count from its ``control.request`` on: one
stamped before it is dropped (``before_request``), so a commander that released and asks
again gets the arm, and nothing it sent before. It takes only the commander's echoes (they
carry its session id, which the announcement does not give away) and, while it compares
clocks itself, no command of the commander before the first echo (``clock_not_compared``):
until then it would read the command's stamps as site times.
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from teletwin.clock import Clock
from teletwin.errors import MissionError, TeletwinError
from teletwin.link import (
    CONTROL_RELEASE,
    CONTROL_REQUEST,
    TIME_ECHO,
    TIME_REQUEST,
    CameraImage,
    ClockSync,
    Command,
    CommandGuard,
    ControlArbiter,
    Event,
    Link,
    RgbdFrame,
    SiteState,
    TimeResponder,
)
from teletwin.scene import tcp_pitch_rad
from teletwin.sim import ArmCommand, GripperCommand, Observation, SimSite

__all__ = ["SiteServer", "SiteServerConfig"]

_LOG = logging.getLogger("teletwin.site")


@dataclass(frozen=True)
class SiteServerConfig:
    """Rates and safety settings of the site side.

    Attributes:
        state_rate_hz: site-state reports per second.
        image_rate_hz: camera frames per second per streamed camera (0 = on request only).
        stream_cameras: cameras streamed at ``image_rate_hz``.
        watchdog_s: hold the arm when no valid command came for this long.
        image_encoding: ``"png"`` (lossless; calibration clicks) or ``"jpeg"``.
        clock_sync_rate_hz: ``time.request`` messages per second to the master, >= 0; 0
            sends none (one shared clock); the site answers the master's either way.
        explicit_control: one commander at a time, granted by ``control.request`` (a site
            served to several masters); False follows the first master's session.
        control_announce_hz: ``control.commander`` events per second with
            ``explicit_control``, besides one at every change.
        request_render_hz: frames rendered on request per second, per camera and for the
            RGB-D sensor, > 0. A request sooner than that is served at the next slot (all
            requests in between get that one frame), so a master asking every tick cannot
            make the site render every tick and slow its loop; streamed cameras are not
            limited by it.
    """

    state_rate_hz: float = 100.0
    image_rate_hz: float = 0.0
    stream_cameras: tuple[str, ...] = ()
    watchdog_s: float = 0.5
    image_encoding: str = "png"
    clock_sync_rate_hz: float = 2.0
    explicit_control: bool = False
    control_announce_hz: float = 1.0
    request_render_hz: float = 30.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.request_render_hz) and self.request_render_hz > 0):
            raise MissionError(
                f"SiteServerConfig.request_render_hz must be a rate > 0 per second, got "
                f"{self.request_render_hz}"
            )


class SiteServer:
    """Runs a site behind a link endpoint (site side).

    Args:
        site: the site.
        endpoint: the site's side of the link.
        clock: the site's clock.
        config: rates and safety settings.
        master_offset_s: estimated master clock − site clock, seconds, or a callable giving
            the current estimate; None (the default) uses this server's clock sync, which
            reads 0 until the first echo.
        site_epoch: this site process's epoch (``explicit_control``); None draws one.

    Attributes:
        guard: the link guard (drops by reason, watchdog trips, sessions).
        sync: the site's clock-sync estimator (``role="site"``).
        time_responder: answers the master's ``time.request`` with the site's clock.
        rejected: commands the site's own guard rejected, requests it refused, and messages
            a handler choked on (``handler_error.<exception>``), by reason.
        arbiter: who commands (``explicit_control``), else None.
    """

    def __init__(
        self,
        site: SimSite,
        endpoint: Link,
        clock: Clock,
        config: SiteServerConfig | None = None,
        *,
        master_offset_s: float | Callable[[], float] | None = None,
        site_epoch: int | None = None,
    ) -> None:
        self.site = site
        self.endpoint = endpoint
        self.clock = clock
        self.config = config or SiteServerConfig()
        rate = self.config.clock_sync_rate_hz
        if isinstance(rate, bool) or not isinstance(rate, int | float) or not rate >= 0.0:
            raise MissionError(
                f"SiteServerConfig.clock_sync_rate_hz={rate!r} must be a number >= 0"
            )
        self.sync = ClockSync(role="site")
        # with its own estimate of a commander's clock, the site takes no command before it
        self._sync_decides = master_offset_s is None and rate > 0.0
        self.time_responder = TimeResponder(clock)
        self._next_sync_s = -math.inf
        self.guard = CommandGuard(
            watchdog_s=self.config.watchdog_s,
            # through self: a hand-over replaces the estimator (a new master's clock)
            master_offset_s=(lambda: self.sync.master_minus_site_s())
            if master_offset_s is None
            else master_offset_s,
        )
        self.rejected: Counter[str] = Counter()
        self._seq: Counter[str] = Counter()
        self._next_state_s = -math.inf
        self._next_image_s = -math.inf
        self._holding = True
        self._executed: Command | None = None
        self._pending_images: list[str] = []
        self._pending_rgbd = False
        self._next_render_s: dict[str | None, float] = {}  # a camera's or (None) the RGB-D's
        self.last_observation: Observation | None = None
        self.arbiter = (
            ControlArbiter(site_epoch=site_epoch) if self.config.explicit_control else None
        )
        self._next_announce_s = -math.inf
        self._granted_t_s = -math.inf  # the commander's request, its clock

    def _next_seq(self, kind: str) -> int:
        self._seq[kind] += 1
        return self._seq[kind] - 1

    # ----------------------------------------------------------------- inbound
    def _handle(self, msg: object, now_s: float, arrival_s: float) -> None:
        if isinstance(msg, Command):
            self._command(msg, now_s)
        elif isinstance(msg, Event):
            self._request(msg, now_s, arrival_s)
        else:
            self.rejected[f"unexpected_{type(msg).__name__}"] += 1

    def _command(self, cmd: Command, now_s: float) -> None:
        # Both guards decide, then both commit: the link guard's check changes nothing, the
        # site's apply commits only what it accepts, and only then does the link guard adopt
        # the command (its seq, t_s and the watchdog).
        if self.arbiter is not None and not self.arbiter.allows(cmd):
            self.rejected["not_commander"] += 1
            return
        if self.arbiter is not None and cmd.t_s < self._granted_t_s:
            # stamped before its grant's request (in flight since it last commanded)
            self.rejected["before_request"] += 1
            return
        if self.arbiter is not None and self._sync_decides and self.sync.estimate is None:
            # its stamps would be read as site times: an expired command could look alive
            self.rejected["clock_not_compared"] += 1
            return
        reason = self.guard.check(cmd, now_s)
        if reason is not None:
            self.guard.count_drop(reason)
            return
        offset_s = self.guard.master_time_s(now_s) - now_s
        verdict = self.site.apply(_to_arm_command(cmd, self.site, offset_s))
        if not verdict.accepted:
            self.rejected[verdict.reason or "rejected"] += 1
            return
        self.guard.commit(cmd, now_s)
        self._executed = cmd
        self._holding = cmd.mode == "hold"

    def _handler_error(self, msg: object, exc: Exception) -> None:
        key = f"handler_error.{type(exc).__name__}"
        self.rejected[key] += 1
        n = self.rejected[key]
        if n in (1, 10, 100, 1000) or n % 10000 == 0:
            _LOG.warning(
                "site: dropped %s #%d, its handler failed: %s: %s",
                type(msg).__name__, n, type(exc).__name__, exc,
            )  # fmt: skip

    def _request(self, ev: Event, now_s: float, arrival_s: float) -> None:
        if ev.name in (CONTROL_REQUEST, CONTROL_RELEASE):
            if self.arbiter is None:
                self.rejected["no_arbitration"] += 1
                return
            if self.arbiter.handle(ev):
                self._commander_changed(now_s)
                c = self.arbiter.commander
                if c is not None:  # granted: its commands count from this request on
                    self._granted_t_s = ev.t_s
                    self.guard.readmit(c.session_id)
            else:
                self._next_announce_s = -math.inf  # tell the asker at once what stands
        elif ev.name == TIME_REQUEST:
            # t1 is the arrival (stamped by the transport), not this tick: a tick that was
            # late (a frame rendered) must not look like a slow way up.
            echo = self.time_responder.respond(ev, received_s=min(arrival_s, now_s))
            if echo is None:
                self.rejected["bad_time_request"] += 1
            else:
                self.endpoint.send(echo)
        elif ev.name == TIME_ECHO:
            c = None if self.arbiter is None else self.arbiter.commander
            sid = ev.data.get("session_id")
            if self.arbiter is not None and (
                c is None or type(sid) is not int or sid != c.session_id
            ):
                # every master hears the site's time.request; only the commander's answer
                # may set the site's estimate of its clock (which decides expiry)
                self.rejected["echo_not_from_commander"] += 1
                return
            first = self.sync.estimate is None
            self.sync.take_echo(ev, min(arrival_s, now_s))  # a bad one: sync.rejected
            if first and self.sync.estimate is not None:
                self._next_announce_s = -math.inf  # tell the commander the clocks are compared
        elif ev.name == "request.image":
            cam = str(ev.data.get("camera", ""))
            if cam in self.site.camera_names:
                self._pending_images.append(cam)
            else:
                self.rejected["unknown_camera"] += 1
        elif ev.name == "request.rgbd":
            self._pending_rgbd = True
        elif ev.name == "set.smoke":
            c = None if self.arbiter is None else self.arbiter.commander
            if self.arbiter is not None and (
                c is None or ev.data.get("session_id") != c.session_id
            ):
                self.rejected["not_commander"] += 1  # only the commander changes the site
                return
            beta = ev.data.get("beta_per_m")
            if isinstance(beta, int | float) and math.isfinite(beta) and 0 <= beta <= 50:
                self.site.set_smoke(float(beta))
            else:
                self.rejected["bad_smoke"] += 1
        else:
            self.rejected["unknown_request"] += 1

    def master_gone(self, name: str) -> None:
        """The master called ``name`` went away (its liveliness token was withdrawn)."""
        if self.arbiter is not None and self.arbiter.gone(name):
            self._commander_changed(self.clock.now_s())

    def _commander_changed(self, now_s: float) -> None:
        # A new (or no) commander: the old session's commands are refused from now on, and
        # the arm holds until the new one commands.
        self.guard.release()
        self.site.apply(ArmCommand(stamp_s=now_s, hold=True))
        self._holding = True
        self._executed = None
        self.sync = ClockSync(role="site")  # the new commander's clock, estimated afresh
        self._next_announce_s = -math.inf
        self._next_sync_s = -math.inf  # ask it now: no command is taken until it answers
        c = None if self.arbiter is None else self.arbiter.commander
        _LOG.info("site: commander is now %s", "nobody" if c is None else repr(c.name))

    # ----------------------------------------------------------------- loop
    def tick(self) -> None:
        """Receive, guard, step the site to the clock, publish what is due."""
        now = self.clock.now_s()
        for rec in self.endpoint.receive():
            try:
                self._handle(rec.message, now, rec.arrival_s)
            except Exception as exc:  # a loop never dies from one message (DESIGN §10)
                self._handler_error(rec.message, exc)
        if self.arbiter is not None and now >= self._next_announce_s:
            # before the time request: a new commander learns that it commands, then answers
            self._next_announce_s = now + 1.0 / self.config.control_announce_hz
            self.endpoint.send(
                self.arbiter.announcement(
                    seq=self._next_seq("event"),
                    t_s=now,
                    clock_synced=self.sync.estimate is not None,
                )
            )
        rate = self.config.clock_sync_rate_hz
        if rate > 0.0 and now >= self._next_sync_s:
            self._next_sync_s = now + 1.0 / rate
            self.endpoint.send(self.sync.request(seq=self._next_seq("event"), now_s=now))
        if self.guard.should_hold(now) and not self._holding:
            self.site.apply(ArmCommand(stamp_s=now, hold=True))
            self._holding = True
        self.site.step()
        for ev in self.site.events():
            self.endpoint.send(
                Event(
                    seq=self._next_seq("event"),
                    t_s=ev.stamp_s,
                    name=ev.name,
                    data={"object": ev.object},
                )
            )
        if now >= self._next_state_s:
            self._next_state_s = now + 1.0 / self.config.state_rate_hz
            self.endpoint.send(self.state())
        streamed: tuple[str, ...] = ()
        if self.config.image_rate_hz > 0 and now >= self._next_image_s:
            self._next_image_s = now + 1.0 / self.config.image_rate_hz
            streamed = self.config.stream_cameras
        waiting: list[str] = []
        for cam in dict.fromkeys([*streamed, *self._pending_images]):
            if cam in streamed or self._render_due(cam, now):
                self.endpoint.send(self.image(cam))
            else:
                waiting.append(cam)
        self._pending_images = waiting
        if self._pending_rgbd and self._render_due(None, now):
            self._pending_rgbd = False
            try:
                frame = self.rgbd()
            except TeletwinError:  # a site without an RGB-D sensor: refuse it, do not die
                self.rejected["rgbd_unavailable"] += 1
            else:
                self.endpoint.send(frame)

    def _render_due(self, sensor: str | None, now_s: float) -> bool:
        """Whether a requested frame of ``sensor`` may be rendered now (and book the slot)."""
        if now_s < self._next_render_s.get(sensor, -math.inf):
            return False
        self._next_render_s[sensor] = now_s + 1.0 / self.config.request_render_hz
        return True

    # ----------------------------------------------------------------- reports
    def state(self) -> SiteState:
        obs = self.site.observe()
        self.last_observation = obs
        task = obs.task
        task_state: dict[str, bool | int | float | str] = {}
        for name, v in task.lever_angle_rad.items():
            task_state[f"{name}.angle_rad"] = float(v)
        for name, v in task.button_pressed.items():
            task_state[f"{name}.pressed"] = bool(v)
        for name, v in task.fan_on.items():
            task_state[f"{name}.on"] = bool(v)
        ex = self._executed
        return SiteState(
            seq=self._next_seq("state"),
            t_s=obs.stamp_s,
            q_rad=obs.q_rad,
            qd_rad_per_s=obs.qd_rad_s,
            T_world_ee=obs.T_world_tcp,
            gripper_opening_m=max(0.0, obs.gripper_opening_m),
            finger_force_n=obs.finger_force_n,
            wrist_wrench_n_nm=obs.wrist_wrench_ft,
            task_state=task_state,
            executed_command_seq=None if ex is None else ex.seq,
            executed_command_t_s=None if ex is None else ex.t_s,
            holding=self._holding,
        )

    def image(self, camera: str) -> CameraImage:
        frame = self.site.render(camera)
        return CameraImage.compress(
            seq=self._next_seq("image"),
            t_s=frame.stamp_s,
            camera=camera,
            pixels=frame.rgb,
            encoding="jpeg" if self.config.image_encoding == "jpeg" else "png",
        )

    def rgbd(self) -> RgbdFrame:
        f = self.site.rgbd()
        return RgbdFrame(
            seq=self._next_seq("rgbd"),
            t_s=f.stamp_s,
            sensor=f.camera.name,
            rgb=f.rgb,
            depth=np.asarray(f.depth_m, dtype=np.float32),
            K=f.camera.intrinsics.K,
            T_world_sensor=f.camera.T_world_camera,
        )


def _to_arm_command(cmd: Command, site: SimSite, master_offset_s: float) -> ArmCommand:
    """Link command → the simulator's Cartesian target (position + hand pitch).

    The command's times are on the master's clock; the site's guard compares them with
    site time, so they are shifted by the estimated offset master − site.
    """
    stamp_s = cmd.t_s - master_offset_s
    expires_s = cmd.expires_s - master_offset_s
    if cmd.mode == "hold":
        return ArmCommand(stamp_s=stamp_s, hold=True, expires_s=expires_s)
    T = cmd.T_world_ee_target
    return ArmCommand(
        stamp_s=stamp_s,
        p_world=T.translation().copy(),
        pitch_rad=tcp_pitch_rad(site.spec, T),
        gripper=GripperCommand("position", cmd.gripper_target_m, cmd.gripper_force_n),
        expires_s=expires_s,
    )
