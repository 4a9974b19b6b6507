"""Robust point-to-plane ICP: the pose of a known object's model surface from depth points.

Chen and Medioni (1992), linearised as in Low (2004): with model points ``m_i`` and unit
normals ``n_i`` (object frame), and measured points ``s_j`` (world frame) mapped into the
object frame by the current estimate, ``q_j = T⁻¹ s_j``, each ``q_j`` is paired with its
nearest model point and the residual is its distance along that normal,

    r_j = n_i · (q_j − m_i).

A small motion of the points, ``q ↦ exp(ω) q + v``, changes it by ``J_j ξ`` with
``J_j = [n_iᵀ, (q_j × n_i)ᵀ]``, ``ξ = (v, ω)``. Each iteration solves the weighted normal
equations ``(Jᵀ W J) ξ = −Jᵀ W r`` with Tukey biweights (c = 4.685 s, s = 1.4826·MAD of the
residuals, floored at ``sigma_floor_m``: iteratively reweighted least squares) and applies
``T⁻¹ ← exp(ξ) T⁻¹``. Pairs farther apart than ``max_correspondence_m`` are dropped; that
gate shrinks to ``max(gate_sigmas · s, min_correspondence_m)`` as the fit converges.

The pose's covariance is ``s² (Jᵀ W J)⁻¹`` at the solution, in the object frame, rotated into
the world frame for the σ reported; a direction the surface does not constrain (a plane
slides, a sphere spins) shows as a huge σ, never as a silently wrong number. The σ assumes
independent residuals: where one direction is held by a handful of points (a box showing two
faces and a sliver of the third) the real error can be several σ.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.spatial import KDTree

from teletwin.errors import FitError, PerceptionError
from teletwin.geometry import SE3, SO3

__all__ = ["IcpOptions", "IcpResult", "icp_point_to_plane", "sample_surface"]

FloatArray = npt.NDArray[np.float64]


def sample_surface(
    vertices: npt.ArrayLike, faces: npt.ArrayLike, n: int, rng: np.random.Generator
) -> tuple[FloatArray, FloatArray]:
    """``n`` points uniformly by area on a triangle mesh, with the faces' unit normals.

    Args:
        vertices: (V, 3) metres. faces: (F, 3) indices, counter-clockwise seen from outside.
        n: number of samples. rng: the random generator.

    Returns:
        (points (n, 3), normals (n, 3)), outward for counter-clockwise faces.

    Raises:
        PerceptionError: the mesh has no area, or faces index past the vertices.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3 or n < 1:
        raise PerceptionError(
            f"sample_surface: need (V, 3) vertices, (F, 3) faces and n ≥ 1; got {v.shape}, "
            f"{f.shape}, {n}"
        )
    if f.size and (f.min() < 0 or f.max() >= len(v)):
        raise PerceptionError(f"sample_surface: faces index past the {len(v)} vertices")
    tri = v[f]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = 0.5 * np.linalg.norm(cross, axis=1)
    if not area.sum() > 0:
        raise PerceptionError("sample_surface: the mesh has no area")
    pick = rng.choice(len(f), size=n, p=area / area.sum())
    r1, r2 = rng.random(n), rng.random(n)
    s = np.sqrt(r1)
    t = tri[pick]
    p = (1 - s)[:, None] * t[:, 0] + (s * (1 - r2))[:, None] * t[:, 1] + (s * r2)[:, None] * t[:, 2]
    normals = cross[pick] / (2.0 * area[pick])[:, None]
    return p, normals


@dataclass(frozen=True)
class IcpOptions:
    """Settings of :func:`icp_point_to_plane`.

    Attributes:
        max_correspondence_m: the pairing gate at the start (≥ the initial pose error).
        min_correspondence_m: the gate never shrinks below this.
        gate_sigmas: the gate shrinks to ``gate_sigmas · s`` as the fit converges.
        sigma_floor_m: the robust scale never goes below this (the sensor's best σ_z).
        max_iterations: iterations at most.
        tolerance_m: stop when the step moves no model point by more than this.
        min_inliers: fewer pairs than this is a failed fit.
    """

    max_correspondence_m: float = 0.03
    min_correspondence_m: float = 0.004
    gate_sigmas: float = 5.0
    sigma_floor_m: float = 0.0005
    max_iterations: int = 60
    tolerance_m: float = 1e-6
    min_inliers: int = 30

    def __post_init__(self) -> None:
        if not (0 < self.min_correspondence_m <= self.max_correspondence_m):
            raise PerceptionError(
                "IcpOptions: need 0 < min_correspondence_m ≤ max_correspondence_m, got "
                f"{self.min_correspondence_m}, {self.max_correspondence_m}"
            )
        if not (self.gate_sigmas > 0 and self.sigma_floor_m > 0 and self.max_iterations >= 1):
            raise PerceptionError(
                "IcpOptions: need gate_sigmas > 0, sigma_floor_m > 0, max_iterations ≥ 1"
            )


