"""The master station: link in and out, phantom and ghost, virtual force at 1 kHz.

Each :meth:`MasterStation.tick` (1 kHz on the master clock) takes what the link delivered —
site states for the ghost and the phantom's correction (Zhu eq. 7), camera images, RGB-D
frames, events — then computes the virtual interaction force between the phantom's fingers
and the twin (Zhu eqs. 8–13 for the ball, penalty contact for the fixed solids), sends it to
the hand controller, and logs one row. Commands go out through :meth:`command`.

Clocks. The station runs the master's side of clock sync (:mod:`teletwin.link.clock_sync`):
it answers the site's ``time.request`` at once and sends its own at ``clock_sync_rate_hz``.
Once an echo has come back, site stamps are shifted into master time by the estimated offset
(site − master) before the phantom (Zhu eq. 7), the staleness check and the logged τ use
them; the τ shown is the estimate's one-way delay; and a command's lifetime covers that
delay plus the offset's error bound, so that the site, comparing expiry with its own
estimate of the master's clock, does not drop it in flight. Before the first echo (and on
the embedded default, where both share one clock and no request is sent) the offset is 0
and everything is as without clock sync.

No message stops the loop: a state stamped after it arrived (the site's clock ahead of the
master's beyond the offset's error bound, which the phantom's delay estimate cannot use) or
one a handler chokes on is dropped and counted in :attr:`MasterStation.dropped` by reason.

Every command carries the station's ``session_id``, drawn when it is built, so that a site
tells a restarted master from the one before it (see :mod:`teletwin.link.guard`).

Control (:mod:`teletwin.link.control`). A site served to several masters announces who
commands; the station keeps the newest announcement in :attr:`MasterStation.control` and
sends commands only while it is the commander (an observer's :meth:`command` sends nothing
and is counted in :attr:`MasterStation.withheld`), and never while :meth:`suspend` ed (the
site is lost). Without announcements (the embedded default) it always commands.
:meth:`new_session` starts afresh with a site that came back: a new session id, seq from 0,
an empty phantom history.
"""

from __future__ import annotations

import logging
import math
import secrets
from collections import Counter
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import numpy.typing as npt

from teletwin.clock import Clock
from teletwin.errors import MasterError
from teletwin.link import (
    CONTROL_COMMANDER,
    CONTROL_RELEASE,
    CONTROL_REQUEST,
    TIME_ECHO,
    TIME_REQUEST,
    CameraImage,
    ClockSync,
    Command,
    ControlView,
    Event,
    Link,
    Received,
    RgbdFrame,
    SiteState,
    TimeResponder,
    parse_commander,
)
from teletwin.master.contact import penalty_force_n, saturate
from teletwin.master.force import ContactCase
from teletwin.master.haptics import HandController
from teletwin.master.phantom import PhantomEstimate, PhantomPredictor
from teletwin.master.twin import Twin
from teletwin.scene import closing_axis_world, tcp_pose

__all__ = ["ForceSample", "MasterLog", "MasterStation", "compliant_pads"]

_LOG = logging.getLogger("teletwin.master")

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class ForceSample:
    """The virtual force at one tick.

    Attributes:
        finger_n: (2,) |F| per finger against the ball (Zhu eq. 8), N.
        total_n: (3,) net force on the hand sent to the hand controller (saturated), N.
        case: Zhu's contact case with the ball (1–4), or None without a ball.
    """

    finger_n: FloatArray
    total_n: FloatArray
    case: ContactCase | None


@dataclass
class MasterLog:
    """Time series recorded at every tick (lists; converted to arrays for reports)."""

    t_s: list[float] = field(default_factory=list)
    command_m: list[FloatArray] = field(default_factory=list)
    phantom_m: list[FloatArray] = field(default_factory=list)
    ghost_m: list[FloatArray] = field(default_factory=list)
    virtual_finger_n: list[FloatArray] = field(default_factory=list)
    measured_finger_n: list[FloatArray] = field(default_factory=list)
    measured_t_s: list[float] = field(default_factory=list)
    case: list[int] = field(default_factory=list)
    tau_s: list[float] = field(default_factory=list)

    def arrays(self) -> dict[str, FloatArray]:
        return {k: np.asarray(v, dtype=np.float64) for k, v in vars(self).items()}


