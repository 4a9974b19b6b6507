"""SimSite: what a hold does to an arm that is moving (issue 11: a master killed mid-motion)."""

from __future__ import annotations

import math

import numpy as np

from teletwin.clock import SimClock
from teletwin.scene import hand_pitch_rad, load_world
from teletwin.sim import ArmCommand, SimSite


def test_an_arm_held_while_moving_brakes_and_then_stays_where_it_stopped() -> None:
    clock = SimClock()
    world = load_world("smoke-lever")
    site = SimSite(world, clock=clock, seed=0)
    spec = world.scene.robot
    pitch = hand_pitch_rad(spec.home_q())
    centre = spec.home_tcp_world() - np.array([0.0, 0.0, 0.2])
    radius_m, speed_m_s = 0.08, 0.1  # what bench link's master-loss trials stream
    for k in range(3000):
        t = clock.advance(0.001)
        if k % 10 == 0:
            a = speed_m_s / radius_m * t
            p = centre + radius_m * np.array([math.cos(a), math.sin(a), 0.0])
            site.apply(ArmCommand(stamp_s=t, p_world=p, pitch_rad=pitch, expires_s=t + 2.0))
        site.step()
    p_hold = site.observe().T_world_tcp.translation().copy()
    assert site.apply(ArmCommand(stamp_s=clock.now_s(), hold=True)).accepted
    path = []
    for _ in range(2000):
        clock.advance(0.001)
        site.step()
        path.append(site.observe().T_world_tcp.translation().copy())
    tcp = np.asarray(path)
    # It brakes from 0.1 m/s over about 2 mm (measured 2.04 mm) ...
    assert np.linalg.norm(tcp - p_hold, axis=1).max() < 0.003
    # ... and, held where it stopped, is not pulled back over that distance: from 0.2 s on
    # it moves 0.13 mm at most (1.03 mm when the hold stayed anchored where it began).
    after = tcp[200:]
    assert np.linalg.norm(after - after[0], axis=1).max() < 0.0003