@dataclass(frozen=True, eq=False)
class IcpResult:
    """A pose fitted by :func:`icp_point_to_plane`.

    Attributes:
        T_world_object: the object's pose.
        sigma_translation_m: (3,) 1-σ of the object origin's world position, metres.
        sigma_rotation_rad: (3,) 1-σ of the rotation about the world axes, rad.
        covariance: (6, 6) of (translation, rotation) in the world frame, m² / m·rad / rad².
        rms_m: rms point-to-plane residual of the inliers, metres.
        scale_m: the robust scale s at the solution, metres.
        n_inliers: pairs with non-zero weight at the solution.
        n_iterations: iterations run.
        converged: the last step was below ``tolerance_m``.
    """

    T_world_object: SE3
    sigma_translation_m: FloatArray
    sigma_rotation_rad: FloatArray
    covariance: FloatArray
    rms_m: float
    scale_m: float
    n_inliers: int
    n_iterations: int
    converged: bool

    def __post_init__(self) -> None:
        for name in ("sigma_translation_m", "sigma_rotation_rad", "covariance"):
            a = np.array(getattr(self, name), dtype=np.float64)
            a.flags.writeable = False
            object.__setattr__(self, name, a)


def _tukey(r: FloatArray, c: float) -> FloatArray:
    u = r / c
    return np.where(np.abs(u) < 1.0, (1.0 - u * u) ** 2, 0.0)


def icp_point_to_plane(
    model_points_object: npt.ArrayLike,
    model_normals_object: npt.ArrayLike,
    points_world: npt.ArrayLike,
    T_world_object_init: SE3,
    *,
    options: IcpOptions | None = None,
) -> IcpResult:
    """Fit the pose of a model surface to measured points (see the module doc).

    Args:
        model_points_object: (M, 3) samples of the model's surface, object frame, metres.
        model_normals_object: (M, 3) their unit outward normals.
        points_world: (N, 3) measured points of (mostly) the object, world frame, metres.
        T_world_object_init: the starting pose (the twin's current one).
        options: settings.

    Raises:
        PerceptionError: shapes or values are unusable.
        FitError: fewer than ``min_inliers`` pairs, or the normal equations are singular.
    """
    opt = options or IcpOptions()
    m = np.asarray(model_points_object, dtype=np.float64)
    nm = np.asarray(model_normals_object, dtype=np.float64)
    s = np.asarray(points_world, dtype=np.float64)
    if m.ndim != 2 or m.shape[1] != 3 or nm.shape != m.shape or s.ndim != 2 or s.shape[1] != 3:
        raise PerceptionError(
            f"icp: need (M, 3) model points and normals and (N, 3) points; got {m.shape}, "
            f"{nm.shape}, {s.shape}"
        )
    if not (np.all(np.isfinite(m)) and np.all(np.isfinite(nm)) and np.all(np.isfinite(s))):
        raise PerceptionError("icp: model points, normals and points must be finite")
    tree = KDTree(m)
    T_object_world = T_world_object_init.inverse()
    gate = opt.max_correspondence_m
    scale = gate
    converged = False
    it = 0
    J = np.zeros((0, 6))
    w = np.zeros(0)
    r = np.zeros(0)
    for it in range(1, opt.max_iterations + 1):
        q = T_object_world.apply(s)
        dist, idx = tree.query(q, distance_upper_bound=gate, workers=1)
        keep = dist <= gate  # inf (and idx = M) where no model point is within the gate
        if int(keep.sum()) < opt.min_inliers:
            raise FitError(
                f"icp: {int(keep.sum())} of {len(s)} points within {gate * 1e3:.1f} mm of the "
                f"model (need {opt.min_inliers}); start nearer the object or widen the gate"
            )
        pair = np.asarray(idx)[keep]
        qk, n = q[keep], nm[pair]
        r = np.einsum("ij,ij->i", n, qk - m[pair])
        mad = float(np.median(np.abs(r - np.median(r))))
        scale = max(1.4826 * mad, opt.sigma_floor_m)
        w = _tukey(r, 4.685 * scale)
        J = np.hstack([n, np.cross(qk, n)])
        A = J.T @ (w[:, None] * J)
        b = -J.T @ (w * r)
        try:
            xi = np.linalg.solve(A, b)
        except np.linalg.LinAlgError as exc:
            raise FitError(f"icp: singular normal equations at iteration {it}") from exc
        step = SE3.from_rotation_and_translation(SO3.exp(xi[3:]), xi[:3])
        T_object_world = step @ T_object_world
        # The largest displacement of a paired point by this step (rotation lever arm).
        moved = float(np.linalg.norm(xi[:3]) + np.linalg.norm(xi[3:]) * np.abs(qk).max())
        gate = max(min(gate, opt.gate_sigmas * scale), opt.min_correspondence_m)
        if moved < opt.tolerance_m:
            converged = True
            break
    inl = w > 0
    if int(inl.sum()) < opt.min_inliers:
        raise FitError(f"icp: {int(inl.sum())} inliers at the solution (need {opt.min_inliers})")
    A = J.T @ (w[:, None] * J)
    try:
        cov_obj = scale**2 * np.linalg.inv(A)
    except np.linalg.LinAlgError as exc:
        raise FitError("icp: the fitted pose's information matrix is singular") from exc
    T_world_object = T_object_world.inverse()
    # ξ moves the points in the object frame; the object then moves by −ξ there, i.e. by
    # R(−v) in the world (its origin) and R(−ω) in rotation: the covariance rotates with R.
    R = T_world_object.rotation().as_matrix()
    B = np.zeros((6, 6))
    B[:3, :3] = R
    B[3:, 3:] = R
    cov = B @ cov_obj @ B.T
    return IcpResult(
        T_world_object=T_world_object,
        sigma_translation_m=np.sqrt(np.diag(cov)[:3]),
        sigma_rotation_rad=np.sqrt(np.diag(cov)[3:]),
        covariance=cov,
        rms_m=float(np.sqrt(np.mean(r[inl] ** 2))),
        scale_m=scale,
        n_inliers=int(inl.sum()),
        n_iterations=it,
        converged=converged,
    )
