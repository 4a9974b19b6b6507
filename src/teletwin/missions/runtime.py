"""One teleoperation session on the embedded default: site, link, master on one SimClock.

:class:`Session` wires a :class:`~teletwin.sim.sim_site.SimSite` behind a
:class:`~teletwin.missions.site_server.SiteServer`, an in-process delayed link and a
:class:`~teletwin.master.station.MasterStation` over the twin, and advances them together in
1 ms steps. It also keeps an *evaluation* record of the site's ground truth (the TCP, the
finger forces, the wrist force, object poses) — that record judges success and is never
given to the master.

On the embedded default both sides read one clock. A test may give the site its own clock,
``site_clock_offset_s`` ahead of the master's (two machines whose clocks were never set
alike), and turn clock sync on (``clock_sync_rate_hz``) so that each side estimates the
other's; the link's delay lines, the evaluation record and :attr:`Session.now_s` stay on
the master's clock.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np
import numpy.typing as npt

from teletwin.clock import Clock, ShiftedClock, SimClock
from teletwin.link import InProcessLink, Link, LinkConfig, Message, Received
from teletwin.master import (
    MasterStation,
    PhantomPredictor,
    Plan,
    ScriptedOperator,
    SimulatedHandController,
    Twin,
)
from teletwin.missions.registry import get_mission
from teletwin.missions.site_server import SiteServer, SiteServerConfig
from teletwin.scene import Scene, World, hand_pitch_rad, tcp_pitch_rad
from teletwin.sim import TIMESTEP_S, SimSite

__all__ = ["Session", "SessionConfig", "SessionSteps", "TaskTruth", "TruthLog"]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class SessionConfig:
    """Link and site settings of a session.

    Attributes:
        delay_s: one-way delay τ in each direction, s.
        jitter_s: delay jitter (standard deviation), s.
        loss_prob: message loss probability per direction.
        bandwidth_bytes_per_s: link rate; None = unlimited.
        site_lag_s: the site's tracking time constant assumed by the phantom (Zhu eq. 7
            plus a first-order lag model of the impedance-controlled arm). 90 ms is what
            the simulated arm shows on smooth paths (space-ball seed 0, free-motion RMS of
            the phantom: 6.2 mm at 0, 1.7 mm at 60 ms, 0.95 mm at 90 ms, 2.3 mm at 110 ms).
        truth_period_s: how often the evaluation record samples the site.
        hand_max_force_n: the hand controller's force saturation.
        watchdog_s: the site's hold watchdog, s (at least 0.1).
        site_clock_offset_s: the site's clock reads this much more than the master's, s.
        clock_sync_rate_hz: ``time.request`` messages per second from each side; 0 (the
            default: one clock, nothing to estimate) sends none, and this setting replaces
            the site server's own.
    """

    delay_s: float = 0.1
    jitter_s: float = 0.0
    loss_prob: float = 0.0
    bandwidth_bytes_per_s: float | None = None
    site_lag_s: float = 0.09
    truth_period_s: float = 0.01
    hand_max_force_n: float = 10.0
    watchdog_s: float = 0.5
    site_clock_offset_s: float = 0.0
    clock_sync_rate_hz: float = 0.0

    @classmethod
    def for_mission(cls, name: str, *, delay_s: float | None = None) -> SessionConfig:
        """The settings mission ``name`` runs with (its registry defaults), with ``delay_s``
        instead of its delay when given — what the scripted run and the console both use.

        Raises:
            MissionError: an unknown mission.
        """
        d = get_mission(name).defaults
        return cls(delay_s=d.delay_s if delay_s is None else delay_s, site_lag_s=d.site_lag_s)


@dataclass
class TruthLog:
    """Site ground truth sampled for evaluation (never shown to the master)."""

    t_s: list[float] = field(default_factory=list)
    tcp_m: list[FloatArray] = field(default_factory=list)
    finger_n: list[FloatArray] = field(default_factory=list)
    wrist_force_n: list[float] = field(default_factory=list)
    objects: dict[str, list[FloatArray]] = field(default_factory=dict)
    lever_angle_rad: list[float] = field(default_factory=list)

    def arrays(self) -> dict[str, FloatArray]:
        out = {
            "t_s": np.asarray(self.t_s),
            "tcp_m": np.asarray(self.tcp_m),
            "finger_n": np.asarray(self.finger_n),
            "wrist_force_n": np.asarray(self.wrist_force_n),
            "lever_angle_rad": np.asarray(self.lever_angle_rad),
        }
        for name, v in self.objects.items():
            out[f"object.{name}"] = np.asarray(v)
        return out


@dataclass(frozen=True)
class TaskTruth:
    """The task's true state at the site, for the referee (never shown to the master).

    Attributes:
        lever_angle_rad: lever name → angle, rad.
        fan_on: fan name → running.
    """

    lever_angle_rad: dict[str, float]
    fan_on: dict[str, bool]


class _SiteArrivals:
    """The site's end of the in-process link, arrivals stamped on the site's clock (the
    link's delay lines run on the master's)."""

    def __init__(self, endpoint: Link, offset_s: float) -> None:
        self._endpoint = endpoint
        self._offset_s = offset_s

    def send(self, msg: Message | bytes) -> None:
        self._endpoint.send(msg)

    def receive(self) -> list[Received]:
        return [Received(r.arrival_s + self._offset_s, r.message) for r in self._endpoint.receive()]


class SessionSteps(ABC):
    """What a mission does with any session (:class:`Session`, or a remote one): stream a
    plan, ask where the hand is, run for a while or until something holds.

    A subclass has ``station``, ``world``, ``operator``, ``now_s`` and ``step()``.
    """

    station: MasterStation
    world: World
    operator: ScriptedOperator | None

    @property
    @abstractmethod
    def now_s(self) -> float:
        """The session's time, seconds (the master's clock)."""

    @abstractmethod
    def step(self) -> None:
        """Advance the session by one step (1 ms)."""

    def perform(self, plan: Plan) -> ScriptedOperator:
        """Start streaming ``plan`` now."""
        self.operator = ScriptedOperator(self.station, plan, start_s=self.now_s)
        return self.operator

    def _resting_target(self) -> tuple[FloatArray, float, float]:
        """Where the hand is before any command: the site's home pose."""
        spec = self.world.scene.robot
        home = spec.home_tcp_world()
        return home, hand_pitch_rad(spec.home_q()), 0.8 * spec.gripper_max_opening_m

    def current_target(self) -> tuple[FloatArray, float, float]:
        """Where the operator's hand is (the last command), else :meth:`_resting_target`."""
        cmd = self.station.last_command
        if cmd is None:
            return self._resting_target()
        T = cmd.T_world_ee_target
        return (
            T.translation().copy(),
            tcp_pitch_rad(self.world.scene.robot, T),
            (cmd.gripper_target_m),
        )

    def run_for(self, duration_s: float) -> None:
        end = self.now_s + duration_s
        while self.now_s < end - 1e-9:
            self.step()

    def run_until(self, done: Callable[[], bool], *, timeout_s: float) -> bool:
        """Step until ``done()`` or ``timeout_s`` passes; True if done."""
        end = self.now_s + timeout_s
        while self.now_s < end:
            if done():
                return True
            self.step()
        return done()


