"""Arm kinematics of the robot's design data (pure numpy, shared by the site and the twin)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from teletwin.errors import SceneError
from teletwin.geometry import SE3, SO3
from teletwin.scene.robot import (
    RobotSpec,
    forward_kinematics,
    hand_pitch_rad,
    inverse_kinematics,
    parse_robot,
)

SPEC = RobotSpec(
    T_world_base=SE3.from_rotation_and_translation(SO3.from_z_radians(0.3), [0.1, -0.2, 0.05])
)


def test_zero_posture_points_straight_up() -> None:
    spec = RobotSpec(T_world_base=SE3.identity())
    Ts = forward_kinematics(spec, np.zeros(4))
    # All links vertical: the TCP is the sum of the link lengths above the base.
    np.testing.assert_allclose(Ts.translation()[-1], [0, 0, 0.30 + 0.45 + 0.40 + 0.16], atol=1e-12)


def test_home_posture_points_down_at_the_home_point() -> None:
    q = SPEC.home_q()
    Ts = forward_kinematics(SPEC, q)
    np.testing.assert_allclose(Ts.translation()[-1], SPEC.home_tcp_world(), atol=1e-12)
    approach = Ts.as_matrix()[-1][:3, 2]
    np.testing.assert_allclose(approach, [0, 0, -1], atol=1e-12)  # gripper points down
    assert hand_pitch_rad(q) == pytest.approx(np.pi / 2)
    assert np.all(q >= SPEC.joint_lower_rad) and np.all(q <= SPEC.joint_upper_rad)


@settings(max_examples=60, deadline=None)
@given(st.floats(0.25, 0.75), st.floats(-np.pi, np.pi), st.floats(-0.2, 0.5), st.floats(-0.5, 1.6))
def test_inverse_kinematics_round_trips(r: float, heading: float, dz: float, pitch: float) -> None:
    p = SPEC.shoulder_world + np.array([r * np.cos(heading), r * np.sin(heading), dz])
    q = inverse_kinematics(SPEC, p, pitch)
    if q is None:  # out of reach for this pitch: nothing to check
        return
    Ts = forward_kinematics(SPEC, q)
    np.testing.assert_allclose(Ts.translation()[-1], p, atol=1e-9)
    assert hand_pitch_rad(q) == pytest.approx(pitch, abs=1e-9)
    assert q[2] >= 0.0  # elbow up


def test_unreachable_target_returns_none() -> None:
    assert inverse_kinematics(SPEC, SPEC.shoulder_world + np.array([3.0, 0.0, 0.0]), 0.0) is None


def test_parse_robot_rejects_unknown_fields_and_nan() -> None:
    with pytest.raises(SceneError, match="unknown field"):
        parse_robot({"arm_length": 1.0}, "s.yaml: robot")
    with pytest.raises(SceneError, match="finite"):
        parse_robot({"base_position": [0, float("nan"), 0]}, "s.yaml: robot")
    spec = parse_robot({"base_yaw": 0.5, "forearm_m": 0.42}, "s.yaml: robot")
    assert spec.forearm_m == 0.42
    with pytest.raises(SceneError, match="hand_m"):
        parse_robot({"hand_m": -0.1}, "s.yaml: robot")
