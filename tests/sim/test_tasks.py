"""Task mechanics: lever pulled along a scripted path, button press, ball grasp."""

from __future__ import annotations

import math

import numpy as np
import pytest

from teletwin.clock import SimClock
from teletwin.scene import load_world
from teletwin.sim import ArmCommand, GripperCommand, SimSite
from teletwin.sim.robot_mjcf import FINGER_LENGTH_M, TCP_FROM_PALM_M
from teletwin.sim.tasks import LEVER_DETENT_NM, lever_detent_torque

TIP_M = FINGER_LENGTH_M - TCP_FROM_PALM_M


def _go(site: SimSite, clock: SimClock, p, pitch: float, grip=None, dur_s: float = 1.0) -> None:
    site.apply(ArmCommand(stamp_s=clock.now_s(), p_world=p, pitch_rad=pitch, gripper=grip))
    clock.advance(dur_s)
    site.step()


def test_detent_has_wells_at_open_and_shut() -> None:
    assert lever_detent_torque(0.0) == pytest.approx(0.0)
    assert lever_detent_torque(math.radians(15)) == pytest.approx(-LEVER_DETENT_NM)  # back to 0
    assert lever_detent_torque(math.radians(45)) == pytest.approx(LEVER_DETENT_NM)  # on to 60°
    assert lever_detent_torque(math.radians(65)) < 0  # held at the 60° well


def test_scripted_pull_from_the_true_handle_pose_shuts_the_lever() -> None:
    world = load_world("smoke-lever")
    true = world.true_scene()  # the script knows the truth (as after calibration)
    clock = SimClock()
    site = SimSite(world, clock=clock)
    root = true.feature("lever.handle_root").p_world
    r = 0.20
    grasp = root + np.array([0.0, 0.0, r])
    _go(
        site,
        clock,
        grasp + np.array([-0.15, 0.0, 0.0]),
        0.0,
        GripperCommand("position", 0.08, 15.0),
        2.0,
    )
    _go(site, clock, grasp, 0.0, None, 1.5)
    _go(site, clock, grasp, 0.0, GripperCommand("position", 0.0, 15.0), 0.7)
    # The handle tips towards the robot (world −x) about the hinge; follow its arc.
    for th in np.radians(np.arange(5, 66, 5)):
        _go(site, clock, root + r * np.array([-np.sin(th), 0.0, np.cos(th)]), -th, None, 0.25)
    task = site.observe().task
    assert task.lever_angle_rad["lever"] > math.radians(45)  # issue: past 45°
    assert task.lever_shut["lever"]
    assert [e.name for e in site.events()].count("lever_shut") == 1


def test_scripted_press_raises_fan_on_and_the_fan_turns() -> None:
    world = load_world("smoke-lever")
    true = world.true_scene()
    clock = SimClock()
    site = SimSite(world, clock=clock)
    centre = true.feature("fan_button.center").p_world
    normal = true.expand("fan_button").joints[0].T_world_joint.rotation().as_matrix()[:, 2]
    closed = GripperCommand("position", 0.0, 10.0)
    _go(site, clock, centre + normal * (0.10 + TIP_M), 0.0, closed, 2.0)
    assert not site.observe().task.fan_on["fan"]
    _go(site, clock, centre - normal * (0.02 - TIP_M), 0.0, None, 1.0)  # 2 cm past the cap
    names = [e.name for e in site.events()]
    assert names.count("fan_on") == 1
    obs = site.observe()
    assert obs.task.button_depth_m["fan_button"] > 0.003
    _go(site, clock, centre + normal * (0.10 + TIP_M), 0.0, None, 1.0)
    obs = site.observe()
    assert not obs.task.button_pressed["fan_button"]  # the spring pushed it back
    assert obs.task.fan_on["fan"]  # latched on
    assert obs.task.fan_speed_rad_s["fan"] > 5.0  # and turning
    assert [e.name for e in site.events()].count("fan_on") == 0


def test_ball_rests_with_its_contact_stiffness_and_is_grasped_and_held() -> None:
    world = load_world("space-ball")
    ball = world.scene.objects["ball"]
    clock = SimClock()
    site = SimSite(world, clock=clock)
    clock.advance(0.5)
    site.step()
    b = site.observe().ground_truth.T_world_object["ball"].translation()
    sink = world.scene.value("ball.position.z") - b[2]
    # Resting on the table the ball sinks m g / K (the scene's K): 0.33 mm for K = 3000 N/m.
    assert sink == pytest.approx(ball.mass_kg * 9.81 / ball.stiffness_n_per_m, rel=0.10)
    _go(
        site,
        clock,
        b + np.array([0, 0, 0.12]),
        math.pi / 2,
        GripperCommand("position", 0.09, 10.0),
        1.5,
    )
    _go(site, clock, b, math.pi / 2, None, 1.5)
    _go(site, clock, b, math.pi / 2, GripperCommand("position", 0.0, 8.0), 1.0)
    obs = site.observe()
    np.testing.assert_allclose(obs.finger_force_n, [8.0, 8.0], rtol=0.05)  # pads feel the grip
    _go(site, clock, b + np.array([0, 0, 0.05]), math.pi / 2, None, 1.0)
    lifted = site.observe().ground_truth.T_world_object["ball"].translation()
    clock.advance(2.0)
    site.step()
    held = site.observe().ground_truth.T_world_object["ball"].translation()
    # 5 cm lift less the impedance sag under the ball's weight (m g / K_arm ≈ 1.2 mm).
    assert held[2] - b[2] > 0.045
    assert np.linalg.norm(held - lifted) < 0.002  # held for 2 s without slipping


def test_gripper_design_data_matches_the_simulated_gripper() -> None:
    # The master's twin models the grip from RobotSpec; the site must build the same hand.
    from teletwin.scene.robot import RobotSpec
    from teletwin.sim.gripper import FINGER_KP_N_PER_M
    from teletwin.sim.robot_mjcf import FINGER_LENGTH_M, TCP_FROM_PALM_M

    assert RobotSpec.finger_stiffness_n_per_m == FINGER_KP_N_PER_M
    assert RobotSpec.finger_tip_m == pytest.approx(FINGER_LENGTH_M - TCP_FROM_PALM_M)


def test_a_squeezed_ball_has_its_scene_stiffness_against_each_pad() -> None:
    # Zhu eq. 8: F = K Δl per finger. The pads are position-servoed springs (k_f) in series
    # with the contact; the pad-ball contact alone must realise the scene's K.
    world = load_world("space-ball")
    K = world.scene.objects["ball"].stiffness_n_per_m
    r = world.scene.value("ball.radius")
    clock = SimClock()
    site = SimSite(world, clock=clock)
    clock.advance(0.3)
    site.step()
    b = site.observe().ground_truth.T_world_object["ball"].translation()
    _go(
        site,
        clock,
        b + np.array([0, 0, 0.12]),
        math.pi / 2,
        GripperCommand("position", 0.095, 10.0),
        1.5,
    )
    _go(site, clock, b, math.pi / 2, None, 1.6)
    _go(site, clock, b, math.pi / 2, GripperCommand("position", 0.060, 15.0), 1.5)
    obs = site.observe()
    q = site.data.qpos[site.arm.finger_qpos]
    penetration = r - q
    assert np.all(penetration > 0.001)  # really squeezed
    np.testing.assert_allclose(obs.finger_force_n / penetration, K, rtol=0.01)
