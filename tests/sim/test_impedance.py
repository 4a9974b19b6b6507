"""Cartesian impedance control on test worlds built in code (numbers from the issue)."""

from __future__ import annotations

import numpy as np
import pytest

from teletwin.clock import SimClock
from teletwin.scene import parse_scene
from teletwin.sim import ArmCommand, ImpedanceGains, SimSite
from teletwin.sim.robot_mjcf import FINGER_LENGTH_M, TCP_FROM_PALM_M

TIP_M = FINGER_LENGTH_M - TCP_FROM_PALM_M  # fingertips below the TCP when pointing down


def _site(objects: dict) -> tuple[SimSite, SimClock]:
    clock = SimClock()
    return SimSite(parse_scene({"name": "test", "objects": objects}), clock=clock), clock


FAR_BOX = {"far": {"kind": "box", "position": [-1.5, 1.5, 0.1], "size": [0.1, 0.1, 0.1]}}


def test_free_space_step_settles_fast_without_overshoot() -> None:
    site, clock = _site(FAR_BOX)
    p0 = site.observe().T_world_tcp.translation()
    goal = p0 + np.array([0.10, 0.0, 0.0])
    site.apply(ArmCommand(stamp_s=0.0, p_world=goal))
    xs = []
    for _ in range(1500):
        clock.advance(0.001)
        site.step()
        xs.append(site.observe().T_world_tcp.translation())
    xs = np.array(xs)
    err = np.linalg.norm(xs - goal, axis=1)
    settled_after_s = (np.nonzero(err > 0.002)[0].max() + 1) * 0.001
    overshoot = (xs[:, 0] - p0[0]).max() / 0.10 - 1.0
    # Issue: settles within 2 mm in <= 1 s with <= 10 % overshoot.
    assert settled_after_s <= 1.0
    assert overshoot <= 0.10
    # The other axes barely move during a pure-x step (decoupled by the task Jacobian).
    assert np.abs(xs[:, 1:] - p0[1:]).max() < 0.005


def _push(offset_m: float, stiffness: float, limit_n: float) -> tuple[float, float]:
    """Command the fingertips ``offset_m`` below a table top; return (final, peak) force."""
    table = {"table": {"kind": "box", "position": [0.5, 0.0, 0.15], "size": [0.4, 0.4, 0.3]}}
    site, clock = _site(table)
    gains = ImpedanceGains(stiffness_n_per_m=stiffness, force_limit_n=limit_n)
    top = 0.30
    site.apply(ArmCommand(stamp_s=0.0, p_world=[0.5, 0.0, top - offset_m + TIP_M], gains=gains))
    peak = 0.0
    for _ in range(3000):
        clock.advance(0.001)
        site.step()
        peak = max(peak, float(np.linalg.norm(site.observe().wrist_force_world_n)))
    final = site.observe().wrist_force_world_n
    assert final[2] > 0  # the table pushes the gripper up
    return float(np.linalg.norm(final)), peak


def test_push_into_misplaced_wall_gives_stiffness_times_offset() -> None:
    # The model put the surface 2 cm further than it is: the target lies 2 cm inside.
    final, peak = _push(0.02, stiffness=500.0, limit_n=30.0)
    assert final == pytest.approx(500.0 * 0.02, rel=0.20)  # issue: within 20 % of K x 2 cm
    assert peak < 30.0  # and never above the force limit, including the impact


def test_force_limit_caps_a_deep_push() -> None:
    # 20 cm inside at 500 N/m would be 100 N; the spring saturates at the 25 N limit.
    final, peak = _push(0.20, stiffness=500.0, limit_n=25.0)
    assert final <= 25.0 * 1.02  # 2 %: contact penetration and posture terms
    assert final > 20.0  # it does push at the limit
    # The impact at the full 0.3 m/s approach adds the arm's momentum on top of the capped
    # spring for a few ms (measured ~1.5x); only the controller's own force is capped.
    assert peak < 25.0 * 1.6


def test_null_space_posture_moves_wrist_without_moving_tcp() -> None:
    # With the pitch free, the posture term alone sets the wrist; the TCP must stay put.
    site, clock = _site(FAR_BOX)
    p0 = site.observe().T_world_tcp.translation()
    q0 = site.observe().q_rad
    gains = ImpedanceGains(pitch_stiffness_nm_per_rad=0.0, posture_stiffness_nm_per_rad=8.0)
    site.apply(ArmCommand(stamp_s=0.0, p_world=p0, gains=gains))
    site._q_posture = q0 + np.array([0.0, 0.0, -0.3, 0.3])  # a different elbow/wrist split
    clock.advance(2.0)
    site.step()
    obs = site.observe()
    assert np.linalg.norm(obs.T_world_tcp.translation() - p0) < 0.003
    assert abs(obs.q_rad[3] - q0[3]) > 0.05  # the wrist did move in the null space
