import numpy as np
import pytest

from teletwin.camera import Intrinsics
from teletwin.camera.kinect import sigma_z_total_m
from teletwin.errors import PerceptionError
from teletwin.perception.cloud import Cloud, depth_to_cloud

K = Intrinsics(500.0, 520.0, 31.5, 23.5, 64, 48)


def test_back_projection_reprojects_to_its_pixel() -> None:
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.5, 3.0, (48, 64)).astype(np.float32)
    cloud = depth_to_cloud(depth, K)
    assert len(cloud) == 48 * 64 and cloud.is_organised
    assert cloud.rows is not None and cloud.cols is not None
    uv = K.project_camera(cloud.points)
    assert np.allclose(uv[:, 0], cloud.cols, atol=1e-9)
    assert np.allclose(uv[:, 1], cloud.rows, atol=1e-9)
    assert np.allclose(cloud.points[:, 2], depth[cloud.rows, cloud.cols])
    assert np.allclose(cloud.sigma_z_m, sigma_z_total_m(cloud.points[:, 2]))


def test_invalid_depth_is_dropped_and_pixels_are_kept() -> None:
    depth = np.ones((48, 64), dtype=np.float32)
    depth[0, 0], depth[1, 1], depth[2, 2], depth[3, 3] = 0.0, np.nan, np.inf, -1.0
    cloud = depth_to_cloud(depth, K)
    assert len(cloud) == 48 * 64 - 4
    assert np.all(np.isfinite(cloud.points))
    mask = np.zeros((48, 64), dtype=bool)
    mask[1:4, 1:4] = True  # 9 pixels; (1, 1), (2, 2), (3, 3) are invalid
    sub = depth_to_cloud(depth, K, mask=mask)
    assert len(sub) == 6
    assert sub.rows is not None and set(zip(sub.rows, sub.cols, strict=True)) >= {(1, 2), (3, 1)}


def test_all_invalid_depth_gives_an_empty_cloud() -> None:
    cloud = depth_to_cloud(np.zeros((48, 64), dtype=np.float32), K)
    assert len(cloud) == 0 and cloud.points.shape == (0, 3)


def test_colour_follows_its_pixel() -> None:
    depth = np.ones((48, 64), dtype=np.float32)
    rgb = np.zeros((48, 64, 3), dtype=np.uint8)
    rgb[10, 20] = (1, 2, 3)
    cloud = depth_to_cloud(depth, K, rgb=rgb)
    assert cloud.rgb is not None and cloud.rows is not None and cloud.cols is not None
    i = np.flatnonzero((cloud.rows == 10) & (cloud.cols == 20))[0]
    assert tuple(cloud.rgb[i]) == (1, 2, 3)


def test_mismatched_sizes_raise_with_both_sizes() -> None:
    with pytest.raises(PerceptionError, match="32x48 px but the intrinsics are for 64x48"):
        depth_to_cloud(np.ones((48, 32), dtype=np.float32), K)
    with pytest.raises(PerceptionError, match="mask"):
        depth_to_cloud(np.ones((48, 64)), K, mask=np.ones((2, 2), dtype=bool))


def test_cloud_rejects_nan_points_and_is_read_only() -> None:
    with pytest.raises(PerceptionError, match="NaN or inf"):
        Cloud.from_points([[0.0, 0.0, 1.0], [np.nan, 0.0, 1.0]])
    c = Cloud.from_points(np.ones((3, 3)))
    with pytest.raises(ValueError, match="read-only"):
        c.points[0, 0] = 2.0
