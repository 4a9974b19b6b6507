"""Plane: 3-point minimal solver, MSAC model and total-least-squares refinement.

A plane ``n·p + d = 0`` through p₀, p₁, p₂ has ``n = (p₁ − p₀) × (p₂ − p₀) / |…|`` and
``d = −n·p₀``; a sample is degenerate when ``|(p₁ − p₀) × (p₂ − p₀)| < 1e-3 |p₁ − p₀||p₂ − p₀|``
(nearly collinear). The refinement is total least squares: n is the eigenvector of the inliers'
scatter with the smallest eigenvalue. With residual variance s², N points and in-plane
eigenvalues λᵢ (variances along the in-plane axes eᵢ), ``Cov(n) = Σᵢ s²/(N λᵢ) eᵢ eᵢᵀ`` and
``Var(d) = s²/N + Σᵢ (c·eᵢ)² s²/(N λᵢ)`` for the centroid c.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from teletwin.errors import FitError

__all__ = ["PlaneModel", "PlaneRefinement", "plane_from_three", "refine_plane"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
_MIN_SINE = 1e-3


def plane_from_three(p: FloatArray) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
    """Planes through batches of 3 points: (M, 3, 3) → (M, 4) rows (nx, ny, nz, d), validity."""
    a = p[:, 1] - p[:, 0]
    b = p[:, 2] - p[:, 0]
    n = np.cross(a, b)
    norm = np.linalg.norm(n, axis=1)
    ok = norm > _MIN_SINE * np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1)
    n = n / np.where(ok, norm, 1.0)[:, None]
    d = -np.einsum("ij,ij->i", n, p[:, 0])
    return np.column_stack([n, d]), ok


@dataclass(frozen=True)
class PlaneModel:
    """:class:`~teletwin.perception.ransac.SacModel` for a plane over (N, 3) points."""

    points: FloatArray
    name: str = "plane"
    sample_size: int = 3

    def minimal(self, samples: IntArray) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
        return plane_from_three(self.points[samples])

    def residuals(self, params: FloatArray, idx: IntArray | None) -> FloatArray:
        p = self.points if idx is None else self.points[idx]
        return params[:, :3] @ p.T + params[:, 3:4]

    def refit(self, params: FloatArray, idx: IntArray) -> FloatArray | None:
        try:
            return refine_plane(self.points[idx]).params
        except FitError:
            return None


@dataclass(frozen=True)
class PlaneRefinement:
    """TLS plane: params (nx, ny, nz, d), σ of n (3,) and of d, signed residuals (N,)."""

    params: FloatArray
    normal_sigma: FloatArray
    d_sigma_m: float
    residuals_m: FloatArray


def refine_plane(
    points: FloatArray, *, origin_m: npt.ArrayLike = (0.0, 0.0, 0.0)
) -> PlaneRefinement:
    """Total-least-squares plane through (N, 3) points; the normal faces ``origin_m``.

    Raises:
        FitError: fewer than 3 points, or the points are collinear.
    """
    n_pts = len(points)
    if n_pts < 3:
        raise FitError(f"no plane found: {n_pts} points, need ≥ 3")
    c = points.mean(axis=0)
    q = points - c
    lam, vec = np.linalg.eigh(q.T @ q / n_pts)
    if not lam[1] > 1e-12 * max(lam[2], 1e-300):
        raise FitError(f"no plane found: the {n_pts} points are collinear")
    normal = vec[:, 0]
    if normal @ (np.asarray(origin_m, dtype=np.float64) - c) < 0:
        normal = -normal
    d = -float(normal @ c)
    res = points @ normal + d
    s2 = float(res @ res) / max(n_pts - 3, 1)
    cov_n = sum(s2 / (n_pts * lam[i]) * np.outer(vec[:, i], vec[:, i]) for i in (1, 2))
    var_d = s2 / n_pts + sum((c @ vec[:, i]) ** 2 * s2 / (n_pts * lam[i]) for i in (1, 2))
    return PlaneRefinement(
        params=np.array([*normal, d]),
        normal_sigma=np.sqrt(np.maximum(np.diag(cov_n), 0.0)),
        d_sigma_m=float(np.sqrt(var_d)),
        residuals_m=res,
    )
