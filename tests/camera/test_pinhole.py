"""Projection against cv2.projectPoints, back-projection round trip, visibility."""

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from teletwin.camera import Camera, Intrinsics, look_at
from teletwin.errors import CameraError

DIST = np.array([0.08, -0.15, 0.001, -0.002, 0.03])


def _camera(dist: np.ndarray = DIST) -> Camera:
    intr = Intrinsics(525.0, 527.0, 319.5, 241.0, 640, 480, dist)
    return Camera("left", intr, look_at([-0.3, 0.06, 0.95], [0.66, 0.06, 0.6]))


def test_projection_matches_opencv_project_points() -> None:
    cam = _camera()
    rng = np.random.default_rng(1)
    pts = rng.uniform([0.3, -0.4, 0.3], [1.5, 0.4, 1.1], (200, 3))
    T = cam.T_camera_world.as_matrix()
    rvec, _ = cv2.Rodrigues(T[:3, :3])
    uv_cv, _ = cv2.projectPoints(pts, rvec, T[:3, 3], cam.intrinsics.K, DIST)
    ours = cam.project(pts)
    # Same model: agreement to floating-point precision, not to a pixel.
    np.testing.assert_allclose(ours.pixels, uv_cv[:, 0], atol=1e-9)


@settings(max_examples=50, deadline=None)
@given(st.floats(0.0, 639.0), st.floats(0.0, 479.0), st.floats(0.5, 4.0))
def test_back_projection_round_trip(u: float, v: float, depth: float) -> None:
    cam = _camera()
    p = cam.back_project(np.array([u, v]), np.array(depth))
    proj = cam.project(p[None])
    # The fixed-point undistortion converges to well below a millipixel in the image.
    np.testing.assert_allclose(proj.pixels[0], [u, v], atol=1e-4)
    assert proj.depth_m[0] == pytest.approx(depth, abs=1e-9)


def test_look_at_gives_opencv_frame() -> None:
    cam = _camera(np.zeros(5))
    # A point above the target appears above the image centre (smaller v); one to the
    # camera's left (+y in the world when looking along +x) appears at smaller u.
    up = cam.project(np.array([[0.66, 0.06, 0.8]])).pixels[0]
    left = cam.project(np.array([[0.66, 0.26, 0.6]])).pixels[0]
    centre = cam.project(np.array([[0.66, 0.06, 0.6]])).pixels[0]
    np.testing.assert_allclose(centre, [319.5, 241.0], atol=1e-9)
    assert up[1] < centre[1] and left[0] < centre[0]


def test_points_behind_are_flagged_not_projected() -> None:
    cam = _camera()
    proj = cam.project(np.array([[-1.0, 0.06, 0.95], [0.66, 0.06, 0.6], [0.66, 5.0, 0.6]]))
    assert proj.in_front.tolist() == [False, True, True]
    assert proj.in_image.tolist() == [False, True, False]
    assert np.all(np.isnan(proj.pixels[0]))


def test_bad_intrinsics_are_rejected() -> None:
    with pytest.raises(CameraError, match="focal"):
        Intrinsics(-1.0, 525.0, 320, 240, 640, 480)
    with pytest.raises(CameraError, match="distortion"):
        Intrinsics(525.0, 525.0, 320, 240, 640, 480, np.zeros(4))
    with pytest.raises(CameraError, match="same point"):
        look_at([0, 0, 0], [0, 0, 0])
