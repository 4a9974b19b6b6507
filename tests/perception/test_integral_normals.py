import numpy as np
import pytest

from teletwin.camera import Intrinsics
from teletwin.errors import PerceptionError
from teletwin.perception.cloud import Cloud, depth_to_cloud
from teletwin.perception.integral_normals import (
    depth_change_distance_px,
    integral_image_normals,
)
from teletwin.perception.normals import estimate_normals

K = Intrinsics(300.0, 300.0, 79.5, 59.5, 160, 120)


def _rays() -> np.ndarray:
    u, v = np.meshgrid(np.arange(K.width), np.arange(K.height))
    d = np.stack([(u - K.cx) / K.fx, (v - K.cy) / K.fy, np.ones(u.shape)], axis=-1)
    return d


def _plane_depth(normal: np.ndarray, d_m: float) -> np.ndarray:
    """Depth of the plane n·p + d = 0 along each pixel's ray (z of the hit)."""
    t = -d_m / (_rays() @ normal)
    return np.where(t > 0, t, 0.0)


def _pixels(cloud: Cloud) -> tuple[np.ndarray, np.ndarray]:
    assert cloud.rows is not None and cloud.cols is not None
    return cloud.rows, cloud.cols


def _angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.degrees(np.arccos(np.clip(np.abs(np.einsum("ij,ij->i", a, b)), 0.0, 1.0)))


def test_a_tilted_plane_gets_its_normal_facing_the_sensor() -> None:
    n_true = np.array([0.3, -0.4, -1.0])
    n_true /= np.linalg.norm(n_true)
    cloud = depth_to_cloud(_plane_depth(n_true, 0.8), K)
    n, ok = integral_image_normals(cloud)
    # Defined everywhere but the 10 px border (PCL's BORDER_POLICY_IGNORE).
    rows, cols = _pixels(cloud)
    inner = (rows >= 10) & (rows < 110) & (cols >= 10) & (cols < 150)
    assert np.array_equal(ok, inner)
    # (differences of integral-image sums: 4e-5° here)
    assert np.max(_angle_deg(n[ok], np.tile(n_true, (int(ok.sum()), 1)))) < 1e-3
    assert np.all(n[ok] @ n_true > 0)  # n_true faces the origin (d > 0): so must n


def test_a_sphere_agrees_with_its_radii_and_with_knn_normals() -> None:
    center, r = np.array([0.0, 0.0, 1.0]), 0.3
    d = _rays()
    b = d @ center
    disc = b * b - np.einsum("hwk,hwk->hw", d, d) * (center @ center - r * r)
    t = (b - np.sqrt(np.maximum(disc, 0.0))) / np.einsum("hwk,hwk->hw", d, d)
    cloud = depth_to_cloud(np.where(disc > 0, t, 0.0), K)
    n, ok = integral_image_normals(cloud, smoothing_px=5.0)
    radial = (cloud.points - center) / r
    assert ok.sum() > 0.5 * len(cloud)
    # A 5 px window on a curved surface: PCA of a cap, within a degree of the radius.
    assert np.percentile(_angle_deg(n[ok], radial[ok]), 99) < 1.0
    knn, _ = estimate_normals(Cloud.from_points(cloud.points), k=25)
    assert np.median(_angle_deg(n[ok], knn[ok])) < 0.5


def test_windows_do_not_straddle_a_depth_edge() -> None:
    # Left half a wall at 1 m facing the sensor, right half one 0.5 m behind it.
    depth = np.where(np.arange(K.width)[None, :] < 80, 1.0, 1.5) * np.ones((K.height, 1))
    cloud = depth_to_cloud(depth, K)
    n, ok = integral_image_normals(cloud)
    # No window crosses the jump, so every normal is the wall's (0, 0, −1) exactly …
    assert np.max(_angle_deg(n[ok], np.tile([0.0, 0.0, -1.0], (int(ok.sum()), 1)))) < 1e-3
    # … and the two columns at the jump, with no room for a window, get none.
    _, cols = _pixels(cloud)
    assert not np.any(ok[(cols == 79) | (cols == 80)])
    dist = depth_change_distance_px(depth, 0.02)
    assert dist[60, 79] == 0 and dist[60, 80] == 0 and dist[60, 76] == pytest.approx(3.0)


def test_holes_shrink_the_window_and_an_unorganised_cloud_is_refused() -> None:
    depth = np.ones((K.height, K.width))
    depth[60, 80] = 0.0  # one missing pixel
    cloud = depth_to_cloud(depth, K)
    _, ok = integral_image_normals(cloud)
    rows, cols = _pixels(cloud)
    near = (np.abs(rows - 60) <= 1) & (np.abs(cols - 80) <= 1)
    assert not np.any(ok[near])  # within 2 px of the hole: no window larger than 2 px
    with pytest.raises(PerceptionError, match="organised"):
        integral_image_normals(Cloud.from_points(cloud.points))
    with pytest.raises(PerceptionError, match="smoothing_px"):
        integral_image_normals(cloud, smoothing_px=2.0)


def test_which_computes_only_those_normals_and_the_same_ones() -> None:
    n_true = np.array([0.0, 0.6, -0.8])
    rng = np.random.default_rng(1)
    depth = _plane_depth(n_true, 1.0) * (1 + 0.002 * rng.standard_normal((K.height, K.width)))
    cloud = depth_to_cloud(depth, K)
    full, ok_full = integral_image_normals(cloud)
    which = rng.random(len(cloud)) < 0.3
    part, ok_part = integral_image_normals(cloud, which=which)
    assert np.array_equal(ok_part, ok_full & which)
    # The same to rounding: each eigenvector's Newton start is the previous normal computed.
    assert np.max(np.abs(part[ok_part] - full[ok_part])) < 1e-12


