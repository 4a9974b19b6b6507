"""Normals of an organised cloud from integral images over its pixel grid (Holzer et al. 2012).

The estimator of PCL's ``IntegralImageNormalEstimation`` with ``COVARIANCE_MATRIX``: the
normal at a pixel is the eigenvector of the smallest eigenvalue of the covariance of the
points in a square pixel window around it — PCA, as the k-NN normal, but over a window whose
sums come from ten integral images (count, x, y, z and their six products) in four look-ups
per pixel, whatever the window's size. Windows do not straddle depth edges: a pixel whose
depth differs from its right or lower neighbour by more than ``2 f (|z| + 1)`` (f the max
depth change factor) marks both as edges, a chamfer distance transform (steps 1 and 1.4 px)
gives every pixel its distance to the nearest edge, and the window's side is
``⌊min(distance, smoothing)⌋`` px, starting ``side // 2`` px before the pixel; pixels where
that minimum is ≤ 2 px, and those within ``⌊smoothing⌋`` px of the image border, get none. All
of this follows PCL 1.13 (``features/impl/integral_image_normal.hpp``) except two of its
out-of-row reads at the ends of a row in the distance transform (here the row ends).

Sums are taken in float64 about the cloud's mean, so the covariance ``Σppᵀ/n − p̄p̄ᵀ`` does
not cancel away at sensor ranges.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from teletwin.errors import PerceptionError
from teletwin.perception.cloud import Cloud
from teletwin.perception.normals import smallest_eigenvectors

__all__ = ["depth_change_distance_px", "integral_image_normals"]

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
_DIAGONAL = 1.4  # PCL's chamfer step along a diagonal


def _edges(z: FloatArray, factor: float) -> BoolArray:
    """(H, W) True where PCL's depth-change map is 0 (a depth edge or a missing pixel)."""
    h, w = z.shape
    edge = np.zeros((h, w), dtype=bool)
    a = z[: h - 1, : w - 1]
    limit = factor * (np.abs(a) + 1.0) * 2.0
    with np.errstate(invalid="ignore"):
        for b, (dr, dc) in ((z[: h - 1, 1:w], (0, 1)), (z[1:h, : w - 1], (1, 0))):
            jump = ~(np.abs(a - b) <= limit)  # NaN (a missing pixel) is a jump too
            edge[: h - 1, : w - 1] |= jump
            edge[dr : h - 1 + dr, dc : w - 1 + dc] |= jump
    return edge


def _sweep(row: FloatArray, prev: FloatArray) -> FloatArray:
    """One row of the chamfer pass from the left: the neighbours above, then along the row."""
    cand = row.copy()
    up_left = np.full_like(row, np.inf)
    up_left[1:] = prev[:-1] + _DIAGONAL
    up_right = np.full_like(row, np.inf)
    up_right[:-1] = prev[1:] + _DIAGONAL
    cand[1:] = np.minimum.reduce([row[1:], up_left[1:], prev[1:] + 1.0, up_right[1:]])
    # cur[c] = min(cand[c], cur[c − 1] + 1) from the left is c + min_{j ≤ c}(cand[j] − j).
    ramp = np.arange(len(row), dtype=np.float64)
    return ramp + np.minimum.accumulate(cand - ramp)


def depth_change_distance_px(z: FloatArray, max_depth_change_factor: float) -> FloatArray:
    """(H, W) chamfer distance, px, from each pixel to the nearest depth edge or hole (PCL's)."""
    h, w = z.shape
    dist = np.where(_edges(z, max_depth_change_factor), 0.0, float(w + h))
    for r in range(1, h):
        dist[r] = _sweep(dist[r], dist[r - 1])
    for r in range(h - 2, -1, -1):  # the same from the right, rows bottom-up
        dist[r] = _sweep(dist[r, ::-1], dist[r + 1, ::-1])[::-1]
    return dist


