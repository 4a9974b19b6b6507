"""The site side never trusts the link: guard drops, watchdog hold, requests, corrupt bytes."""

import numpy as np

from teletwin.link.messages import Command
from teletwin.missions import Session, SessionConfig
from teletwin.scene import load_world
from teletwin.scene.tcp import tcp_pose


def _session() -> Session:
    return Session(load_world("smoke-lever"), seed=0, config=SessionConfig(delay_s=0.05))


def test_stale_expired_and_duplicate_commands_are_dropped_and_counted() -> None:
    s = _session()
    T = tcp_pose(s.world.scene.robot, np.array([0.45, 0.0, 0.6]), np.pi / 2)
    s.run_for(0.2)
    now = s.now_s

    def cmd(seq: int, t_s: float, expires_s: float) -> Command:
        return Command(
            seq=seq, t_s=t_s, expires_s=expires_s, T_world_ee_target=T, gripper_target_m=0.05
        )

    for c in (
        cmd(5, now, now + 1),
        cmd(5, now, now + 1),
        cmd(4, now - 0.1, now + 1),
        cmd(6, now, now + 0.01),
    ):
        s.link.master.send(c)
    s.run_for(0.2)
    g = s.server.guard.stats()
    assert g.accepted == 1
    assert g.dropped["duplicate"] == 1 and g.dropped["out_of_order"] == 1
    assert g.dropped["expired"] == 1  # it arrived 50 ms later, 40 ms after it expired


def test_watchdog_holds_when_commands_stop() -> None:
    s = _session()
    s.station.command(s.world.scene.robot.home_tcp_world(), np.pi / 2, gripper_m=0.05)
    s.run_for(0.3)
    assert s.server.state().holding is False
    s.run_for(1.0)  # no command for longer than the 0.5 s watchdog
    assert s.server.state().holding is True
    assert s.server.guard.stats().watchdog_trips == 1


def test_corrupt_bytes_and_bad_requests_are_counted_not_fatal() -> None:
    s = _session()
    s.link.master.send(b"\x93not msgpack at all")
    s.station.request("set.smoke", beta_per_m=-3.0)
    s.station.request("make.coffee")
    s.station.request("set.smoke", beta_per_m=2.0)
    s.run_for(0.2)
    assert sum(s.link.site.decoder.dropped.values()) == 1
    assert s.server.rejected["bad_smoke"] == 1 and s.server.rejected["unknown_request"] == 1
    assert s.site.smoke_beta_per_m == 2.0
    assert s.station.state is not None  # the site kept reporting
