"""Master loss at the site: a simulated site behind a SiteServer, and masters that stream to it.

``python -m bench.link.hold --role site --endpoint EP [--world NAME]`` runs a SimSite on a
:class:`~teletwin.clock.WallClock` behind :class:`~teletwin.missions.SiteServer` (0.5 s
watchdog) on a Zenoh endpoint, ticking every millisecond. It prints one JSON line per event:
``{"event": "ready"}``, ``{"event": "session", "sessions": N}`` when a new master's commands
are accepted, and, 2 s after each watchdog hold, ``{"event": "hold", "t_hold_s": …,
"moved_after_hold_m": …, …}`` (the largest distance of the TCP from where it was when the
site held, over those 2 s). Times are ``time.monotonic()``, the parent's clock.

``python -m bench.link.hold --role master --endpoint EP`` streams Commands at 100 Hz, built as
:meth:`MasterStation.command` builds them, along a horizontal circle (r = 8 cm, 0.1 m/s)
below the home pose, until it is killed (or ``--max-s``). Prints ``streaming`` once.

With ``--served`` both are what ``teletwin site serve`` and ``teletwin demo --site`` run: the
site a :class:`~teletwin.missions.ServedSite` (presence, one commander: it holds as soon as
its commander's liveliness token goes, before the watchdog), the master a
:class:`~teletwin.missions.RemoteSession` that takes control and streams the same circle.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections import deque

import numpy as np

from teletwin.clock import WallClock
from teletwin.link import Command
from teletwin.link.zenoh_session import connect_master, listen_site
from teletwin.missions.site_server import SiteServer, SiteServerConfig
from teletwin.scene import hand_pitch_rad, load_world, tcp_pose

WATCHDOG_S = 0.5
TRACK_AFTER_HOLD_S = 2.0
SETTLE_S = 0.2  # an arm held while moving brakes for about this long
CIRCLE_RADIUS_M = 0.08
CIRCLE_SPEED_M_S = 0.10
CIRCLE_DROP_M = 0.20  # circle centre below the home TCP


def _clock() -> WallClock:
    # Reads time.monotonic() (to a few µs): the parent's and the other child's clock too.
    return WallClock(start_s=time.monotonic())


def emit(**fields: object) -> None:
    print(json.dumps(fields), flush=True)


def site(args: argparse.Namespace) -> None:
    from teletwin.sim import SimSite

    clock = _clock()
    world = load_world(args.world)
    served = None
    if args.served:
        from teletwin.missions import ServeConfig, ServedSite

        served = ServedSite(
            world,
            ServeConfig(listen=(args.endpoint,), site_id=args.site_id, watchdog_s=WATCHDOG_S),
            clock=clock,
        )
        sim, ep, server = served.site, served.zenoh, served.server
    else:
        sim = SimSite(world, clock=clock, seed=0)
        ep = listen_site([args.endpoint], site_id=args.site_id, clock=clock)
        server = SiteServer(
            sim, ep, clock, SiteServerConfig(watchdog_s=WATCHDOG_S, clock_sync_rate_hz=0.0)
        )
    history: deque[tuple[float, list[float]]] = deque(maxlen=200)  # 2 s of 100 Hz states
    emit(event="ready")
    sessions = trips = 0
    held = True
    hold: dict[str, object] | None = None
    p_hold = np.zeros(3)
    p_settled: np.ndarray | None = None
    moved = drift = 0.0
    end = time.monotonic() + args.max_s
    next_tick = last_tick = time.monotonic()
    max_gap_s = 0.0  # the longest time between two ticks since the last hold (a stalled loop)
    try:
        while (now := time.monotonic()) < end:
            max_gap_s, last_tick = max(max_gap_s, now - last_tick), now
            if served is not None:
                served.tick()
            else:
                server.tick()
            g = server.guard.stats()
            obs = server.last_observation
            if obs is not None and (not history or history[-1][0] != obs.stamp_s):
                history.append((obs.stamp_s, obs.T_world_tcp.translation().tolist()))
            if g.sessions != sessions:
                sessions = g.sessions
                emit(event="session", sessions=sessions, accepted=g.accepted)
            # Served: the arm holds when nobody commands (the commander's token went) or by
            # the watchdog, whichever first; else the watchdog's trips say it.
            holding = (
                server.guard.should_hold(clock.now_s())
                or (server.arbiter is not None and server.arbiter.commander is None)
                if served is not None
                else None
            )
            tripped = g.watchdog_trips != trips if served is None else (holding and not held)
            if served is not None:
                held = bool(holding)
            if tripped:
                trips += 1
                t_hold = time.monotonic()
                p_hold = sim.observe().T_world_tcp.translation().copy()
                last = server.guard.current
                hold = {
                    "event": "hold",
                    "trip": trips,
                    "t_hold_s": t_hold,
                    "site_time_s": clock.now_s(),
                    "last_command_t_s": None if last is None else last.t_s,
                    "accepted": g.accepted,
                    "max_tick_gap_s": max_gap_s,
                    "rejected": dict(server.rejected),
                    "tcp_history": list(history),
                }
                moved = drift = max_gap_s = 0.0
                p_settled = None
            if hold is not None:
                p = sim.observe().T_world_tcp.translation()
                moved = max(moved, float(np.linalg.norm(p - p_hold)))
                # Drift once the arm has braked: from SETTLE_S after the hold on.
                if now >= float(hold["t_hold_s"]) + SETTLE_S:  # type: ignore[arg-type]
                    if p_settled is None:
                        p_settled = p.copy()
                    drift = max(drift, float(np.linalg.norm(p - p_settled)))
                if now >= float(hold["t_hold_s"]) + TRACK_AFTER_HOLD_S:  # type: ignore[arg-type]
                    emit(
                        **hold,
                        moved_after_hold_m=moved,
                        drift_after_settle_m=drift,
                        p_hold_m=p_hold.tolist(),
                    )
                    hold = None
            next_tick += 0.001
            if next_tick < now - 0.005:
                next_tick = now + 0.001
            time.sleep(max(0.0, next_tick - time.monotonic()))
    finally:
        if served is not None:
            served.close()
        else:
            ep.close()
            sim.close()


def served_master(args: argparse.Namespace) -> None:
    from teletwin.missions import RemoteSession, RemoteSite, SessionConfig

    world = load_world(args.world)
    spec = world.scene.robot
    pitch = hand_pitch_rad(spec.home_q())
    centre = spec.home_tcp_world() - np.array([0.0, 0.0, CIRCLE_DROP_M])
    omega = CIRCLE_SPEED_M_S / CIRCLE_RADIUS_M
    site_spec = RemoteSite(args.endpoint, site_id=args.site_id, connect_timeout_s=30.0)
    m = RemoteSession(world, site_spec, seed=0, config=SessionConfig(delay_s=0.1), clock=_clock())
    m.start()
    t0 = m.now_s
    k = 0
    try:
        while m.now_s < t0 + args.max_s:
            if k % 10 == 0:
                a = omega * (m.now_s - t0)
                p = centre + CIRCLE_RADIUS_M * np.array([math.cos(a), math.sin(a), 0.0])
                m.station.command(p, pitch, gripper_m=0.06)
                if k == 0:
                    print("streaming", flush=True)
            m.step()
            k += 1
    finally:
        m.close()


def master(args: argparse.Namespace) -> None:
    clock = _clock()
    spec = load_world(args.world).scene.robot
    pitch = hand_pitch_rad(spec.home_q())
    centre = spec.home_tcp_world() - np.array([0.0, 0.0, CIRCLE_DROP_M])
    omega = CIRCLE_SPEED_M_S / CIRCLE_RADIUS_M
    ep = connect_master(args.endpoint, site_id=args.site_id, clock=clock, timeout_s=30.0)
    session_id = int(np.random.default_rng().integers(2**63))
    t0 = clock.now_s()
    seq = 0
    end = t0 + args.max_s
    next_send = t0
    try:
        while (now := clock.now_s()) < end:
            if now >= next_send:
                a = omega * (now - t0)
                p = centre + CIRCLE_RADIUS_M * np.array([math.cos(a), math.sin(a), 0.0])
                ep.send(
                    Command(
                        seq=seq,
                        t_s=now,
                        expires_s=now + 2.1,  # MasterStation: τ + 2 s, τ = 0.1 s
                        T_world_ee_target=tcp_pose(spec, p, pitch),
                        gripper_target_m=0.06,
                        gripper_force_n=10.0,
                        mode="move",
                        session_id=session_id,
                    )
                )
                if seq == 0:
                    print("streaming", flush=True)
                seq += 1
                next_send += 0.01
                if next_send < now - 0.05:
                    next_send = now + 0.01
            ep.receive()
            time.sleep(max(0.0, next_send - clock.now_s()))
    finally:
        ep.close()


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.link.hold")
    p.add_argument("--role", choices=["site", "master"], required=True)
    p.add_argument("--endpoint", required=True)
    p.add_argument("--site-id", default="bench")
    p.add_argument("--world", default="smoke-lever")
    p.add_argument("--max-s", type=float, default=600.0)
    p.add_argument("--served", action="store_true", help="ServedSite and RemoteSession")
    args = p.parse_args(argv)
    if args.role == "site":
        site(args)
    else:
        (served_master if args.served else master)(args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
