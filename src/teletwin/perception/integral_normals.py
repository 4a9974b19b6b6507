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
not cancel away at sensor ranges; the distance transform is float32 with PCL's order of
additions (its floor is the window side). The loops are compiled (numba, on first use): one
loop walks the points row by row through the grid and takes each one's window side, test,
sums, eigenvector and its turn toward the sensor; the integral images (in numpy.cumsum's
order of additions) are made a row at a time as the windows reach them, into a ring of the
rows still in use, not written whole (25 MB for 640 × 480) and read back.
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


def depth_change_distance_px(z: FloatArray, max_depth_change_factor: float) -> FloatArray:
    """(H, W) chamfer distance, px, from each pixel to the nearest depth edge or hole (PCL's)."""
    z32 = np.ascontiguousarray(z, dtype=np.float32)
    from teletwin.perception._compiled import depth_change_distance  # compiled on first use

    return depth_change_distance(z32, np.float32(max_depth_change_factor)).astype(np.float64)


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
            still sum every point of the cloud, so each normal is the one computed for all
            (to rounding, ~1e-15: its eigenvalue's Newton start is the previous normal).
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
    rows, cols = cloud.rows, cloud.cols  # int32, as the kernels take them
    pts = np.ascontiguousarray(cloud.points, dtype=np.float64)
    from teletwin.perception._compiled import (  # compiled on first use
        column_means,
        depth_change_distance,
        depth_image,
        window_normals,
    )

    z = depth_image(h, w, rows, cols, pts[:, 2].astype(np.float32))
    dist = depth_change_distance(z, np.float32(max_depth_change_factor))
    which_b = (
        np.ones(n, dtype=np.bool_)
        if which is None
        else np.ascontiguousarray(np.asarray(which, dtype=bool).reshape(n))
    )
    key = rows.astype(np.int64) * w + cols  # the windows walk the grid row by row
    row_major = bool(np.all(key[1:] > key[:-1]))
    order = np.zeros(0, dtype=np.int64) if row_major else np.argsort(key, kind="stable")
    out = np.empty((n, 3))
    cov6 = np.empty((n, 6))  # written only where λ₀ is repeated (its pages stay unmapped)
    ok = np.empty(n, dtype=np.bool_)
    status = np.empty(n, dtype=np.int8)
    origin = np.asarray(origin_m, dtype=np.float64).reshape(3)
    ring = np.empty((int(smoothing_px) + 4, w + 1, 10))  # the integral images' rows in use
    done = window_normals(
        h, w, rows, cols, order, dist, float(smoothing_px), int(smoothing_px), which_b, pts,
        column_means(pts), origin, ring, out, cov6, ok, status,
    )  # fmt: skip
    assert done == 0, "the ring of integral-image rows is shorter than a window"
    flat = np.flatnonzero(status == 0)
    if len(flat):  # λ₀ repeated: eigh decides, as in smallest_eigenvectors
        c = cov6[flat]
        cov = np.stack([c[:, [0, 1, 2]], c[:, [1, 3, 4]], c[:, [2, 4, 5]]], axis=1)
        vec = smallest_eigenvectors(cov)
        flip = np.einsum("ij,ij->i", vec, origin - pts[flat]) < 0
        vec[flip] = -vec[flip]
        out[flat] = vec
    return out, ok