def test_each_normal_is_the_pca_of_its_own_window() -> None:
    # A noisy sphere before a plane, with holes: every window side from 3 to 10 px occurs.
    rng = np.random.default_rng(2)
    depth = _plane_depth(np.array([0.0, 0.0, -1.0]), 1.2)
    rays = _rays()
    centre, radius = np.array([0.02, -0.01, 0.9]), 0.12
    b = rays @ centre
    disc = b**2 - np.einsum("ijk,ijk->ij", rays, rays) * (centre @ centre - radius**2)
    hit = disc > 0
    t = (b - np.sqrt(np.where(hit, disc, 0.0))) / np.einsum("ijk,ijk->ij", rays, rays)
    depth = np.where(hit, t, depth) * (1 + 0.001 * rng.standard_normal(depth.shape))
    depth[rng.random(depth.shape) < 0.02] = 0.0
    cloud = depth_to_cloud(depth, K)
    normals, ok = integral_image_normals(cloud, smoothing_px=10.0, max_depth_change_factor=0.02)
    rows, cols = _pixels(cloud)
    z = np.full((K.height, K.width), np.nan)
    z[rows, cols] = cloud.points[:, 2]
    dist = depth_change_distance_px(z, 0.02)
    index = np.full((K.height, K.width), -1)
    index[rows, cols] = np.arange(len(cloud))
    checked = 0
    for t_ in np.flatnonzero(ok)[::7]:
        side = int(np.floor(min(dist[rows[t_], cols[t_]], 10.0)))
        r0, c0 = rows[t_] - side // 2, cols[t_] - side // 2
        members = index[r0 : r0 + side, c0 : c0 + side].ravel()
        q = cloud.points[members[members >= 0]]
        q = q - q.mean(axis=0)
        want = np.linalg.eigh(q.T @ q)[1][:, 0]
        assert abs(want @ normals[t_]) > 1 - 1e-6, (t_, side)
        checked += 1
    assert checked > 1000


def _window_normals(cloud: Cloud, ring_rows: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The compiled loop alone, with a ring of ``ring_rows`` integral-image rows."""
    from teletwin.perception._compiled import depth_change_distance, depth_image, window_normals

    assert cloud.image_shape is not None
    h, w = cloud.image_shape
    rows, cols = _pixels(cloud)
    p = cloud.points
    z = depth_image(h, w, rows, cols, p[:, 2].astype(np.float32))
    dist = depth_change_distance(z, np.float32(0.02))
    n = len(p)
    out, cov, ok, status = (
        np.empty((n, 3)),
        np.empty((n, 6)),
        np.empty(n, bool),
        np.empty(n, np.int8),
    )
    ring = np.empty((ring_rows, w + 1, 10))
    done = window_normals(
        h, w, rows, cols, np.zeros(0, np.int64), dist, 10.0, 10, np.ones(n, bool), p,
        p.mean(axis=0), np.zeros(3), ring, out, cov, ok, status,
    )  # fmt: skip
    assert done == 0
    return out, ok, ring


def test_integral_images_are_numpys_two_cumsums_bit_for_bit_and_a_ring_changes_nothing() -> None:
    # The integral images keep numpy.cumsum's order of additions (down the rows, then along
    # them), so the window sums — differences of large totals — round as they did. A ring as
    # tall as the image holds them all at the end; the 14 rows the normals use give the same
    # bits.
    rng = np.random.default_rng(5)
    depth = _plane_depth(np.array([0.0, 0.6, -0.8]), 1.0) * (
        1 + 0.01 * rng.standard_normal((K.height, K.width))
    )
    depth[rng.random(depth.shape) < 0.01] = 0.0  # holes: windows of every side
    cloud = depth_to_cloud(depth, K)
    full_n, full_ok, ii = _window_normals(cloud, K.height + 1)
    ring_n, ring_ok, _ = _window_normals(cloud, 14)
    q = cloud.points - cloud.points.mean(axis=0)
    raw = np.zeros((K.height + 1, K.width + 1, 10))
    x, y, z = q.T
    rows, cols = _pixels(cloud)
    raw[rows + 1, cols + 1] = np.column_stack(
        [np.ones(len(q)), x, y, z, x * x, x * y, x * z, y * y, y * z, z * z]
    )
    assert np.array_equal(ii, np.cumsum(np.cumsum(raw, axis=0), axis=1))
    assert full_ok.sum() > 5_000
    assert np.array_equal(ring_ok, full_ok) and np.array_equal(ring_n, full_n)


def test_points_out_of_pixel_order_get_the_same_normals() -> None:
    rng = np.random.default_rng(6)
    depth = _plane_depth(np.array([0.0, 0.6, -0.8]), 1.0) * (
        1 + 0.002 * rng.standard_normal((K.height, K.width))
    )
    cloud = depth_to_cloud(depth, K)
    want, ok_want = integral_image_normals(cloud)
    perm = rng.permutation(len(cloud))
    rows, cols = _pixels(cloud)
    shuffled = Cloud(
        points=cloud.points[perm],
        sigma_z_m=cloud.sigma_z_m[perm],
        rows=rows[perm],
        cols=cols[perm],
        image_shape=cloud.image_shape,
    )
    got, ok = integral_image_normals(shuffled)
    assert ok_want.sum() > 10_000
    # Not bit for bit: the sums are taken about the mean, which rounds by the points' order.
    assert np.array_equal(ok, ok_want[perm])
    assert np.max(np.abs(got - want[perm])) < 1e-9  # measured 7e-12
