"""Bad commands are rejected and counted; the arm holds its pose, never jumps."""

from __future__ import annotations

import math

import numpy as np
import pytest

from teletwin.clock import SimClock
from teletwin.scene import parse_scene
from teletwin.sim import ArmCommand, GripperCommand, ImpedanceGains, SimSite
from teletwin.sim.guard import GuardLimits, Workspace, step_toward


@pytest.fixture(scope="module")
def scene():
    box = {"far": {"kind": "box", "position": [-1.5, 1.5, 0.1], "size": [0.1, 0.1, 0.1]}}
    return parse_scene({"name": "test", "objects": box})


def _tcp(site: SimSite) -> np.ndarray:
    return site.observe().T_world_tcp.translation()


BAD = [
    ArmCommand(stamp_s=0.0, p_world=[float("nan"), 0.0, 0.5]),
    ArmCommand(stamp_s=0.0, p_world=[0.5, 0.0, 0.5], pitch_rad=float("inf")),
    ArmCommand(stamp_s=0.0, p_world=[5.0, 0.0, 0.5]),  # far outside the workspace
    ArmCommand(stamp_s=0.0, gripper=GripperCommand("position", 0.5, 10.0)),  # > max opening
    ArmCommand(stamp_s=0.0, gripper=GripperCommand("force", 0.0, -3.0)),
    ArmCommand(stamp_s=0.0, gains=ImpedanceGains(stiffness_n_per_m=1e6)),
    ArmCommand(stamp_s=0.0, p_world="not a point"),  # type: ignore[arg-type]
    "a string is not a command",
]


def test_bad_commands_are_rejected_counted_and_the_arm_holds(scene) -> None:
    clock = SimClock()
    site = SimSite(scene, clock=clock)
    p0 = _tcp(site)
    for cmd in BAD:
        verdict = site.apply(cmd)
        assert not verdict.accepted, cmd
        assert verdict.reason
    clock.advance(0.5)
    site.step()
    obs = site.observe()
    assert obs.commands.rejected == len(BAD)
    assert obs.commands.accepted == 0
    assert np.linalg.norm(_tcp(site) - p0) < 0.001  # held within 1 mm


def test_old_and_expired_commands_are_dropped(scene) -> None:
    clock = SimClock()
    site = SimSite(scene, clock=clock)
    p0 = _tcp(site)
    assert site.apply(ArmCommand(stamp_s=1.0, p_world=p0)).accepted
    assert not site.apply(ArmCommand(stamp_s=0.5, p_world=p0 + np.array([0.05, 0, 0]))).accepted
    clock.advance(2.0)
    site.step()
    late = ArmCommand(stamp_s=1.5, p_world=p0 + np.array([0.05, 0, 0]), expires_s=1.9)
    assert site.apply(late).reason == "expired"


def test_watchdog_holds_when_the_command_expires(scene) -> None:
    clock = SimClock()
    site = SimSite(scene, clock=clock)
    p0 = _tcp(site)
    site.apply(ArmCommand(stamp_s=0.0, p_world=p0 + np.array([0.2, 0, 0]), expires_s=0.2))
    clock.advance(1.0)
    site.step()
    moved = _tcp(site)[0] - p0[0]
    # The anchor moves at <= 0.3 m/s for 0.2 s then stops: about 6 cm, far short of 20 cm.
    assert 0.03 < moved < 0.08


def test_step_command_is_rate_limited_not_a_jump(scene) -> None:
    clock = SimClock()
    site = SimSite(scene, clock=clock, limits=GuardLimits(max_speed_m_s=0.2))
    p0 = _tcp(site)
    site.apply(ArmCommand(stamp_s=0.0, p_world=p0 + np.array([0.0, 0.25, -0.1])))
    speeds = []
    prev = p0
    for _ in range(100):  # 2 s: the 0.27 m ramp takes 1.35 s
        clock.advance(0.02)
        site.step()
        p = _tcp(site)
        speeds.append(np.linalg.norm(p - prev) / 0.02)
        prev = p
    assert max(speeds) < 0.2 * 1.15  # 15 %: tracking lag catching up at the end of the ramp
    assert np.linalg.norm(prev - (p0 + np.array([0.0, 0.25, -0.1]))) < 0.005


def test_target_slightly_outside_is_clamped_onto_the_workspace(scene) -> None:
    clock = SimClock()
    site = SimSite(scene, clock=clock)
    ws: Workspace = site.workspace
    p = np.array([0.4, 0.0, -0.05])  # 7 cm below the floor margin
    verdict = site.apply(ArmCommand(stamp_s=0.0, p_world=p))
    assert verdict.accepted and verdict.clamped
    assert verdict.p_goal_world is not None
    assert verdict.p_goal_world[2] == pytest.approx(ws.box_min_world[2])
    assert site.observe().commands.clamped == 1


def test_workspace_clamp_keeps_the_wrist_in_reach(scene) -> None:
    spec = scene.robot
    ws = Workspace.from_robot(spec)
    far = spec.shoulder_world + np.array([2.0, 0.0, 0.0])
    p = ws.clamp(far, 0.0)
    wrist = p - np.array([spec.hand_m, 0.0, 0.0])
    assert np.linalg.norm(wrist - spec.shoulder_world) == pytest.approx(ws.wrist_max_m)


def test_step_toward_limits_the_step() -> None:
    out = step_toward(np.zeros(3), np.array([3.0, 4.0, 0.0]), 1.0)
    np.testing.assert_allclose(out, [0.6, 0.8, 0.0])
    np.testing.assert_allclose(step_toward(np.zeros(3), np.ones(3), 10.0), np.ones(3))
    assert math.isclose(float(np.linalg.norm(out)), 1.0)