def integral_image_normals(
    cloud: Cloud,
    *,
    smoothing_px: float = 10.0,
    max_depth_change_factor: float = 0.02,
    origin_m: npt.ArrayLike = (0.0, 0.0, 0.0),
    which: npt.ArrayLike | None = None,
) -> tuple[FloatArray, BoolArray]:
    """Unit normals (N, 3) facing the sensor, and (N,) whether each could be estimated.

    Args:
        cloud: an organised cloud (its ``rows``, ``cols`` and ``image_shape``).
        which: optional (N,) bool, the points that need a normal (PCL's indices); the windows
            still sum every point of the cloud, so each normal is the one computed for all.
        smoothing_px: the largest window side, px (PCL's normal smoothing size).
        max_depth_change_factor: f of the depth-edge test ``|Δz| > 2 f (|z| + 1)``.
        origin_m: sensor origin; normals are flipped to face it.

    Raises:
        PerceptionError: the cloud is not organised, or smoothing_px < 3 or f ≤ 0.
    """
    if not cloud.is_organised:
        raise PerceptionError("integral-image normals need an organised cloud (its pixel grid)")
    if not (smoothing_px >= 3.0 and max_depth_change_factor > 0):
        raise PerceptionError(
            f"integral-image normals need smoothing_px ≥ 3 and max_depth_change_factor > 0, "
            f"got {smoothing_px}, {max_depth_change_factor}"
        )
    assert cloud.rows is not None and cloud.cols is not None and cloud.image_shape is not None
    n = len(cloud)
    if n == 0:
        return np.zeros((0, 3)), np.zeros(0, dtype=bool)
    h, w = cloud.image_shape
    rows, cols = cloud.rows.astype(np.int64), cloud.cols.astype(np.int64)
    p = cloud.points - cloud.points.mean(axis=0)
    z = np.full((h, w), np.nan)
    z[rows, cols] = cloud.points[:, 2]
    # Ten channels: count, x, y, z, xx, xy, xz, yy, yz, zz; zero where there is no point.
    integral = np.zeros((h + 1, w + 1, 10))
    x, y, zc = p[:, 0], p[:, 1], p[:, 2]
    at_pixel = integral.reshape(-1, 10)
    flat_px = (rows + 1) * (w + 1) + cols + 1
    for k, v in enumerate((1.0, x, y, zc, x * x, x * y, x * zc, y * y, y * zc, zc * zc)):
        at_pixel[flat_px, k] = v
    np.cumsum(integral, axis=0, out=integral)
    np.cumsum(integral, axis=1, out=integral)
    border = int(smoothing_px)
    smooth = np.minimum(depth_change_distance_px(z, max_depth_change_factor)[rows, cols],
                        smoothing_px)  # fmt: skip
    side = np.floor(smooth).astype(np.int64)
    ok = (
        (smooth > 2.0)
        & (rows >= border)
        & (rows < h - border)
        & (cols >= border)
        & (cols < w - border)
    )
    if which is not None:
        ok &= np.asarray(which, dtype=bool).reshape(n)
    sel = np.flatnonzero(ok)
    half, side = side[sel] // 2, side[sel]
    r0, c0 = rows[sel] - half, cols[sel] - half  # inside the image: side ≤ border
    r1, c1 = r0 + side, c0 + side
    wi = w + 1

    def at(r: np.ndarray, c: np.ndarray) -> FloatArray:
        return np.take(at_pixel, r * wi + c, axis=0)

    s = at(r1, c1) - at(r0, c1) - at(r1, c0) + at(r0, c0)
    count = np.maximum(s[:, 0], 1.0)
    mean = s[:, 1:4] / count[:, None]
    so = s[:, 4:] / count[:, None]
    cov = np.empty((len(sel), 3, 3))
    for k, (i, j) in enumerate(((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))):
        cov[:, i, j] = cov[:, j, i] = so[:, k] - mean[:, i] * mean[:, j]
    out = np.zeros((n, 3))
    if len(sel):
        out[sel] = smallest_eigenvectors(cov)
    to_origin = np.asarray(origin_m, dtype=np.float64) - cloud.points
    flip = np.einsum("ij,ij->i", out, to_origin) < 0
    out[flip] = -out[flip]
    return out, ok