def compliant_pads(
    p1: FloatArray,
    p2: FloatArray,
    centre_m: FloatArray,
    radius_m: float,
    k_ball_n_per_m: float,
    k_finger_n_per_m: float,
) -> tuple[FloatArray, FloatArray]:
    """Where position-servoed pads commanded to ``p1``, ``p2`` really stop on a ball.

    A pad commanded δ into the ball is a servo spring k_f in series with the contact
    stiffness K: it stops at Δl = δ k_f / (K + k_f), so F = K Δl is what the pad feels.
    """
    out = []
    for p in (p1, p2):
        d = float(np.linalg.norm(p - centre_m))
        delta = radius_m - d
        if delta > 0.0 and d > 1e-9:
            dl = delta * k_finger_n_per_m / (k_ball_n_per_m + k_finger_n_per_m)
            p = centre_m + (p - centre_m) * ((radius_m - dl) / d)
        out.append(p)
    return out[0], out[1]


class MasterStation:
    """The operator's side.

    Args:
        twin: the twin (scene, virtual ball, penalty shapes).
        endpoint: master side of the link.
        clock: master clock.
        device: hand controller receiving the virtual force.
        phantom: the predictor (Zhu eq. 7).
        command_lifetime_s: a command expires at least this long after it is issued; once
            clock sync has an estimate, at least ``one-way delay + 2 · error bound +
            lifetime_margin_s`` (the command's way up is at most δ/2 plus the offset's
            bound, and the site's estimate of the master's clock errs by as much again).
        lifetime_margin_s: jitter allowance on top of that, seconds >= 0.
        clock_sync_rate_hz: ``time.request`` messages per second, >= 0; 0 sends none (one
            shared clock: nothing to estimate), the station still answers the site's.
        session_id: this master's session, an integer in [0, 2**63); None draws a random
            one from the operating system (a restart must never repeat it).

    Attributes:
        dropped: received messages dropped by reason: ``site_clock_ahead`` (a state stamped
            after its arrival), ``before_clock_sync`` (the same before the first clock-sync
            echo: the clocks are not compared yet), ``bad_state`` (the phantom refused it), and
            ``handler_error.<exception>`` (a handler failed on it).
        sync: the clock-sync estimator (site − master offset, one-way delay).
        control: the site's newest announcement of who commands, None before any.
        suspended: why commands are withheld (``"site lost"``), None when they are not.
        withheld: commands not sent, by reason (``observer``, ``suspended``).
        time_responder: answers the site's ``time.request`` with this clock.
        state_master_t_s: the newest state's stamp on the master's clock, or None.
    """

    def __init__(
        self,
        twin: Twin,
        endpoint: Link,
        clock: Clock,
        device: HandController,
        *,
        phantom: PhantomPredictor | None = None,
        command_lifetime_s: float = 5.0,
        lifetime_margin_s: float = 0.5,
        clock_sync_rate_hz: float = 2.0,
        session_id: int | None = None,
        finger_probe_m: float = 0.008,
        log_every: int = 1,
    ) -> None:
        for name, v in (
            ("command_lifetime_s", command_lifetime_s),
            ("lifetime_margin_s", lifetime_margin_s),
            ("clock_sync_rate_hz", clock_sync_rate_hz),
        ):
            if isinstance(v, bool) or not isinstance(v, int | float) or not v >= 0.0:
                raise MasterError(f"MasterStation: {name}={v!r} must be a number >= 0")
        if session_id is None:
            session_id = secrets.randbits(63)
        if isinstance(session_id, bool) or not isinstance(session_id, int):
            raise MasterError(f"MasterStation: session_id={session_id!r} must be an integer")
        if not 0 <= session_id < 2**63:
            raise MasterError(f"MasterStation: session_id={session_id!r} must be in [0, 2**63)")
        self.twin = twin
        self.endpoint = endpoint
        self.clock = clock
        self.device = device
        self.phantom = phantom or PhantomPredictor()
        self.command_lifetime_s = command_lifetime_s
        self.lifetime_margin_s = float(lifetime_margin_s)
        self.clock_sync_rate_hz = float(clock_sync_rate_hz)
        self.session_id = session_id
        self.sync = ClockSync(role="master")
        self.time_responder = TimeResponder(clock)
        self._next_sync_s = -math.inf
        self.state_master_t_s: float | None = None
        self.finger_probe_m = finger_probe_m
        self.log = MasterLog()
        self._log_every = max(1, log_every)
        self._ticks = 0
        self._seq = 0
        self._event_seq = 0
        self.images: dict[str, tuple[float, CameraImage]] = {}
        self.rgbd: tuple[float, RgbdFrame] | None = None
        self.events: list[Event] = []
        self.state: SiteState | None = None
        self.last_command: Command | None = None
        self._pitch_rad = math.pi / 2
        self._shapes = twin.penalty_shapes(exclude=(twin.ball_name,) if twin.ball_name else ())
        self.estimate: PhantomEstimate | None = None
        self.force: ForceSample | None = None
        self.dropped: Counter[str] = Counter()
        self.control: ControlView | None = None
        self.suspended: str | None = None
        self.withheld: Counter[str] = Counter()

    def refresh_twin(self) -> None:
        """Call after the twin's scene changed (new penalty shapes)."""
        self._shapes = self.twin.penalty_shapes(
            exclude=(self.twin.ball_name,) if self.twin.ball_name else ()
        )

    # ----------------------------------------------------------------- clocks
    @property
    def site_minus_master_s(self) -> float:
        """Estimated site clock − master clock, seconds; 0 before the first echo."""
        offset = self.sync.offset_s
        return 0.0 if offset is None else offset

    @property
    def tau_s(self) -> float | None:
        """The one-way delay shown, seconds: the phantom's τ̂ before the first echo; after
        it, the larger of clock sync's δ/2 and τ̂ (on stamps shifted into master time).

        Both measure the same one-way delay — with the offset from the same samples, the
        shifted state delay equals δ/2 whatever the asymmetry of the two ways — but not
        equally fast: states show a rise of the delay one way after it (plus half of the
        phantom's median window), round trips only after two ways and two requests. The
        larger one follows a rise as soon as either sees it; a fall shows after 2τ.
        """
        tau = self.sync.one_way_delay_s
        if tau is None:
            return self.phantom.tau_s
        return max(tau, self.phantom.tau_s or 0.0)

    def lifetime_s(self) -> float:
        """How long a command issued now stays valid, seconds (see ``command_lifetime_s``)."""
        est = self.sync.estimate
        tau = self.tau_s
        if est is None or tau is None:
            return self.command_lifetime_s
        need_s = tau + 2.0 * est.error_bound_s + self.lifetime_margin_s
        return max(self.command_lifetime_s, need_s)

    # ----------------------------------------------------------------- control
    @property
    def commanding(self) -> bool:
        """True if :meth:`command` sends: not suspended, and the commander (or nobody
        arbitrates)."""
        if self.suspended is not None:
            return False
        return self.control is None or self.control.commands(self.session_id)

    def suspend(self, reason: str) -> None:
        """Withhold every command from now on, for ``reason`` (``"site lost"``)."""
        self.suspended = reason

    def resume(self) -> None:
        """Command again (after :meth:`new_session` when the site came back)."""
        self.suspended = None

    def new_session(self, session_id: int | None = None) -> None:
        """Start afresh with a site: a new session id, seq from 0, no phantom history, no
        command and no state (the next state from the site resynchronises the ghost)."""
        self.session_id = secrets.randbits(63) if session_id is None else session_id
        self._seq = 0
        self.phantom = self.phantom.fresh()
        self.last_command = None
        self.state = self.state_master_t_s = None
        self.estimate = self.force = None
        self.sync = ClockSync(role="master")
        self.control = None

    def request_control(self, name: str) -> bool:
        """Ask the site to let this session command; False if no announcement came yet (the
        request must name the site's epoch)."""
        if self.control is None:
            return False
        self.request(
            CONTROL_REQUEST,
            session_id=self.session_id,
            name=name,
            site_epoch=self.control.site_epoch,
        )
        return True

    def release_control(self) -> None:
        """Stop commanding: the site holds the arm and another master may ask."""
        self.request(CONTROL_RELEASE, session_id=self.session_id)

    # ----------------------------------------------------------------- outbound
    def command(
        self,
        p_world: npt.ArrayLike,
        pitch_rad: float,
        *,
        gripper_m: float,
        gripper_force_n: float = 10.0,
        mode: Literal["move", "hold"] = "move",
    ) -> Command | None:
        """Send a Cartesian target (position + hand pitch) and a gripper target.

        Returns:
            The command sent, or None when it was withheld (see :attr:`commanding`).
        """
        if not self.commanding:
            self.withheld["suspended" if self.suspended is not None else "observer"] += 1
            return None
        now = self.clock.now_s()
        p = np.asarray(p_world, dtype=np.float64)
        T = tcp_pose(self.twin.scene.robot, p, pitch_rad)
        cmd = Command(
            seq=self._seq,
            t_s=now,
            expires_s=now + self.lifetime_s(),
            T_world_ee_target=T,
            gripper_target_m=float(gripper_m),
            gripper_force_n=float(gripper_force_n),
            mode=mode,
            session_id=self.session_id,
        )
        self._seq += 1
        self._pitch_rad = pitch_rad
        self.phantom.record_command(now, p, gripper_m, wxyz=T.rotation().wxyz)
        self.endpoint.send(cmd)
        self.last_command = cmd
        return cmd

    def request(self, name: str, /, **data: float | int | str) -> None:
        """Ask the site for something (``request.image``, ``request.rgbd``, ``set.smoke``).

        The request carries this station's ``session_id``: a site that arbitrates control
        changes its world (``set.*``) only for the commander."""
        self.endpoint.send(
            Event(
                seq=self._event_seq,
                t_s=self.clock.now_s(),
                name=name,
                data={**data, "session_id": self.session_id},
            )
        )
        self._event_seq += 1

    # ----------------------------------------------------------------- loop
    def tick(self) -> None:
        now = self.clock.now_s()
        for rec in self.endpoint.receive():
            try:
                self._take(rec)
            except MasterError as exc:
                self._drop("bad_state", rec, exc)
            except Exception as exc:  # a loop never dies from one message (DESIGN §10)
                self._drop(f"handler_error.{type(exc).__name__}", rec, exc)
        if self.clock_sync_rate_hz > 0.0 and now >= self._next_sync_s and self.commanding:
            self._next_sync_s = now + 1.0 / self.clock_sync_rate_hz
            self.endpoint.send(self.sync.request(seq=self._event_seq, now_s=now))
            self._event_seq += 1
        if self.last_command is None:
            return
        est = self.phantom.predict(now)
        self.estimate = est
        self.force = self._virtual_force(est)
        self.device.send_force(self.force.total_n)
        self._ticks += 1
        if self._ticks % self._log_every == 0:
            self._record(now, est, self.force)

    def _take(self, rec: Received) -> None:
        msg = rec.message
        if isinstance(msg, SiteState):
            # Site stamp → master time by the clock-sync offset; within the offset's error
            # bound of the arrival it is taken as the arrival (a delay of 0).
            offset_s = self.site_minus_master_s
            bound_s = self.sync.error_bound_s or 0.0
            t_master_s = msg.t_s - offset_s
            observing = self.control is not None and not self.commanding
            if t_master_s > rec.arrival_s + bound_s and not observing:
                if self.clock_sync_rate_hz > 0.0 and self.sync.estimate is None:
                    # The two clocks are not compared yet: expected, not worth a warning.
                    self.dropped["before_clock_sync"] += 1
                else:
                    self._drop("site_clock_ahead", rec, None)
                return
            # An observer may not ask the site for the time (it only watches): it takes a
            # state that looks early as arriving at once, so its ghost shows, its τ reads 0.
            if t_master_s > rec.arrival_s:
                offset_s, t_master_s = msg.t_s - rec.arrival_s, rec.arrival_s
            self.phantom.record_state(msg, rec.arrival_s, site_minus_master_s=offset_s)
            self.state = msg
            self.state_master_t_s = t_master_s
        elif isinstance(msg, CameraImage):
            self.images[msg.camera] = (rec.arrival_s, msg)
        elif isinstance(msg, RgbdFrame):
            self.rgbd = (rec.arrival_s, msg)
        elif isinstance(msg, Event):
            if msg.name == TIME_REQUEST:
                if not self.commanding:
                    return  # the site estimates its commander's clock, not an observer's
                echo = self.time_responder.respond(
                    msg, received_s=rec.arrival_s, session_id=self.session_id
                )
                if echo is not None:
                    self.endpoint.send(echo)
            elif msg.name == CONTROL_COMMANDER:
                view = parse_commander(msg)
                if view is None:
                    self._drop("bad_control", rec, None)
                elif self.control is None or view.t_s >= self.control.t_s:
                    self.control = view
            elif msg.name == TIME_ECHO:
                self.sync.take_echo(msg, rec.arrival_s)  # a bad one is counted, never raises
            else:
                self.events.append(msg)

    def _drop(self, reason: str, rec: Received, exc: Exception | None) -> None:
        self.dropped[reason] += 1
        n = self.dropped[reason]
        if n in (1, 10, 100, 1000) or n % 10000 == 0:
            _LOG.warning(
                "master: dropped %s #%d (%s), arrived at %.3f s: %s",
                type(rec.message).__name__, n, reason, rec.arrival_s, exc or "",
            )  # fmt: skip

    def finger_points(
        self, position_m: FloatArray, opening_m: float, pitch_rad: float
    ) -> tuple[FloatArray, FloatArray]:
        """The two pad centres of a gripper at ``position_m`` (the TCP) with ``opening_m``."""
        # The closing axis does not depend on the pitch of a yaw-pitch arm.
        del pitch_rad
        y = closing_axis_world(self.twin.scene.robot, position_m)
        half = 0.5 * max(opening_m, 0.0)
        return position_m + half * y, position_m - half * y

    def _virtual_force(self, est: PhantomEstimate) -> ForceSample:
        # The fingers are where the phantom hand is (Zhu eq. 7) with the *commanded* opening,
        # on compliant pads (see compliant_pads).
        cmd = self.last_command
        opening = cmd.gripper_target_m if cmd is not None else est.gripper_m
        p1, p2 = self.finger_points(est.position_m, opening, self._pitch_rad)
        total = np.zeros(3)
        finger = np.zeros(2)
        case: ContactCase | None = None
        ball = self.twin.ball
        if ball is not None:
            k_ball = self.twin.scene.objects[self.twin.ball_name or ""].stiffness_n_per_m
            kf = self.twin.scene.robot.finger_stiffness_n_per_m
            q1, q2 = compliant_pads(p1, p2, ball.centre_m, ball.radius_m, k_ball, kf)
            contact = ball.update(q1, q2)
            finger = contact.finger_force_norm_n
            # The hand feels the reaction of what the fingers push on.
            total -= contact.net_force_n
            case = contact.case
        for p in (p1, p2):
            for shape, k in self._shapes:
                total += penalty_force_n(p, self.finger_probe_m, (shape,), stiffness_n_per_m=k)
        return ForceSample(finger, saturate(total, self.device.max_force_n), case)

    def _record(self, now: float, est: PhantomEstimate, force: ForceSample) -> None:
        lg = self.log
        cmd = self.last_command
        assert cmd is not None
        lg.t_s.append(now)
        lg.command_m.append(cmd.T_world_ee_target.translation())
        lg.phantom_m.append(est.position_m)
        lg.ghost_m.append(
            est.ghost_position_m if est.ghost_position_m is not None else np.full(3, np.nan)
        )
        lg.virtual_finger_n.append(force.finger_n)
        st = self.state
        lg.measured_finger_n.append(st.finger_force_n if st is not None else np.full(2, np.nan))
        t_st = self.state_master_t_s
        lg.measured_t_s.append(t_st if st is not None and t_st is not None else np.nan)
        lg.case.append(int(force.case) if force.case is not None else 0)
        tau = est.tau_s if self.sync.estimate is None else self.tau_s
        lg.tau_s.append(tau if tau is not None else np.nan)
