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

__all__ = ["estimate_normals", "smallest_eigenvectors"]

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


def smallest_eigenvectors(cov: FloatArray) -> FloatArray:
    """(N, 3) unit eigenvectors of the smallest eigenvalue of (N, 3, 3) symmetric matrices.

    Closed form, as PCL's ``eigen33``: the eigenvalues are the roots of the characteristic
    cubic (trigonometric solution, Smith 1961) of the matrix scaled to unit size, and the
    eigenvector of the smallest, λ₀, is the largest of the cross products of the rows of
    A − λ₀I (each row is orthogonal to it). Where that is ill-conditioned (λ₀ repeated: a
    point, a line) ``numpy.linalg.eigh`` decides.
    """
    scale = np.max(np.abs(cov.reshape(len(cov), 9)), axis=1)
    scale = np.where(scale > 0, scale, 1.0)
    a = cov / scale[:, None, None]
    a00, a01, a02 = a[:, 0, 0], a[:, 0, 1], a[:, 0, 2]
    a11, a12, a22 = a[:, 1, 1], a[:, 1, 2], a[:, 2, 2]
    m = (a00 + a11 + a22) / 3.0
    b00, b11, b22 = a00 - m, a11 - m, a22 - m
    q = (b00 * b11 + b00 * b22 + b11 * b22 - a01 * a01 - a02 * a02 - a12 * a12) / 3.0
    det = b00 * (b11 * b22 - a12 * a12) - a01 * (a01 * b22 - a12 * a02)
    det += a02 * (a01 * a12 - b11 * a02)
    p = np.sqrt(np.maximum(-q, 0.0))  # −q ≥ 0 for a symmetric matrix
    cos3 = np.clip(det / np.maximum(2.0 * p**3, 1e-300), -1.0, 1.0)
    lam0 = m + 2.0 * p * np.cos((np.arccos(cos3) + 2.0 * np.pi) / 3.0)  # the smallest root
    d0, d1, d2 = a00 - lam0, a11 - lam0, a22 - lam0
    # Rows r0 = (d0, a01, a02), r1 = (a01, d1, a12), r2 = (a02, a12, d2); their cross products.
    cands = np.empty((3, 3, len(a)))
    cands[0] = (a01 * a12 - a02 * d1, a02 * a01 - d0 * a12, d0 * d1 - a01 * a01)  # r0 × r1
    cands[1] = (a01 * d2 - a02 * a12, a02 * a02 - d0 * d2, d0 * a12 - a01 * a02)  # r0 × r2
    cands[2] = (d1 * d2 - a12 * a12, a12 * a02 - a01 * d2, a01 * a12 - d1 * a02)  # r1 × r2
    norms = np.einsum("cki,cki->ci", cands, cands)
    first = (norms[0] >= norms[1]) & (norms[0] >= norms[2])
    second = ~first & (norms[1] >= norms[2])
    vec = np.where(first, cands[0], np.where(second, cands[1], cands[2])).T
    length = np.sqrt(np.where(first, norms[0], np.where(second, norms[1], norms[2])))
    # Rows of a unit-size matrix minus λ₀: a cross product below 1e-6 means λ₀ is repeated.
    bad = ~(length > 1e-6)
    vec[~bad] /= length[~bad, None]
    if np.any(bad):
        vec[bad] = np.linalg.eigh(cov[bad])[1][:, :, 0]
    return vec


def _unorganised(cloud: Cloud, k: int) -> tuple[FloatArray, np.ndarray]:
    from teletwin.perception.voxel_grid import knn_pca_normals  # compiled on first use

    p = cloud.points
    kk = min(k, len(p))
    if kk < 3:
        return np.zeros_like(p), np.zeros(len(p), dtype=bool)
    # The exact k nearest from a voxel-grid search (the same neighbours as a KD-tree's, and
    # as PCL's NormalEstimation): 0.2 s against SciPy's KD-tree 1.2 s on the 139,897 points
    # of PCL's table_scene_mug_stereo_textured.pcd at k = 50.
    return knn_pca_normals(p, kk)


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
