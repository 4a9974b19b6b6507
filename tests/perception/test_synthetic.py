import numpy as np
import pytest

from teletwin.perception.synthetic import kinect_v1_intrinsics, render_ball_scene


def test_ball_pixels_cover_its_projected_disc(clean_frame) -> None:
    f = clean_frame
    z = f.ball_center_sensor[2]
    # Projected radius f r / z (≈ 29 px at 0.7 m); the silhouette of a sphere seen off-axis is
    # an ellipse slightly larger than that disc: area within +15 %.
    disc = np.pi * (580.0 * 0.035 / z) ** 2
    assert disc * 0.95 < np.count_nonzero(f.ball_mask) < disc * 1.15


def test_depth_is_the_exact_surface(clean_frame) -> None:
    f = clean_frame
    rows, cols = np.nonzero(f.ball_mask)
    K = f.intrinsics
    z = f.depth_true_m[rows, cols].astype(np.float64)
    p = np.column_stack([(cols - K.cx) / K.fx * z, (rows - K.cy) / K.fy * z, z])
    # Every ball pixel's 3-D point lies on the sphere (float32 depth: ~0.1 µm).
    assert np.allclose(np.linalg.norm(p - f.ball_center_sensor, axis=1), 0.035, atol=2e-6)


def test_ball_distance_and_pose_are_as_asked() -> None:
    f = render_ball_scene(np.random.default_rng(3), distance_m=0.65, n_clutter=0)
    assert np.linalg.norm(f.ball_center_sensor) == pytest.approx(0.65)
    assert np.allclose(f.T_world_sensor.apply(f.ball_center_sensor), f.ball_center_world)
    assert f.rgb.shape == (480, 640, 3) and f.depth_m.dtype == np.float32
    assert kinect_v1_intrinsics().fx == 580.0
