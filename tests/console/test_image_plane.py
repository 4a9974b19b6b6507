"""Clicks on the camera image plane map back to the pixel they were aimed at."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from teletwin.camera import Camera, Intrinsics, look_at
from teletwin.console.image_plane import ImagePlane, ViewerCamera, viewer_camera_for
from teletwin.errors import ConsoleError

CAM = Camera(
    "left",
    Intrinsics(525.0, 520.0, 310.0, 245.0, 640, 480),
    look_at(np.array([-0.3, 0.06, 0.95]), np.array([0.66, 0.06, 0.6])),
)
PLANE = ImagePlane(CAM, distance_m=0.12)

pixels = st.tuples(st.floats(-0.5, 639.5), st.floats(-0.5, 479.5))


@settings(max_examples=60, deadline=None)
@given(uv=pixels, viewer=st.tuples(st.floats(-2, 2), st.floats(-2, 2), st.floats(-2, 0.1)))
def test_ray_through_a_plane_point_gives_its_pixel(uv, viewer):
    # A click ray from a viewer anywhere on the camera's side of the plane (camera-frame
    # z < 0.12 m) through the point drawn for pixel uv.
    target = PLANE.pixel_to_world(uv)
    origin = CAM.T_world_camera.apply(np.asarray(viewer))
    got = PLANE.ray_to_pixel(origin, target - origin)
    assert got is not None
    assert got == pytest.approx(uv, abs=1e-6)


def test_plane_points_project_to_their_pixels_through_the_camera():
    # The plane is the camera's own image plane: the camera model projects the plane point
    # of pixel uv back onto uv, so the image lines up with the twin behind it.
    uv = np.array([[0.0, 0.0], [639.0, 479.0], [100.5, 300.25]])
    assert CAM.project_pixels(PLANE.pixel_to_world(uv)) == pytest.approx(uv, abs=1e-9)


def test_plane_covers_the_image_exactly():
    k = CAM.intrinsics
    w, h = PLANE.size_m
    corners = PLANE.pixel_to_world([[-0.5, -0.5], [k.width - 0.5, k.height - 0.5]])
    local = CAM.T_world_camera.inverse().apply(corners)
    assert local[1, 0] - local[0, 0] == pytest.approx(w)
    assert local[1, 1] - local[0, 1] == pytest.approx(h)
    centre = CAM.T_world_camera.inverse().apply(PLANE.position_world)
    assert 0.5 * (local[0, :2] + local[1, :2]) == pytest.approx(centre[:2])


def test_a_ray_pointing_away_misses():
    origin = CAM.position_world
    assert PLANE.ray_to_pixel(origin, -CAM.optical_axis_world) is None


def test_in_image_bounds():
    assert PLANE.in_image((-0.5, 479.5))
    assert not PLANE.in_image((-0.6, 10.0))
    assert not PLANE.in_image((10.0, 480.0))


def test_looking_through_the_camera_puts_pixels_where_the_image_shows_them():
    pos, target, up, fov = viewer_camera_for(CAM)
    assert fov == pytest.approx(2 * math.atan(240.0 / 520.0))
    assert up == pytest.approx(-CAM.T_world_camera.rotation().as_matrix()[:, 1])
    assert target - pos == pytest.approx(CAM.optical_axis_world)
    aspect = 16 / 9
    viewer = ViewerCamera(pos, CAM.T_world_camera.rotation().wxyz, fov, aspect)
    uv = np.array([[10.0, 20.0], [600.0, 400.0]])
    xy = viewer.project_normalised(PLANE.pixel_to_world(uv))
    # vertical: the image fills the canvas height; horizontal: scaled by the same factor
    k = CAM.intrinsics
    assert xy[:, 1] == pytest.approx(0.5 + (uv[:, 1] - k.cy) / k.height)
    assert xy[:, 0] == pytest.approx(0.5 + (uv[:, 0] - k.cx) * (k.fy / k.fx) / (k.height * aspect))


def test_bad_distance_is_refused():
    with pytest.raises(ConsoleError, match="distance"):
        ImagePlane(CAM, distance_m=0.0)
