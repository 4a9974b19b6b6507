"""Camera mounts and the robot base as named parameters."""

import numpy as np
import pytest

from teletwin.errors import SceneError
from teletwin.scene import World, load_scene, parse_scene, save_scene


def test_mount_parameters_are_named_like_any_other() -> None:
    s = load_scene("smoke-lever")
    for cam in ("left", "right"):
        for k in ("position.x", "position.y", "position.z", "roll", "pitch", "yaw"):
            assert f"camera.{cam}.{k}" in s.parameters
    for k in ("position.x", "position.y", "position.z", "yaw"):
        assert f"robot.base.{k}" in s.parameters
    # The left camera looks 20° down at the lever, straight ahead (yaw 0), level (roll 0).
    assert s.value("camera.left.pitch") == pytest.approx(np.arctan2(0.35, 0.96), abs=1e-9)
    assert s.value("camera.left.yaw") == pytest.approx(0.0, abs=1e-12)
    assert s.value("camera.left.roll") == pytest.approx(0.0, abs=1e-12)
    assert s.value("camera.left.position.z") == pytest.approx(0.95)
    assert s.parameters["camera.left.yaw"].unit == "rad"
    assert s.parameters["robot.base.position.x"].sigma == 0.01


def test_yaw_pans_pitch_tilts_roll_turns_about_the_optical_axis() -> None:
    s = load_scene("smoke-lever")
    cam0 = s.camera("left")
    z0 = cam0.optical_axis_world
    panned = s.with_offsets({"camera.left.yaw": 0.1}).camera("left")
    assert panned.position_world == pytest.approx(cam0.position_world)
    # A pan turns the line of sight about world z by 0.1 rad: its heading changes, not its tilt.
    z1 = panned.optical_axis_world
    assert np.arctan2(z1[1], z1[0]) - np.arctan2(z0[1], z0[0]) == pytest.approx(0.1)
    assert z1[2] == pytest.approx(z0[2])
    tilted = s.with_offsets({"camera.left.pitch": 0.05}).camera("left")
    assert np.arcsin(-tilted.optical_axis_world[2]) == pytest.approx(np.arcsin(-z0[2]) + 0.05)
    rolled = s.with_offsets({"camera.left.roll": 0.2}).camera("left")
    assert rolled.optical_axis_world == pytest.approx(z0)


def test_a_world_moves_the_camera_and_the_robot() -> None:
    s = load_scene("smoke-lever")
    w = World(scene=s, errors={"camera.right.position.y": -0.01, "robot.base.yaw": 0.02})
    t = w.true_scene()
    assert t.camera("right").position_world[1] == pytest.approx(-0.07)
    assert t.robot.T_world_base.rotation().as_rpy_radians()[2] == pytest.approx(0.02)
    assert s.robot.T_world_base.rotation().as_rpy_radians()[2] == pytest.approx(0.0)


def test_mount_sigma_from_the_file_and_round_trip(tmp_path) -> None:
    intr = {"fx": 500.0, "fy": 500.0, "cx": 319.5, "cy": 239.5, "width": 640, "height": 480}
    data = {
        "objects": {"crate": {"kind": "box", "position": [1, 0, 0.5], "size": [0.2, 0.2, 0.2]}},
        "cameras": {"c": {"intrinsics": intr, "position": [0, 0, 1], "look_at": [1, 0, 0.5],
                          "sigma": {"yaw": 0.002, "position.x": 0.004}}},
        "robot": {"base_yaw": 0.1, "sigma": {"yaw": 0.01}},
    }  # fmt: skip
    s = parse_scene(data, source="m.yaml")
    assert s.parameters["camera.c.yaw"].sigma == 0.002
    assert s.parameters["camera.c.pitch"].sigma == 0.02  # the default
    assert s.parameters["robot.base.yaw"].sigma == 0.01
    save_scene(s, tmp_path / "back.yaml")
    back = load_scene(tmp_path / "back.yaml")
    for n, p in s.parameters.items():
        assert back.parameters[n].nominal == pytest.approx(p.nominal, abs=1e-8), n
        assert back.parameters[n].sigma == p.sigma, n
    bad = {**data, "cameras": {"c": {**data["cameras"]["c"], "sigma": {"yaw_deg": 1}}}}
    with pytest.raises(SceneError, match=r"m.yaml: cameras.c.sigma.yaw_deg: not a mount"):
        parse_scene(bad, source="m.yaml")
    with pytest.raises(SceneError, match=r"unknown parameter 'camera\.c\.heading'"):
        s.with_values({"camera.c.heading": 0.0})