class Session(SessionSteps):
    """Site + link + master advancing together on a simulated clock.

    Attributes:
        clock: the master's clock (and the link's); ``now_s`` reads it.
        site_clock: the site's clock, ``clock`` itself unless ``site_clock_offset_s`` is set.
    """

    def __init__(
        self,
        world: World,
        *,
        seed: int,
        config: SessionConfig | None = None,
        server: SiteServerConfig | None = None,
    ) -> None:
        self.config = cfg = config or SessionConfig()
        self.world = world
        self.clock = SimClock()
        rng = np.random.default_rng(seed)
        link_rng, site_seed = rng.spawn(1)[0], int(rng.integers(2**31))
        session_id = int(rng.integers(2**63))  # after the draws above: they are unchanged
        link_cfg = LinkConfig(
            delay_s=cfg.delay_s,
            jitter_s=cfg.jitter_s,
            loss_prob=cfg.loss_prob,
            allow_reorder=False,
            bandwidth_bytes_per_s=cfg.bandwidth_bytes_per_s,
        )
        self.link = InProcessLink.symmetric(self.clock, link_rng, link_cfg)
        offset_s = cfg.site_clock_offset_s
        self.site_clock: Clock = (
            self.clock if offset_s == 0.0 else ShiftedClock(self.clock, offset_s)
        )
        self.site = SimSite(world, clock=self.site_clock, seed=site_seed)
        server_cfg = replace(
            server or SiteServerConfig(watchdog_s=max(cfg.watchdog_s, 0.1)),
            clock_sync_rate_hz=cfg.clock_sync_rate_hz,
        )
        site_end: Link = (
            self.link.site if offset_s == 0.0 else _SiteArrivals(self.link.site, offset_s)
        )
        self.server = SiteServer(self.site, site_end, self.site_clock, server_cfg)
        self.twin = Twin(world.scene)
        self.device = SimulatedHandController(
            self.clock, max_force_n=cfg.hand_max_force_n, max_records=1
        )
        self.station = MasterStation(
            self.twin,
            self.link.master,
            self.clock,
            self.device,
            phantom=PhantomPredictor(
                site_lag_s=cfg.site_lag_s, history_s=max(30.0, 6 * cfg.delay_s)
            ),
            command_lifetime_s=cfg.delay_s + 2.0,
            clock_sync_rate_hz=cfg.clock_sync_rate_hz,
            session_id=session_id,
        )
        self.operator: ScriptedOperator | None = None
        self.truth = TruthLog()
        self._next_truth_s = -math.inf
        # Called with the session at the end of every step (a recording, a live view).
        self.taps: list[Callable[[Session], None]] = []

    @property
    def now_s(self) -> float:
        return self.clock.now_s()

    @property
    def step_s(self) -> float:
        """Simulated time one :meth:`step` advances, s (the site's physics step)."""
        return TIMESTEP_S

    @property
    def frame_wait_s(self) -> float:
        """How long a mission waits for a requested image or frame beyond the round trip,
        s: on the embedded default it is rendered and sent within the step it is asked."""
        return 2.0

    @property
    def force_limit_n(self) -> float:
        """The site's contact force limit, N (what its guard holds the wrist force under)."""
        return float(self.site.gains.force_limit_n)

    def stream_cameras(self, cameras: tuple[str, ...]) -> None:
        """Have the site stream ``cameras`` at its image rate from now on."""
        self.server.config = replace(self.server.config, stream_cameras=tuple(cameras))

    def true_scene(self) -> Scene:
        """The scene as the site really is (the referee's; never the twin's)."""
        return self.world.true_scene()

    def task_truth(self) -> TaskTruth:
        """The task's true state now (the referee's)."""
        task = self.site.observe().task
        return TaskTruth(
            {k: float(v) for k, v in task.lever_angle_rad.items()},
            {k: bool(v) for k, v in task.fan_on.items()},
        )

    def close(self) -> None:
        """Release the site's renderer (on the thread that built the session)."""
        self.site.close()

    def link_counters(self) -> dict[str, Any]:
        """Link, guard and decoder counters of the session, for metrics.json and the console.

        ``master_dropped`` counts the messages the master station decoded but dropped, by
        reason (see :attr:`~teletwin.master.MasterStation.dropped`).
        """
        g = self.server.guard.stats()
        up, down = self.link.uplink.stats(), self.link.downlink.stats()
        return {
            "commands_accepted": g.accepted,
            "commands_dropped": dict(g.dropped),
            "watchdog_trips": g.watchdog_trips,
            "site_rejected": dict(self.server.rejected),
            "site_guard": {
                "accepted": self.site.stats.accepted,
                "clamped": self.site.stats.clamped,
                "rejected": self.site.stats.rejected,
            },
            "uplink": asdict(up),
            "downlink": asdict(down),
            "master_decoder_dropped": dict(self.link.master.decoder.dropped),
            "site_decoder_dropped": dict(self.link.site.decoder.dropped),
            "master_dropped": dict(self.station.dropped),
        }

    def step(self) -> None:
        """One millisecond: site side, then master side, then the operator's hand."""
        self.clock.advance(self.step_s)
        self.server.tick()
        if self.operator is not None:
            self.operator.tick()
        self.station.tick()
        if self.now_s >= self._next_truth_s:
            self._next_truth_s = self.now_s + self.config.truth_period_s
            self._record_truth()
        for tap in self.taps:
            tap(self)

    def _record_truth(self) -> None:
        obs = self.server.last_observation
        if obs is None or obs.stamp_s < self.site.time_s - 1e-9:
            obs = self.site.observe()
        tr = self.truth
        tr.t_s.append(obs.stamp_s - self.config.site_clock_offset_s)  # on the master's clock
        tr.tcp_m.append(obs.T_world_tcp.translation().copy())
        tr.finger_n.append(obs.finger_force_n.copy())
        tr.wrist_force_n.append(float(np.linalg.norm(obs.wrist_force_world_n)))
        angles = obs.task.lever_angle_rad
        tr.lever_angle_rad.append(float(next(iter(angles.values()))) if angles else math.nan)
        for name, T in obs.ground_truth.T_world_object.items():
            tr.objects.setdefault(name, []).append(T.translation().copy())
