"""Radius outlier removal: drop points with fewer than k neighbours within r (Zhu §3.3).

Two paths with the same result. The KD-tree path (scipy ``KDTree``, after a voxel pre-pass
that settles points in crowded cells without any search) works on any cloud. The
organised path searches the pixel grid instead: a neighbour Q of P (depth z') within r in 3-D
lands at most ``Δu ≤ f · r · sqrt(1 + x_n²) / z'`` px from P, where x_n = X/z is P's normalised
image coordinate (from ``u_P − u_Q = f (x_n Δz − ΔX)/z'`` and Cauchy–Schwarz). A window of that
half-width around every pixel therefore contains every 3-D neighbour, so the count is exact.
Offsets are visited nearest first and a point stops being searched once it has k neighbours,
so points on surfaces cost a ring or two and only isolated points pay for the whole window.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import numpy.typing as npt

from teletwin.errors import PerceptionError
from teletwin.perception.cloud import Cloud

__all__ = ["organised_window_px", "radius_outlier_mask"]

BoolArray = npt.NDArray[np.bool_]
_MAX_WINDOW_PX = 40  # beyond this the KD-tree is faster than the pixel search


def organised_window_px(cloud: Cloud, radius_m: float) -> tuple[int, int]:
    """Half-sizes (rows, cols) of a pixel window that holds every 3-D neighbour within r.

    Raises:
        PerceptionError: the cloud is not organised or has no undistorted intrinsics.
    """
    K = cloud.intrinsics
    if not cloud.is_organised or K is None or K.has_distortion or cloud.image_shape is None:
        raise PerceptionError(
            "the organised search needs a cloud from depth_to_cloud with undistorted intrinsics"
        )
    if len(cloud) == 0:
        return 0, 0
    h, w = cloud.image_shape
    z_min = float(np.min(cloud.points[:, 2]))
    if z_min <= 0:
        raise PerceptionError(f"organised cloud has a point at z = {z_min} m (must be > 0)")
    xn = max(abs(-K.cx), abs(w - 1 - K.cx)) / K.fx
    yn = max(abs(-K.cy), abs(h - 1 - K.cy)) / K.fy
    # Row offsets need the y-form of the bound, column offsets the x-form.
    half_rows = int(np.ceil(K.fy * radius_m * np.sqrt(1 + yn * yn) / z_min * (1 + 1e-9)))
    half_cols = int(np.ceil(K.fx * radius_m * np.sqrt(1 + xn * xn) / z_min * (1 + 1e-9)))
    return half_rows, half_cols


def _count_kdtree(points: npt.NDArray[np.float64], radius_m: float, k: int) -> BoolArray:
    from teletwin.perception.voxel_grid import radius_counts_at_least  # compiled on first use

    # A voxel grid of side r holds every neighbour of a point in the 27 cells around it: a
    # compiled count over those that stops at k (3.4 of 8.5 ms was SciPy's tree on the bench's
    # 70 %-outlier ball files). Clouds too spread out for a dense grid take the KD-tree.
    keep = radius_counts_at_least(points, radius_m, k)
    return _count_tree(points, radius_m, k) if keep is None else keep


def _count_tree(points: npt.NDArray[np.float64], radius_m: float, k: int) -> BoolArray:
    # Pre-pass: any two points in one cube of side r/√3 are within r of each other, so every
    # point of a cube holding ≥ k + 1 points has ≥ k neighbours. Only the rest are searched:
    # "k others within r" is "the (k+1)-th nearest (the point itself is the first) is within
    # r", a bounded k-NN query, much cheaper than counting every neighbour on a surface.
    side = radius_m / np.sqrt(3.0) * (1.0 - 1e-9)
    cell = np.floor((points - points.min(axis=0)) / side).astype(np.int64)
    span = cell.max(axis=0) + 1
    key = (cell[:, 0] * span[1] + cell[:, 1]) * span[2] + cell[:, 2]
    _, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    keep = counts[inverse.reshape(-1)] >= k + 1
    rest = np.flatnonzero(~keep)
    if len(rest):
        # Unbalanced, non-compact, 16-point leaves: a third of the build time of SciPy's
        # default tree on sensor clouds (1.5 of 8 ms on the bench's 7,000-point files).
        from scipy.spatial import KDTree

        tree = KDTree(points, leafsize=16, balanced_tree=False, compact_nodes=False)
        dist, _ = tree.query(points[rest], k=k + 1, distance_upper_bound=radius_m * (1 + 1e-12))
        keep[rest] = np.asarray(dist).reshape(len(rest), -1)[:, -1] <= radius_m  # k ≥ 1 here
    return keep


def _count_organised(cloud: Cloud, radius_m: float, k: int, half: tuple[int, int]) -> BoolArray:
    assert cloud.rows is not None and cloud.cols is not None
    hr, hc = half
    r0, c0 = int(cloud.rows.min()), int(cloud.cols.min())
    rows = cloud.rows.astype(np.int64) - r0 + hr
    cols = cloud.cols.astype(np.int64) - c0 + hc
    width = int(cols.max()) + hc + 1
    height = int(rows.max()) + hr + 1
    # A padded image of the points (NaN where there is none): one gather per neighbour.
    image = np.full((height * width, 3), np.nan)
    center = rows * width + cols
    image[center] = cloud.points
    dr, dc = np.mgrid[-hr : hr + 1, -hc : hc + 1]
    dr, dc = dr.ravel(), dc.ravel()
    order = np.argsort(dr * dr + dc * dc, kind="stable")[1:]  # skip (0, 0): the point itself
    offsets = (dr * width + dc)[order]
    counts = np.zeros(len(cloud), dtype=np.int64)
    active = np.arange(len(cloud))
    r2 = radius_m * radius_m
    start, batch = 0, 8  # ring 1 first; most points on a surface are settled within two rings
    while start < len(offsets) and len(active) > 0:
        off = offsets[start : start + batch]
        start += batch
        batch *= 2
        diff = image[center[active][:, None] + off] - cloud.points[active][:, None, :]
        d2 = np.einsum("abk,abk->ab", diff, diff)
        with np.errstate(invalid="ignore"):
            counts[active] += np.count_nonzero(d2 <= r2, axis=1)  # NaN (no point) is never ≤
        active = active[counts[active] < k]
    return counts >= k


def radius_outlier_mask(
    cloud: Cloud,
    *,
    radius_m: float,
    min_neighbours: int,
    method: Literal["auto", "organised", "kdtree"] = "auto",
) -> BoolArray:
    """Which points have at least ``min_neighbours`` other points within ``radius_m``.

    Args:
        cloud: the cloud (organised for the pixel-window path).
        radius_m: neighbourhood radius r, metres (distance ≤ r counts).
        min_neighbours: k; a point with fewer neighbours is an outlier.
        method: ``"organised"`` (pixel window), ``"kdtree"``, or ``"auto"`` (organised when the
            cloud allows it and the window is small, else KD-tree).

    Returns:
        (N,) bool, True for the points kept. Both methods give the same mask.

    Raises:
        PerceptionError: r ≤ 0, k < 0, or ``"organised"`` on a cloud that is not.
    """
    if not radius_m > 0 or min_neighbours < 0:
        raise PerceptionError(
            f"radius outlier removal needs radius_m > 0 and min_neighbours ≥ 0, "
            f"got {radius_m}, {min_neighbours}"
        )
    if len(cloud) == 0 or min_neighbours == 0:
        return np.ones(len(cloud), dtype=bool)
    if method == "kdtree":
        return _count_kdtree(cloud.points, radius_m, min_neighbours)
    try:
        half = organised_window_px(cloud, radius_m)
    except PerceptionError:
        if method == "organised":
            raise
        return _count_kdtree(cloud.points, radius_m, min_neighbours)
    if method == "auto" and max(half) > _MAX_WINDOW_PX:
        return _count_kdtree(cloud.points, radius_m, min_neighbours)
    return _count_organised(cloud, radius_m, min_neighbours, half)
