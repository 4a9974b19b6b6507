"""Surface normals of a cloud, oriented toward the sensor.

Organised clouds: the normal at pixel (r, c) is the cross product of central differences in
the pixel grid, ``(P[r, c+s] − P[r, c−s]) × (P[r+s, c] − P[r−s, c])`` with a step of s px (a
larger step averages more depth noise), defined where all four neighbours exist and lie within
``max_gap_m`` of the point (so normals do not straddle depth edges). Unorganised clouds: the
eigenvector of the smallest eigenvalue of the k nearest neighbours' scatter (PCA). Either
way the normal is flipped to face the sensor origin.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from teletwin.errors import PerceptionError
from teletwin.perception.cloud import Cloud

__all__ = ["estimate_normals"]

FloatArray = npt.NDArray[np.float64]


def _organised(cloud: Cloud, step: int, max_gap_m: float) -> tuple[FloatArray, np.ndarray]:
    assert cloud.rows is not None and cloud.cols is not None and cloud.image_shape is not None
    h, w = cloud.image_shape
    pad = step
    image = np.full((h + 2 * pad, w + 2 * pad, 3), np.nan)
    r, c = cloud.rows + pad, cloud.cols + pad
    image[r, c] = cloud.points
    p = cloud.points
    right, left = image[r, c + step], image[r, c - step]
    down, up = image[r + step, c], image[r - step, c]
    n = np.cross(right - left, down - up)
    with np.errstate(invalid="ignore"):
        near = np.ones(len(p), dtype=bool)
        for q in (right, left, down, up):
            near &= np.linalg.norm(q - p, axis=1) <= max_gap_m
        norm = np.linalg.norm(n, axis=1)
        ok = near & np.isfinite(norm) & (norm > 0)
    out = np.zeros_like(p)
    out[ok] = n[ok] / norm[ok, None]
    return out, ok


def _unorganised(cloud: Cloud, k: int) -> tuple[FloatArray, np.ndarray]:
    from scipy.spatial import KDTree  # 0.2 s to import: only clouds without a grid need it

    p = cloud.points
    kk = min(k, len(p))
    # An unbalanced, non-compact tree builds and queries faster on sensor clouds (SciPy docs).
    tree = KDTree(p, balanced_tree=False, compact_nodes=False)
    _, idx = tree.query(p, k=kk)
    nb = p[np.asarray(idx).reshape(len(p), kk)]
    q = nb - nb.mean(axis=1, keepdims=True)
    _, vec = np.linalg.eigh(np.matmul(q.transpose(0, 2, 1), q))  # batched 3×3 scatter
    return vec[:, :, 0], np.full(len(p), kk >= 3)


def estimate_normals(
    cloud: Cloud,
    *,
    step_px: int = 2,
    max_gap_m: float = 0.02,
    k: int = 16,
    origin_m: npt.ArrayLike = (0.0, 0.0, 0.0),
) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
    """Unit normals (N, 3) facing the sensor, and (N,) whether each could be estimated.

    Args:
        cloud: organised (pixel-grid differences) or unorganised (k-NN PCA) cloud.
        step_px: pixel step of the central differences.
        max_gap_m: a neighbour farther than this from the point makes the normal undefined.
        k: neighbours for the PCA normal of unorganised clouds.
        origin_m: sensor origin; normals are flipped to face it.

    Raises:
        PerceptionError: step_px < 1 or k < 3.
    """
    if step_px < 1 or k < 3:
        raise PerceptionError(f"normals need step_px ≥ 1 and k ≥ 3, got {step_px}, {k}")
    if len(cloud) == 0:
        return np.zeros((0, 3)), np.zeros(0, dtype=bool)
    if cloud.is_organised:
        n, ok = _organised(cloud, step_px, max_gap_m)
    else:
        n, ok = _unorganised(cloud, k)
    to_origin = np.asarray(origin_m, dtype=np.float64) - cloud.points
    flip = np.einsum("ij,ij->i", n, to_origin) < 0
    n[flip] = -n[flip]
    return n, ok
