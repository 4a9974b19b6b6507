"""A master's session with a site on another machine: ``teletwin demo --site ENDPOINT``.

:class:`RemoteSession` offers the missions what :class:`~teletwin.missions.runtime.Session`
does — a station over the twin, an operator, steps of 1 ms, the referee's record — but the
site is a ``teletwin site serve`` process reached over Zenoh, and time is the wall clock: a
step waits for its millisecond.

It connects (:func:`~teletwin.link.connect_master`: authentication and TLS), watches the
site's presence, waits for the site to say who commands, and asks for control. While the
site's liveliness token is gone it shows **site lost**, withholds every command and drops
the scripted operator's plan; when a site appears again it starts a new session with it
(a new session id, the phantom's history emptied, control asked anew for the new site's
epoch), so the new site refuses anything sent to the old one, and the twin's robot follows
the new site's state.

The referee's record (:class:`~teletwin.missions.runtime.TruthLog`) is filled from the site's
evaluation keys through an :class:`~teletwin.link.EvalSubscriber` that only this class
holds: the station, the operator and the twin never see it.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from teletwin.clock import Clock, WallClock
from teletwin.errors import LinkError, MissionError
from teletwin.link import (
    EmulatedEndpoint,
    EvalSubscriber,
    Event,
    LinkConfig,
    Presence,
    UserPassword,
    ZenohEndpoint,
    connect_master,
)
from teletwin.master import (
    MasterStation,
    PhantomPredictor,
    ScriptedOperator,
    SimulatedHandController,
    Twin,
)
from teletwin.missions.runtime import SessionConfig, SessionSteps, TaskTruth, TruthLog
from teletwin.scene import Scene, World, tcp_pitch_rad

__all__ = ["RemoteSession", "RemoteSite"]

_LOG = logging.getLogger("teletwin.master")
FloatArray = npt.NDArray[np.float64]
_TICK_S = 0.001


@dataclass(frozen=True)
class RemoteSite:
    """Where the site is and how to reach it.

    Attributes:
        endpoint: the site's Zenoh endpoint (``tcp/127.0.0.1:7447``).
        site_id: the site's id.
        auth_file: ``master.auth`` (``user:password``), or None.
        tls_dir: a folder with ``ca.pem``, ``master.pem``, ``master.key``, or None.
        name: this master's name (its liveliness token; default: the auth user, or
            ``master``).
        connect_timeout_s: how long to wait for the site, and then for control, seconds.
        emulate: impairments applied on this side to both directions (None: none).
        judge: read the site's ground truth (the demo's referee); False for a console.
    """

    endpoint: str
    site_id: str = "site"
    auth_file: Path | None = None
    tls_dir: Path | None = None
    name: str | None = None
    connect_timeout_s: float = 15.0
    emulate: LinkConfig | None = None
    judge: bool = True

    def master_name(self) -> str:
        if self.name:
            return self.name
        if self.auth_file is not None:
            return UserPassword.from_file(self.auth_file).user
        return "master"


class RemoteSession(SessionSteps):
    """Master side of a two-machine session (see the module docstring).

    Args:
        world: the mission's world; the master uses only its scene (the design data).
        site: where the site is.
        seed: the emulated link's randomness.
        config: delay (the phantom's history and the commands' lifetime), site lag.
        clock: the master's wall clock (injected for tests).
        sleep: waits for the next millisecond (injected for tests).
        note: tells the user what happens (site lost, back, control).

    Attributes:
        taps: callables ``tap(session)`` called at the end of every step (a recording), as
            on :class:`~teletwin.missions.runtime.Session`.

    Raises:
        LinkError: the site is not reachable, or did not grant control in time.
    """

    def __init__(
        self,
        world: World,
        site: RemoteSite,
        *,
        seed: int,
        config: SessionConfig | None = None,
        clock: Clock | None = None,
        sleep: Callable[[float], None] = time.sleep,
        note: Callable[[str], Any] | None = None,
    ) -> None:
        self.config = cfg = config or SessionConfig()
        self.world = world
        self.site_spec = site
        self.clock: Clock = clock or WallClock()
        self._sleep = sleep
        self._note = note or (lambda _text: None)
        self.name = site.master_name()
        wait_s = site.connect_timeout_s
        self._note(f"connecting to the site at {site.endpoint} (waiting up to {wait_s:g} s)")
        self.zenoh: ZenohEndpoint = connect_master(
            site.endpoint,
            site_id=site.site_id,
            clock=self.clock,
            auth_file=site.auth_file,
            tls_dir=site.tls_dir,
            timeout_s=site.connect_timeout_s,
        )
        try:
            self.endpoint: ZenohEndpoint | EmulatedEndpoint = (
                self.zenoh
                if site.emulate is None
                else EmulatedEndpoint(
                    self.zenoh,
                    self.clock,
                    np.random.default_rng(seed),
                    outgoing=site.emulate,
                    incoming=site.emulate,
                )
            )
            self.presence = Presence(
                self.zenoh.session, self.zenoh.keys, role="master", clock=self.clock,
                name=self.name,
            )  # fmt: skip
            self._eval = EvalSubscriber(self.zenoh.session, self.zenoh.keys) if site.judge else None
        except BaseException:
            self.zenoh.close()
            raise
        self.twin = Twin(world.scene)
        self.device = SimulatedHandController(
            self.clock, max_force_n=cfg.hand_max_force_n, max_records=1
        )
        self.station = MasterStation(
            self.twin,
            self.endpoint,
            self.clock,
            self.device,
            phantom=PhantomPredictor(
                site_lag_s=cfg.site_lag_s, history_s=max(30.0, 6 * cfg.delay_s)
            ),
            command_lifetime_s=cfg.delay_s + 2.0,
            clock_sync_rate_hz=2.0,
        )
        self.operator: ScriptedOperator | None = None
        self.taps: list[Callable[[RemoteSession], None]] = []
        self.truth = TruthLog()
        self.site_info: dict[str, Any] = {}
        self._task = TaskTruth({}, {})
        self.site_lost_at_s: float | None = None
        self.losses = 0
        self._rejoin = False
        self._regain = False  # commanding when the site was lost: ask again when it is back
        self._asked_at_s = -math.inf
        self._next_tick_s = self.clock.now_s()

    # ----------------------------------------------------------------- start
    def start(self, *, take_control: bool = True) -> None:
        """Wait for the site's presence, its state and who commands; take control.

        Args:
            take_control: ask to command (refused while another master commands); False
                joins as an observer, who sees everything and commands nothing.

        Raises:
            LinkError: naming what did not come within ``connect_timeout_s``, or who
                commands when another master does.
        """
        timeout_s = self.site_spec.connect_timeout_s
        self.presence.wait(alive=True, timeout_s=timeout_s)
        self._wait(lambda: self.station.control is not None, timeout_s, "said who commands")
        if not take_control:
            self._wait(lambda: self.station.state is not None, timeout_s, "sent its state")
            self._note("connected: observing the site")
            return
        if not self.station.commanding:
            self._note("connected: asking the site for control")
            self._wait(self._ask_control, timeout_s, "granted control to this master")
        self._note("commanding the site; comparing the two clocks")
        self._wait(self._clocks_compared, timeout_s, "compared its clock with this master's")
        self._wait(lambda: self.station.state is not None, timeout_s, "sent its state")
        if self._eval is not None:
            self._wait(lambda: bool(self.site_info), timeout_s, "sent its ground truth")
            self._check_world()

    def _clocks_compared(self) -> bool:
        # Both ways: this side's estimate, and the site's (it says so when it announces).
        c = self.station.control
        return self.station.sync.estimate is not None and c is not None and c.clock_synced

    def _ask_control(self) -> bool:
        if self.station.commanding:
            return True
        c = self.station.control
        if c is not None and c.commander is not None and c.commander.name != self.name:
            raise LinkError(
                f"the site at {self.site_spec.endpoint} is commanded by {c.commander.name!r}; "
                "it must release control first (this master would only observe)"
            )
        if self.clock.now_s() >= self._asked_at_s + 0.5:
            self._asked_at_s = self.clock.now_s()
            self.station.request_control(self.name)
        return False

    def _wait(self, done: Callable[[], bool], timeout_s: float, what: str) -> None:
        end = self.clock.now_s() + timeout_s
        while not done():
            if self.clock.now_s() >= end:
                raise LinkError(
                    f"the site at {self.site_spec.endpoint} has not {what} within {timeout_s:g} s"
                )
            self.step()

    def _check_world(self) -> None:
        served = str(self.site_info.get("world", ""))
        mine = self.world.source
        if Path(served).name != Path(mine).name:
            raise MissionError(
                f"the site serves world {served!r} but this mission needs {mine!r}: start the "
                f"site with that world"
            )

    # ----------------------------------------------------------------- mission API
    @property
    def now_s(self) -> float:
        return self.clock.now_s()

    @property
    def step_s(self) -> float:
        return _TICK_S

    @property
    def frame_wait_s(self) -> float:
        """How long a mission waits for a requested image or frame beyond the round trip,
        s: a real site renders, compresses and sends it on a machine that may be busy, over
        a link that may be slow (a 1 MB frame takes 8 s at 1 Mbit/s)."""
        return 15.0

    @property
    def force_limit_n(self) -> float:
        """The site's contact force limit, N (from its ground truth)."""
        v = self.site_info.get("force_limit_n")
        if not isinstance(v, int | float):
            raise MissionError("the site has not told its force limit (is it a simulated site?)")
        return float(v)

    @property
    def site_lost(self) -> bool:
        return self.station.suspended is not None

    def true_scene(self) -> Scene:
        """The site's true scene: the design data plus the errors the site reports."""
        errors = {
            k.removeprefix("error."): float(v)
            for k, v in self.site_info.items()
            if k.startswith("error.")
        }
        return self.world.scene.with_offsets(errors, where="the site's ground truth")

    def task_truth(self) -> TaskTruth:
        return self._task

    def _resting_target(self) -> tuple[FloatArray, float, float]:
        st = self.station.state
        if st is None:
            return super()._resting_target()
        T = st.T_world_ee  # after a resync: where the site's arm is
        return (
            T.translation().copy(),
            tcp_pitch_rad(self.world.scene.robot, T),
            (st.gripper_opening_m),
        )

    def step(self) -> None:
        """One millisecond of the wall clock: presence, the operator, the station, truth."""
        lag_s = self._next_tick_s - self.clock.now_s()
        if lag_s > 0:
            self._sleep(lag_s)
        elif lag_s < -0.05:
            self._next_tick_s = self.clock.now_s()  # behind: no burst to catch up
        self._next_tick_s += _TICK_S
        self._watch_presence()
        if self.operator is not None and not self.site_lost:
            self.operator.tick()
        self.station.tick()
        if self._rejoin:
            self._try_rejoin()
        self._take_truth()
        for tap in self.taps:
            tap(self)

    def stream_cameras(self, cameras: tuple[str, ...]) -> None:
        """Ask the site for one image of each of ``cameras`` (a remote site streams none)."""
        for cam in cameras:
            self.station.request("request.image", camera=cam)

    def link_counters(self) -> dict[str, Any]:
        """Counters of this side and, from the site's ground truth, of the site's guard."""
        info = self.site_info
        out: dict[str, Any] = {
            "commands_accepted": info.get("commands_accepted"),
            "commands_dropped": {
                k.removeprefix("dropped."): v for k, v in info.items() if k.startswith("dropped.")
            },
            "watchdog_trips": info.get("watchdog_trips"),
            "site_rejected": {
                k.removeprefix("rejected."): v for k, v in info.items() if k.startswith("rejected.")
            },
            "master_decoder_dropped": dict(self.zenoh.decoder.dropped),
            "master_dropped": dict(self.station.dropped),
            "master_withheld": dict(self.station.withheld),
            "site_losses": self.losses,
            "transport": "zenoh",
        }
        if isinstance(self.endpoint, EmulatedEndpoint):
            out["emulated"] = {k: asdict(v) for k, v in self.endpoint.stats().items()}
        return out

    def close(self) -> None:
        """Give up control, withdraw the token, close the session."""
        try:
            if self.station.commanding and not self.site_lost:
                self.station.release_control()
                if isinstance(self.endpoint, EmulatedEndpoint):
                    self.endpoint.pump()
        except LinkError:
            pass
        finally:
            if self._eval is not None:
                self._eval.close()
            self.presence.close()
            self.zenoh.close()

    # ----------------------------------------------------------------- internals
    def _watch_presence(self) -> None:
        alive = self.presence.state().alive
        if not alive and not self.site_lost:
            self._regain = self.station.commanding
            self.station.suspend("site lost")
            self.site_lost_at_s = self.now_s
            self.losses += 1
            self.operator = None  # the plan was for the site that is gone
            self._note("site lost: commands withheld until it comes back")
            _LOG.warning("master: site lost at %.3f s", self.now_s)
        elif alive and self.site_lost and not self._rejoin:
            self._note("the site is back: new session, asking for control")
            self.station.new_session()
            self._rejoin = True

    def _try_rejoin(self) -> None:
        st = self.station
        if st.control is None or st.state is None:
            return  # the new site has not announced itself yet
        c = st.control
        if not c.commands(st.session_id) and self._regain and c.commander is None:
            if self.clock.now_s() >= self._asked_at_s + 0.5:
                self._asked_at_s = self.clock.now_s()
                st.request_control(self.name)
            return
        self._rejoin = False
        st.resume()
        if not st.commanding:  # it observed before the loss, or another master was quicker
            who = "nobody" if c.commander is None else repr(c.commander.name)
            self._note(f"the site is back; observing ({who} commands)")
            return
        p, pitch, g = self.current_target()  # the new site's arm, from its state
        st.command(p, pitch, gripper_m=g, mode="hold")
        self._note("control regained; the twin follows the site's state")

    def _take_truth(self) -> None:
        if self._eval is None:
            return
        for name, ev in self._eval.receive():
            if name == "site":
                self.site_info = dict(ev.data)
            elif name == "truth":
                self._truth(ev)

    def _truth(self, ev: Event) -> None:
        d = ev.data
        tr = self.truth
        t_master_s = ev.t_s - self.station.site_minus_master_s
        tr.t_s.append(t_master_s)
        tr.tcp_m.append(np.array([float(d["tcp.x"]), float(d["tcp.y"]), float(d["tcp.z"])]))
        tr.finger_n.append(np.array([float(d["finger.0"]), float(d["finger.1"])]))
        tr.wrist_force_n.append(float(d["wrist_force_n"]))
        levers = {k[6:]: float(v) for k, v in d.items() if k.startswith("lever.")}
        fans = {k[4:]: bool(v) for k, v in d.items() if k.startswith("fan.")}
        tr.lever_angle_rad.append(next(iter(levers.values())) if levers else math.nan)
        objects: dict[str, list[float]] = {}
        for k, v in d.items():
            if k.startswith("object."):
                name, axis = k.removeprefix("object.").rsplit(".", 1)
                objects.setdefault(name, [0.0, 0.0, 0.0])["xyz".index(axis)] = float(v)
        for name, xyz in objects.items():
            tr.objects.setdefault(name, []).append(np.array(xyz))
        self._task = TaskTruth(levers, fans)
