"""Sphere: 4-point minimal solver, MSAC model, and the final ray-aligned refinement.

Minimal solver. For samples p₀…p₃ and qᵢ = pᵢ − p₀ the center c = p₀ + x solves
``2 qᵢ·x = |qᵢ|²`` (i = 1, 2, 3), in closed form (Cramer, with triple products)::

    x = (|q₁|² (q₂ × q₃) + |q₂|² (q₃ × q₁) + |q₃|² (q₁ × q₂)) / (2 q₁·(q₂ × q₃))

Working relative to p₀ keeps it well conditioned far from the origin; a sample is rejected
when the normalised volume ``|q₁·(q₂ × q₃)| / (|q₁||q₂||q₃|)`` is below 1e-3 (nearly coplanar)
or the radius |x| is outside the limits.

Final refinement (``noise="kinect-v1"``). Kinect depth noise lies along each pixel ray, so the
residual is measured along the ray: with the ray's unit direction u from the sensor origin,
the measured range t, b = u·c and D = r² − |c|² + b², the model predicts the range
``t̂ = b − √D`` (the first intersection) and the residual is ``(t − t̂)/σ_t`` with
``σ_t = σ_z(z) · t/z``. Near the silhouette (√D < κ r, incidence cosine below κ) the
intersection is ill-conditioned and the first-order form ``(|p − c| − r)/(κ σ_t)`` takes over.
Gauss–Newton, one iteration with Huber weights (k = 3σ) then Tukey biweights (c = 4.685σ), so
that points near the threshold that are not on the ball (a table touching it) weigh nothing;
σ of each parameter from ``(JᵀWJ)⁻¹`` scaled by the reduced χ². A point-to-surface fit on the
same points (``noise="none"``) treats all points as equally precise across the surface, which
they are not, and comes out biased small under noise along the rays.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import numpy.typing as npt

from teletwin.errors import FitError

__all__ = [
    "SphereModel",
    "SphereRefinement",
    "fit_sphere_algebraic",
    "refine_sphere",
    "sphere_from_four",
]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
NoiseModel = Literal["kinect-v1", "none"]

_MIN_VOLUME = 1e-3
_KAPPA = 0.3
_HUBER = 3.0
_TUKEY = 4.685  # 95 % efficiency at the Gaussian
_HUBER_ITERATIONS = 1


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """Row-wise cross product of (M, 3) arrays (np.cross's axis handling costs more here)."""
    out = np.empty_like(a)
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def sphere_from_four(
    p: FloatArray, *, radius_min_m: float = 0.0, radius_max_m: float = np.inf
) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
    """Spheres through batches of 4 points.

    Args:
        p: (M, 4, 3) points, metres.
        radius_min_m, radius_max_m: radius limits, metres.

    Returns:
        (M, 4) rows (cx, cy, cz, r) and (M,) validity (well-conditioned and within limits).
    """
    q = p[:, 1:, :] - p[:, :1, :]
    q1, q2, q3 = q[:, 0], q[:, 1], q[:, 2]
    c23, c31, c12 = _cross(q2, q3), _cross(q3, q1), _cross(q1, q2)
    det = np.einsum("ij,ij->i", q1, c23)
    nq = np.einsum("mij,mij->mi", q, q)
    scale = np.sqrt(nq[:, 0] * nq[:, 1] * nq[:, 2])
    ok = np.abs(det) > _MIN_VOLUME * scale
    safe = np.where(ok, 2.0 * det, 1.0)
    x = (nq[:, 0:1] * c23 + nq[:, 1:2] * c31 + nq[:, 2:3] * c12) / safe[:, None]
    r = np.linalg.norm(x, axis=1)
    ok &= (r >= radius_min_m) & (r <= radius_max_m) & np.isfinite(r)
    return np.concatenate([p[:, 0] + x, r[:, None]], axis=1), ok


def fit_sphere_algebraic(points: FloatArray) -> FloatArray | None:
    """Least-squares sphere ``|p|² = 2 c·p + k``, r² = k + |c|² (Kåsa). None if degenerate."""
    if len(points) < 4:
        return None
    mu = points.mean(axis=0)
    q = points - mu
    scale = float(np.sqrt(np.mean(np.sum(q * q, axis=1))))
    if not scale > 0:
        return None
    q = q / scale
    A = np.empty((len(q), 4))
    A[:, :3] = 2.0 * q
    A[:, 3] = 1.0
    try:
        sol = np.linalg.solve(A.T @ A, A.T @ np.einsum("ij,ij->i", q, q))
    except np.linalg.LinAlgError:
        return None
    r2 = sol[3] + sol[:3] @ sol[:3]
    if not (np.all(np.isfinite(sol)) and r2 > 0):
        return None
    return np.array([*(mu + scale * sol[:3]), scale * np.sqrt(r2)])


def _geometric_step(points: FloatArray, params: FloatArray, iterations: int) -> FloatArray:
    """Unweighted Gauss–Newton on point-to-surface distances |p − c| − r (normal equations)."""
    for _ in range(iterations):
        d = points - params[:3]
        n = np.sqrt(np.einsum("ij,ij->i", d, d))
        if np.any(n <= 0):
            break
        J = np.empty((len(n), 4))
        J[:, :3] = -d / n[:, None]
        J[:, 3] = -1.0
        try:
            step = np.linalg.solve(J.T @ J, -(J.T @ (n - params[3])))
        except np.linalg.LinAlgError:
            break
        if not np.all(np.isfinite(step)):
            break
        params = params + step
        if np.max(np.abs(step)) < 1e-10:
            break
    return params


@dataclass(frozen=True)
class SphereModel:
    """:class:`~teletwin.perception.ransac.SacModel` for a sphere over (N, 3) points."""

    points: FloatArray
    radius_min_m: float = 0.0
    radius_max_m: float = np.inf
    name: str = "sphere"
    sample_size: int = 4
    _pT: FloatArray = field(init=False, repr=False)
    _sq: FloatArray = field(init=False, repr=False)

    def minimal(self, samples: IntArray) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
        return sphere_from_four(
            self.points[samples], radius_min_m=self.radius_min_m, radius_max_m=self.radius_max_m
        )

    def __post_init__(self) -> None:
        pT = np.ascontiguousarray(np.asarray(self.points, dtype=np.float64).T)
        object.__setattr__(self, "_pT", pT)  # (3, N): row-wise maths is much faster
        object.__setattr__(self, "_sq", np.einsum("ij,ij->j", pT, pT))

    def residuals(self, params: FloatArray, idx: IntArray | None) -> FloatArray:
        pT = self._pT if idx is None else self._pT[:, idx]
        if len(params) == 1:
            d = pT - params[0, :3, None]
            return (np.sqrt(np.einsum("ij,ij->j", d, d)) - params[0, 3])[None]
        sq = self._sq if idx is None else self._sq[idx]
        c = params[:, :3]
        # |p − c|² = |p|² − 2 c·p + |c|² for all hypotheses at once (one matrix product).
        d2 = sq[None, :] - 2.0 * (c @ pT) + np.einsum("ij,ij->i", c, c)[:, None]
        return np.sqrt(np.maximum(d2, 0.0)) - params[:, 3:4]

    def refit(self, params: FloatArray, idx: IntArray) -> FloatArray | None:
        # Kåsa on (at most ~512 evenly strided) inliers, then one geometric step: LO only has
        # to land in the right basin, the final refinement does the rest.
        sub = np.asarray(self.points, dtype=np.float64)[idx[:: max(1, len(idx) // 512)]]
        start = fit_sphere_algebraic(sub)
        if start is None:
            return None
        new = _geometric_step(sub, start, 1)
        if not (np.all(np.isfinite(new)) and self.radius_min_m <= new[3] <= self.radius_max_m):
            return None
        return new


@dataclass(frozen=True)
class SphereRefinement:
    """Result of :func:`refine_sphere`: parameters (cx, cy, cz, r), 4×4 covariance, residuals."""

    params: FloatArray
    covariance: FloatArray
    surface_residuals_m: FloatArray
    iterations: int


def _ray_residuals(
    params: FloatArray, u: FloatArray, t: FloatArray, p: FloatArray, sig: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Ray residuals (N,) and their Jacobian (4, N); u and p are (3, N) (rows are contiguous)."""
    c, r = params[:3], params[3]
    b = c @ u
    D = r * r - c @ c + b * b
    sq = np.sqrt(np.maximum(D, 0.0))
    exact = sq >= _KAPPA * r
    inv = 1.0 / (np.where(exact, sq, 1.0) * sig)
    # t̂ = b − √D;  ∂t̂/∂c = u + (c − b u)/√D,  ∂t̂/∂r = −r/√D; the residual's Jacobian is −∂t̂/σ.
    res = (t - b + sq) / sig
    J = np.empty((4, len(t)))
    k = b * inv - 1.0 / sig
    for i in range(3):
        J[i] = u[i] * k - c[i] * inv
    J[3] = r * inv
    if not np.all(exact):
        g = ~exact
        d = p[:, g] - c[:, None]
        n = np.sqrt(np.einsum("ij,ij->j", d, d))
        w = 1.0 / (_KAPPA * sig[g])
        res[g] = (n - r) * w
        J[:3, g] = -(d / n) * w
        J[3, g] = -w
    return res, J


def refine_sphere(
    points: FloatArray,
    params0: FloatArray,
    *,
    sigma_z_m: FloatArray,
    origin_m: npt.ArrayLike = (0.0, 0.0, 0.0),
    noise: NoiseModel = "kinect-v1",
    iterations: int = 20,
) -> SphereRefinement:
    """Final least-squares sphere on inlier points (ray-aligned and σ-weighted for Kinect).

    Args:
        points: (N, 3) inlier points, metres, sensor frame.
        params0: (4,) starting (cx, cy, cz, r).
        sigma_z_m: (N,) depth σ of each point, metres.
        origin_m: (3,) sensor origin (where the rays start), same frame.
        noise: ``"kinect-v1"`` for ray-aligned σ-weighted residuals, ``"none"`` for
            unweighted point-to-surface distances.
        iterations: Gauss–Newton iteration cap.

    Returns:
        The refined sphere with covariance.

    Raises:
        FitError: fewer than 4 points, or the normal equations are singular.
    """
    o = np.asarray(origin_m, dtype=np.float64)
    at_origin = np.all(points == o, axis=1)
    if np.any(at_origin):  # no ray: such a point (a driver's "no return") cannot be refined
        points = points[~at_origin]
        sigma_z_m = np.asarray(sigma_z_m)[~at_origin]
    n = len(points)
    if n < 4:
        raise FitError(f"no sphere found: {n} points, need ≥ 4")
    rel = np.ascontiguousarray((points - o).T)  # (3, N): row-wise maths is much faster
    params = np.asarray(params0, dtype=np.float64).copy()
    params[:3] -= o
    t = np.sqrt(np.einsum("ij,ij->j", rel, rel))
    u = rel / t
    sig = np.asarray(sigma_z_m, dtype=np.float64) * t / np.maximum(np.abs(rel[2]), 1e-3 * t)
    it = 0
    w = np.ones(n)
    JtWJ = np.eye(4)
    res = np.zeros(n)
    for it in range(1, iterations + 1):
        if noise == "kinect-v1":
            res, J = _ray_residuals(params, u, t, rel, sig)
            scale = 1.0  # residuals are in σ units
        else:
            d = rel - params[:3, None]
            nd = np.sqrt(np.einsum("ij,ij->j", d, d))
            res = nd - params[3]
            J = np.empty((4, n))
            J[:3] = -d / np.maximum(nd, 1e-12)
            J[3] = -1.0
            scale = max(1.4826 * float(np.median(np.abs(res))), 1e-12)
        a = np.abs(res) / scale
        if it <= _HUBER_ITERATIONS:  # convex start, then redescending: far points weigh 0
            w = np.where(a <= _HUBER, 1.0, _HUBER / np.maximum(a, 1e-300))
        else:
            w = np.where(a < _TUKEY, (1.0 - (a / _TUKEY) ** 2) ** 2, 0.0)
        if np.count_nonzero(w) < 4:
            raise FitError(
                f"no sphere found: only {np.count_nonzero(w)} of {n} points agree with the "
                "refined sphere, need ≥ 4"
            )
        JtW = J * w
        JtWJ = JtW @ J.T
        try:
            step = np.linalg.solve(JtWJ, -(JtW @ res))
        except np.linalg.LinAlgError as exc:
            raise FitError(
                "no sphere found: the refinement's normal equations are singular "
                "(too few points agree with the sphere, or they are degenerate)"
            ) from exc
        params = params + step
        if not np.all(np.isfinite(params)):
            raise FitError("no sphere found: the refinement diverged (non-finite parameters)")
        if it > _HUBER_ITERATIONS and np.max(np.abs(step)) < 1e-6:  # 1 µm: far below any σ
            break
    # Residual variance from the points the redescending weights kept; with no more of them
    # than parameters the sphere passes through them exactly and says nothing of the noise.
    dof = int(np.count_nonzero(w > 0)) - 4
    try:
        cov = np.asarray(np.linalg.inv(JtWJ), dtype=np.float64)
    except np.linalg.LinAlgError as exc:
        raise FitError("no sphere found: the refinement's covariance is singular") from exc
    cov = cov * (float(np.sum(w * res * res)) / dof) if dof > 0 else np.full((4, 4), np.inf)
    # (fit_sphere takes the σ from the diagonal; an unknown variance is inf everywhere.)
    d = rel - params[:3, None]
    surf = np.sqrt(np.einsum("ij,ij->j", d, d)) - params[3]
    params[:3] += o
    return SphereRefinement(params, cov, surf, it)
