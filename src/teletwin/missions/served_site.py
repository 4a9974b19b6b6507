"""The simulated site as its own process: ``teletwin site serve WORLD --listen ENDPOINT``.

:func:`serve_site` opens the site's side of the Zenoh link (:func:`~teletwin.link.listen_site`:
authentication, TLS, access control), declares the site's liveliness token, and runs a
:class:`~teletwin.missions.site_server.SiteServer` over a :class:`~teletwin.sim.SimSite` on
the wall clock, 1 ms a tick: commands in through the arbitration (one commander), the guard
and the watchdog; states, events, images and RGB-D frames out. A master whose token goes
away stops commanding (the arm holds at once, before the watchdog would).

The simulated site also publishes its ground truth for a referee, apart from the link, on the
evaluation keys (:meth:`~teletwin.link.ZenohEndpoint.publish_eval`):

- ``eval/truth`` at the state rate: the TCP, the finger and wrist forces, the task (lever
  angles, fans), every object's true position — the record success is judged from;
- ``eval/site`` once a second: the world's hidden errors (the true scene is the design data
  plus these), the site's contact force limit, and its guard's counters.

A real robot's site serves the same link without these: it has no ground truth.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from teletwin.clock import Clock, ShiftedClock, WallClock
from teletwin.errors import MissionError
from teletwin.link import (
    EmulatedEndpoint,
    Event,
    LinkConfig,
    Presence,
    ZenohEndpoint,
    listen_site,
    read_users,
)
from teletwin.missions.site_recording import SiteTape
from teletwin.missions.site_server import SiteServer, SiteServerConfig
from teletwin.scene import World
from teletwin.sim import Observation, SimSite

__all__ = ["ServeConfig", "ServedSite", "truth_event"]

_LOG = logging.getLogger("teletwin.site")
_TICK_S = 0.001


@dataclass(frozen=True)
class ServeConfig:
    """How ``teletwin site serve`` runs.

    Attributes:
        listen: Zenoh endpoints to listen on.
        site_id: the site's id (the keys' prefix).
        auth_file: ``site.auth`` (the masters allowed), or None to accept any.
        tls_dir: a ``teletwin keys init`` folder for TLS, or None.
        insecure: allow a non-loopback listener without TLS and auth.
        commanders, observers, judges: users of ``auth_file`` who may command, only watch,
            and also read the ground truth; empty commanders with ``auth_file`` means every
            user commands and judges.
        seed: the site's sensor noise.
        watchdog_s: hold the arm when no accepted command came for this long.
        state_rate_hz: site states (and ground-truth samples) per second.
        clock_offset_s: shift this site's clock (to show that clock sync works).
        emulate: impairments applied here to both directions (None: none).
        server: the site server's other settings (rates, images).
        record_path: record what the site sent and received, and its ground truth, to this
            MCAP file (:mod:`teletwin.missions.site_recording`); None: no recording.
    """

    listen: tuple[str, ...]
    site_id: str = "site"
    auth_file: Path | None = None
    tls_dir: Path | None = None
    insecure: bool = False
    commanders: tuple[str, ...] = ()
    observers: tuple[str, ...] = ()
    judges: tuple[str, ...] = ()
    seed: int = 0
    watchdog_s: float = 0.5
    state_rate_hz: float = 100.0
    clock_offset_s: float = 0.0
    emulate: LinkConfig | None = None
    server: SiteServerConfig = field(default_factory=SiteServerConfig)
    record_path: Path | None = None


def truth_event(obs: Observation, *, seq: int) -> Event:
    """The ``eval/truth`` sample of one observation (site clock)."""
    data: dict[str, float | bool] = {}
    for axis, v in zip("xyz", obs.T_world_tcp.translation(), strict=True):
        data[f"tcp.{axis}"] = float(v)
    data["finger.0"], data["finger.1"] = (float(f) for f in obs.finger_force_n)
    data["wrist_force_n"] = float(np.linalg.norm(obs.wrist_force_world_n))
    for name, angle in obs.task.lever_angle_rad.items():
        data[f"lever.{name}"] = float(angle)
    for name, on in obs.task.fan_on.items():
        data[f"fan.{name}"] = bool(on)
    for name, T in obs.ground_truth.T_world_object.items():
        for axis, v in zip("xyz", T.translation(), strict=True):
            data[f"object.{name}.{axis}"] = float(v)
    return Event(seq=seq, t_s=obs.stamp_s, name="eval.truth", data=data)


class ServedSite:
    """A simulated site served over Zenoh (see the module docstring).

    Args:
        world: the site's world (its true scene is what the simulator builds).
        config: how it is served.
        clock: the wall clock (injected for tests); shifted by ``config.clock_offset_s``.

    Raises:
        LinkError: if the endpoint cannot be opened (bad endpoint, files, users).
        MissionError: on a bad setting.
    """

    def __init__(self, world: World, config: ServeConfig, *, clock: Clock | None = None) -> None:
        if not (math.isfinite(config.state_rate_hz) and config.state_rate_hz > 0):
            raise MissionError(f"state rate {config.state_rate_hz!r} Hz must be > 0")
        base = clock or WallClock()
        self.clock: Clock = (
            base if config.clock_offset_s == 0.0 else ShiftedClock(base, config.clock_offset_s)
        )
        self.config = config
        self.world = world
        commanders, judges = config.commanders, config.judges
        if config.auth_file is not None and not commanders:
            commanders = tuple(read_users(config.auth_file))
            judges = judges or commanders
        self.zenoh: ZenohEndpoint = listen_site(
            list(config.listen),
            site_id=config.site_id,
            clock=self.clock,
            allowed_users=config.auth_file,
            tls_dir=config.tls_dir,
            insecure=config.insecure,
            commanders=commanders or None,
            observers=config.observers,
            judges=judges,
        )
        try:
            self.site = SimSite(world, clock=self.clock, seed=config.seed)
            link = (
                self.zenoh
                if config.emulate is None
                else EmulatedEndpoint(
                    self.zenoh,
                    self.clock,
                    np.random.default_rng(config.seed + 1),
                    outgoing=config.emulate,
                    incoming=config.emulate,
                )
            )
            self.tape = (
                None
                if config.record_path is None
                else SiteTape(config.record_path, clock=self.clock, world=world.source)
            )
            if self.tape is not None:
                link = self.tape.endpoint(link)
            server_cfg = SiteServerConfig(
                **{
                    **asdict(config.server),
                    "state_rate_hz": config.state_rate_hz,
                    "watchdog_s": config.watchdog_s,
                    "explicit_control": True,
                }
            )
            self.server = SiteServer(self.site, link, self.clock, server_cfg)
            self.presence = Presence(
                self.zenoh.session, self.zenoh.keys, role="site", clock=self.clock
            )
        except BaseException:
            self.zenoh.close()
            raise
        self._masters: set[str] = set()
        self._seq = 0
        self._last_truth_s = -math.inf
        self._next_site_s = -math.inf
        self.ticks = 0

    @property
    def endpoints(self) -> tuple[str, ...]:
        """Where masters connect."""
        return self.config.listen

    def tick(self) -> None:
        """One cycle: presence, the server's tick, the ground truth when due."""
        present = {k.rsplit("/", 1)[-1] for k in self.presence.state().present}
        for name in sorted(self._masters - present):
            _LOG.info("site: master %r went away", name)
            self.server.master_gone(name)
        self._masters = present
        self.server.tick()
        self.ticks += 1
        obs = self.server.last_observation
        if obs is not None and obs.stamp_s > self._last_truth_s:
            self._last_truth_s = obs.stamp_s
            self.zenoh.publish_eval("truth", truth_event(obs, seq=self._next_seq()))
        now = self.clock.now_s()
        if now >= self._next_site_s:
            self._next_site_s = now + 1.0
            self.zenoh.publish_eval("site", self._site_event(now))
        if self.tape is not None:
            self.tape.tick(self)

    def _next_seq(self) -> int:
        self._seq += 1
        return self._seq - 1

    def _site_event(self, now_s: float) -> Event:
        g = self.server.guard.stats()
        data: dict[str, float | int | str] = {
            "world": self.world.source,
            "force_limit_n": float(self.site.gains.force_limit_n),
            "commands_accepted": g.accepted,
            "watchdog_trips": g.watchdog_trips,
        }
        for reason, n in g.dropped.items():
            data[f"dropped.{reason}"] = n
        for reason, n in self.server.rejected.items():
            data[f"rejected.{reason}"] = n
        for name, err in self.world.errors.items():
            data[f"error.{name}"] = float(err)
        return Event(seq=self._next_seq(), t_s=now_s, name="eval.site", data=data)

    def run(self, *, stop: Callable[[], bool], sleep: Callable[[float], None] = time.sleep) -> None:
        """Tick every millisecond of the clock until ``stop()``; never dies of a message."""
        next_s = self.clock.now_s()
        while not stop():
            self.tick()
            next_s += _TICK_S
            lag_s = next_s - self.clock.now_s()
            if lag_s > 0:
                sleep(lag_s)
            elif lag_s < -0.05:
                next_s = self.clock.now_s()  # behind (a frame was rendered): no burst

    def close(self) -> None:
        """Close the recording; withdraw the token, release the renderer, close the session."""
        try:
            if self.tape is not None:
                self.tape.close()
            self.presence.close()
        finally:
            try:
                self.site.close()
            finally:
                self.zenoh.close()
