"""Markers on rendered images → correspondences → calibration, with known answers."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from typing import Any

import numpy as np
import pytest

from teletwin.calibrate import (
    SIGMA_FLOOR_PX,
    Correspondence,
    calibrate,
    marker_correspondences,
)
from teletwin.clock import SimClock
from teletwin.errors import CalibrationError
from teletwin.scene import Scene, World, load_world, parse_scene
from teletwin.sim import SimSite

LEVER_POSE = ("lever.position.x", "lever.position.y", "lever.position.z", "lever.yaw")
STOWED_Q_RAD = np.deg2rad([170.0, 90.0, 0.0, 0.0])  # the arm turned back, below the cameras
INTR = {"fx": 525.0, "fy": 525.0, "cx": 319.5, "cy": 239.5, "width": 640, "height": 480}


def _render(world: World, cameras: tuple[str, ...]) -> dict[str, np.ndarray]:
    import mujoco

    mj: Any = mujoco
    site = SimSite(world, clock=SimClock())
    try:
        site.data.qpos[site.arm.qpos] = STOWED_Q_RAD
        mj.mj_forward(site.model, site.data)
        return {c: site.render(c).rgb for c in cameras}
    finally:
        site.close()


def _points(images: dict[str, np.ndarray], scene: Scene, prefix: str = "") -> list[Correspondence]:
    out: list[Correspondence] = []
    for cam, img in images.items():
        det = marker_correspondences(img, cam, scene)
        out += [p for p in det.points if p.feature.startswith(prefix)]
    return out


@pytest.fixture(scope="module")
def lever_world() -> World:
    return load_world("smoke-lever-markers")


@pytest.fixture(scope="module")
def lever_images(lever_world: World) -> dict[str, np.ndarray]:
    return _render(lever_world, ("left", "right"))


def test_corners_land_where_the_true_scene_projects_them(lever_world, lever_images) -> None:
    truth = lever_world.true_scene()
    errors, sigmas = [], []
    for cam, img in lever_images.items():
        det = marker_correspondences(img, cam, lever_world.scene)
        assert ("DICT_4X4_50", 0) in det.found  # the lever's marker, in both cameras
        assert det.unknown == det.ambiguous == det.unrefined == 0
        for p in det.points:
            expected = truth.camera(cam).project(truth.feature(p.feature).p_world[None]).pixels[0]
            errors.append(np.linalg.norm(np.array(p.pixel) - expected))
            sigmas.append(p.sigma_px)
    errors_a = np.array(errors)
    # Measured 0.05–0.17 px on these 20–40 px markers (edge-line refinement); cornerSubPix
    # alone is off by 0.3–0.7 px here. The reported σ covers the observed spread.
    assert len(errors) >= 16
    assert errors_a.max() < 0.3
    rms = float(np.sqrt(np.mean(errors_a**2)))
    assert 0.5 * np.median(sigmas) < rms / np.sqrt(2) < 2.0 * np.median(sigmas)
    assert min(sigmas) >= SIGMA_FLOOR_PX


def test_lever_pose_from_markers_in_stereo(lever_world, lever_images) -> None:
    points = _points(lever_images, lever_world.scene, "lever.")
    assert len(points) == 8  # one marker, two cameras
    r = calibrate(lever_world.scene, points, LEVER_POSE, rng=np.random.default_rng(0))
    assert r.trusted, r.problems
    e = np.array([r.estimate[n] - lever_world.true_value(n) for n in LEVER_POSE])
    cams = lever_world.scene.cameras
    mid = 0.5 * (cams["left"].position_world + cams["right"].position_world)
    los = lever_world.true_scene().T_world_object("lever").translation() - mid
    los /= np.linalg.norm(los)
    along = float(e[:3] @ los)
    across = float(np.linalg.norm(e[:3] - along * los))
    sigma_along = float(np.sqrt(los @ r.covariance[:3, :3] @ los))
    # From the design data's 4.5 cm / 3° error: across the line of sight below 0.3 mm, along
    # it below 1.5 mm (measured 0.97 mm on this noise-free pair, within 2 of its σ ≈ 1 mm,
    # a 12 cm baseline at 1.1 m), yaw below 0.5°.
    assert across < 0.3e-3, e
    assert abs(along) < 1.5e-3 and abs(along) < 2.0 * sigma_along, (along, sigma_along)
    assert abs(e[3]) < np.deg2rad(0.5)
    # The corners' σ is honest: the residual scale of the fit is near 1.
    assert 0.4 < r.residual_scale < 2.0


def test_camera_mount_error_from_markers() -> None:
    base = load_world("smoke-lever-markers")
    errors = {
        "camera.left.yaw": 0.006,
        "camera.left.pitch": -0.004,
        "camera.left.position.z": 0.006,
    }
    world = World(scene=base.scene, errors=errors)  # the lever where the design data says
    images = _render(world, ("left",))
    points = _points(images, world.scene)
    assert {p.feature.partition(".")[0] for p in points} == {"lever", "box"}
    est = [
        f"camera.left.{k}"
        for k in ("position.x", "position.y", "position.z", "roll", "pitch", "yaw")
    ]
    r = calibrate(world.scene, points, est, rng=np.random.default_rng(0))
    assert r.trusted, r.problems
    pos = np.array([r.estimate[n] - world.true_value(n) for n in est[:3]])
    ang = np.array([r.estimate[n] - world.true_value(n) for n in est[3:]])
    sig = np.array([r.sigma[n] for n in est])
    # A 6 mm / 0.34° mount error, recovered from three markers in one camera to 3 mm and
    # 0.15° (measured 1.6 mm and 0.07°; σ 1–1.4 mm and 0.03–0.08°), each within 3 σ.
    assert np.linalg.norm(pos) < 3e-3, (pos, sig)
    assert np.abs(ang).max() < np.deg2rad(0.15), (ang, sig)
    assert np.all(np.abs(np.concatenate([pos, ang])) < 3 * sig), sig


def _robot_scene() -> dict[str, Any]:
    plates = [
        {"id": 10, "family": "DICT_4X4_50", "size_m": 0.06, "position": [0.096, 0.0, 0.17],
         "rpy_deg": [90, 0, 90]},
        {"id": 11, "family": "DICT_4X4_50", "size_m": 0.06,
         "position": [0.096 * np.cos(0.7), -0.096 * np.sin(0.7), 0.07], "rpy_deg": [90, 0, 50]},
        {"id": 12, "family": "DICT_4X4_50", "size_m": 0.06,
         "position": [0.096 * np.cos(0.7), 0.096 * np.sin(0.7), 0.07], "rpy_deg": [90, 0, 130]},
    ]  # fmt: skip
    return {
        "name": "robot-base",
        "robot": {"base_position": [0.0, 0.0, 0.0], "base_yaw": 0.0, "markers": plates},
        "cameras": {
            "front": {"intrinsics": INTR, "position": [0.95, 0.06, 0.45], "look_at": [0, 0, 0.12]},
            "side": {"intrinsics": INTR, "position": [0.95, -0.06, 0.45], "look_at": [0, 0, 0.12]},
        },
        "objects": {
            "crate": {"kind": "box", "position": [-1.0, 1.0, 0.1], "size": [0.2, 0.2, 0.2]}
        },
    }


def test_robot_base_error_from_its_markers() -> None:
    scene = parse_scene(_robot_scene())
    errors = {
        "robot.base.position.x": 0.012,
        "robot.base.position.y": -0.008,
        "robot.base.yaw": 0.03,
    }
    world = World(scene=scene, errors=errors)
    images = _render(world, ("front", "side"))
    points = _points(images, scene)
    assert len(points) == 24  # three plates, two cameras
    est = [
        "robot.base.position.x",
        "robot.base.position.y",
        "robot.base.position.z",
        "robot.base.yaw",
    ]
    r = calibrate(scene, points, est, rng=np.random.default_rng(0))
    assert r.trusted, r.problems
    e = np.array([r.estimate[n] - world.true_value(n) for n in est])
    # 1.2 cm and 1.7° off, recovered to a millimetre and 0.1°.
    assert np.linalg.norm(e[:3]) < 1.0e-3, e
    assert abs(e[3]) < np.deg2rad(0.1)


def test_robot_base_error_from_its_links_at_known_joint_angles() -> None:
    import mujoco

    mj: Any = mujoco
    q = np.array([0.2, -0.35, 1.2, 0.3])  # the site's measured joint angles
    plates = [
        {"id": 20, "family": "DICT_4X4_50", "size_m": 0.05, "link": "upper_arm",
         "position": [0.041, 0.0, 0.22], "rpy_deg": [90, 0, 90]},
        {"id": 21, "family": "DICT_4X4_50", "size_m": 0.05, "link": "pedestal",
         "position": [0.096, 0.0, 0.12], "rpy_deg": [90, 0, 90]},
        {"id": 22, "family": "DICT_4X4_50", "size_m": 0.05, "link": "turret",
         "position": [0.071, 0.0, 0.27], "rpy_deg": [90, 0, 90]},
    ]  # fmt: skip
    data = _robot_scene()
    data["robot"]["markers"] = plates
    data["cameras"] = {
        name: {"intrinsics": INTR, "position": [1.3, y, 0.9], "look_at": [0.2, 0.05, 0.55]}
        for name, y in (("front", 0.06), ("side", -0.06))
    }
    scene = parse_scene(data).with_robot_q(q)
    errors = {
        "robot.base.position.x": -0.01,
        "robot.base.position.z": 0.006,
        "robot.base.yaw": -0.02,
    }
    world = World(scene=scene, errors=errors)
    site = SimSite(world, clock=SimClock())
    try:
        site.data.qpos[site.arm.qpos] = q
        mj.mj_forward(site.model, site.data)
        images = {c: site.render(c).rgb for c in ("front", "side")}
    finally:
        site.close()
    points = _points(images, scene)
    assert {p.feature.rpartition(".")[0] for p in points} == {
        "robot.marker_20", "robot.marker_21", "robot.marker_22",
    }  # fmt: skip
    est = [
        "robot.base.position.x",
        "robot.base.position.y",
        "robot.base.position.z",
        "robot.base.yaw",
    ]
    r = calibrate(scene, points, est, rng=np.random.default_rng(0))
    assert r.trusted, r.problems
    e = np.array([r.estimate[n] - world.true_value(n) for n in est])
    # The arm's own links (upper arm, turret) drawn at the measured q, and its pedestal, pin
    # its base: 1.2 cm and 1.1° off, recovered to 1.5 mm and 0.15°.
    assert np.linalg.norm(e[:3]) < 1.5e-3, e
    assert abs(e[3]) < np.deg2rad(0.15), e


def test_a_marker_whose_quiet_zone_is_occluded_is_left_out() -> None:
    import mujoco

    from teletwin.scene import inverse_kinematics

    mj: Any = mujoco
    world = load_world("smoke-lever-markers")
    site = SimSite(world, clock=SimClock())
    try:
        # The hand parked low in front of the fan box: in the left image the arm's edge runs
        # along the left side of tag 2, over its white border but not its black square.
        q = inverse_kinematics(site.spec, np.array([0.15, -0.05, 0.25]), np.pi / 2)
        site.data.qpos[site.arm.qpos] = q
        mj.mj_forward(site.model, site.data)
        image = site.render("left").rgb
    finally:
        site.close()
    det = marker_correspondences(image, "left", world.scene)
    # OpenCV decodes tag 2 and puts a corner 1.5 px off (the occluder's edge); the side's
    # contrast gives it away, and it is counted, not used.
    assert det.unrefined == 1
    assert ("apriltag_36h11", 2) not in det.found and ("DICT_4X4_50", 0) in det.found
    truth = world.true_scene()
    for p in det.points:
        uv = truth.camera("left").project(truth.feature(p.feature).p_world[None]).pixels[0]
        assert np.linalg.norm(np.array(p.pixel) - uv) < 0.3, p.feature


def test_unknown_and_foreign_markers_are_ignored_and_counted(lever_world, lever_images) -> None:
    # A scene that knows one DICT_4X4_50 marker, id 1: the lever's DICT_4X4_50 id 0 in the
    # image is found and counted as unknown; the box's AprilTags are of a family this scene
    # does not use, so they are not even looked for.
    known_box_only = parse_scene(
        {
            "name": "box-only",
            "cameras": {"left": {"intrinsics": INTR, "position": [-0.30, 0.06, 0.95],
                                 "look_at": [0.66, 0.06, 0.60]}},
            "objects": {"box": {"kind": "box", "position": [0.72, -0.22, 0.25],
                                "size": [0.24, 0.24, 0.50],
                                "markers": [{"id": 1, "family": "DICT_4X4_50", "size_m": 0.05,
                                             "face": "-x"}]}},
        }
    )  # fmt: skip
    det = marker_correspondences(lever_images["left"], "left", known_box_only)
    assert det.points == () and det.found == ()
    assert det.unknown == 1  # the lever's id 0 is not in this scene


def test_bad_input_is_refused(lever_world, lever_images) -> None:
    with pytest.raises(CalibrationError, match="unknown camera 'middle'"):
        marker_correspondences(lever_images["left"], "middle", lever_world.scene)
    with pytest.raises(CalibrationError, match="640x480 RGB uint8"):
        marker_correspondences(lever_images["left"][:100], "left", lever_world.scene)
    plain = load_world("smoke-lever").scene
    with pytest.raises(CalibrationError, match="has no markers"):
        marker_correspondences(lever_images["left"], "left", plain)
