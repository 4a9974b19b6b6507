import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from teletwin.camera import Intrinsics
from teletwin.errors import PerceptionError
from teletwin.perception.cloud import Cloud, depth_to_cloud
from teletwin.perception.hue import hue_mask
from teletwin.perception.outliers import organised_window_px, radius_outlier_mask


def _mask_with_sparse_outliers(frame, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    m = hue_mask(frame.rgb, hue_deg=(340, 20), min_saturation=0.5)
    sparse = rng.random(m.shape) < 0.01  # isolated pixels all over the scene
    return m | sparse


@pytest.mark.parametrize(("radius_m", "k"), [(0.01, 8), (0.005, 3), (0.02, 30)])
def test_organised_and_kdtree_paths_agree(frame, radius_m: float, k: int) -> None:
    cloud = depth_to_cloud(
        frame.depth_m, frame.intrinsics, mask=_mask_with_sparse_outliers(frame, 0)
    )
    a = radius_outlier_mask(cloud, radius_m=radius_m, min_neighbours=k, method="organised")
    b = radius_outlier_mask(cloud, radius_m=radius_m, min_neighbours=k, method="kdtree")
    assert np.array_equal(a, b)
    assert 0 < a.sum() < len(a)  # some points kept, some removed: the case is not trivial


def test_removes_isolated_points_and_keeps_the_ball(frame) -> None:
    mask = _mask_with_sparse_outliers(frame, 1)
    cloud = depth_to_cloud(frame.depth_m, frame.intrinsics, mask=mask)
    keep = radius_outlier_mask(cloud, radius_m=0.01, min_neighbours=8)
    assert cloud.rows is not None and cloud.cols is not None
    on_ball = frame.ball_mask[cloud.rows, cloud.cols]
    # 1 % random pixels at ≥ 0.5 m are ~7 px apart, so 8 of them within 1 cm is rare; ball
    # points have ~50 neighbours within 1 cm.
    assert np.mean(keep[on_ball]) > 0.99
    assert np.mean(keep[~on_ball]) < 0.05


def test_exact_counts_on_a_small_cloud() -> None:
    pts = np.array([[0, 0, 1], [0.001, 0, 1], [0.002, 0, 1], [0.5, 0, 1.0]])
    c = Cloud.from_points(pts)
    # Within 1.5 mm: point 0 has 1 neighbour, point 1 has 2, point 2 has 1, point 3 none.
    assert list(radius_outlier_mask(c, radius_m=0.0015, min_neighbours=2)) == [0, 1, 0, 0]
    assert list(radius_outlier_mask(c, radius_m=0.0015, min_neighbours=1)) == [1, 1, 1, 0]


def test_window_bound_covers_nearer_depths(frame) -> None:
    cloud = depth_to_cloud(frame.depth_m, frame.intrinsics, mask=frame.ball_mask)
    hr, hc = organised_window_px(cloud, 0.01)
    # f r / z_min at z_min ≈ 0.77 m is ≈ 7.5 px; the bound adds the off-axis factor ≤ 1.15.
    assert 7 <= hr <= 10 and 7 <= hc <= 10


def test_unorganised_cloud_cannot_use_the_pixel_path() -> None:
    c = Cloud.from_points(np.ones((5, 3)))
    with pytest.raises(PerceptionError, match="organised"):
        radius_outlier_mask(c, radius_m=0.01, min_neighbours=1, method="organised")
    assert radius_outlier_mask(c, radius_m=0.01, min_neighbours=1).all()  # auto → KD-tree
    with pytest.raises(PerceptionError, match="radius_m > 0"):
        radius_outlier_mask(c, radius_m=0.0, min_neighbours=1)


@given(st.integers(0, 2**31 - 1), st.floats(0.002, 0.03), st.integers(1, 12))
@settings(max_examples=30, deadline=None)
def test_paths_agree_on_random_depth_images(seed: int, radius_m: float, k: int) -> None:
    # Rough random surfaces with holes and isolated specks: whatever the scene, the pixel
    # window bound must hold every 3-D neighbour, so both paths give the same mask.
    rng = np.random.default_rng(seed)
    depth = rng.uniform(0.5, 0.8, (30, 40)) + 0.05 * np.sin(np.arange(40) / 3.0)
    depth[rng.random(depth.shape) < 0.4] = 0.0
    K = Intrinsics(60.0, 60.0, 19.5, 14.5, 40, 30)
    cloud = depth_to_cloud(depth.astype(np.float32), K)
    a = radius_outlier_mask(cloud, radius_m=radius_m, min_neighbours=k, method="organised")
    b = radius_outlier_mask(cloud, radius_m=radius_m, min_neighbours=k, method="kdtree")
    assert np.array_equal(a, b)
