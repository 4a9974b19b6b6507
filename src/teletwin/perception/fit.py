"""Fit primitives to clouds: RANSAC (MSAC, adaptive, LO) then a final geometric refinement.

Each ``fit_*`` returns a frozen result from :mod:`teletwin.perception.results` or raises
:class:`~teletwin.errors.FitError` with a message that says what was found and what was needed
("no sphere found: 3 points, need ≥ 4").
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from teletwin.errors import FitError, PerceptionError
from teletwin.perception.cloud import Cloud
from teletwin.perception.cylinder import CylinderModel, refine_cylinder
from teletwin.perception.normals import estimate_normals
from teletwin.perception.plane import PlaneModel, refine_plane
from teletwin.perception.ransac import RansacOptions, run_msac
from teletwin.perception.results import CylinderFit, PlaneFit, SphereFit
from teletwin.perception.sphere import NoiseModel, SphereModel, refine_sphere

__all__ = ["as_cloud", "fit_cylinder", "fit_plane", "fit_sphere"]

FloatArray = npt.NDArray[np.float64]


def as_cloud(points: Cloud | npt.ArrayLike, what: str) -> Cloud:
    """A :class:`Cloud` from a cloud or an (N, 3) array, with NaN/inf reported as a FitError."""
    if isinstance(points, Cloud):
        return points
    p = np.asarray(points, dtype=np.float64)
    if p.size == 0:
        raise FitError(f"no {what} found: 0 points (empty cloud)")
    if p.ndim != 2 or p.shape[1] != 3:
        raise FitError(f"no {what} found: points must be (N, 3), got shape {p.shape}")
    bad = ~np.all(np.isfinite(p), axis=1)
    if np.any(bad):
        raise FitError(
            f"no {what} found: {int(bad.sum())} of {len(p)} points have NaN or inf coordinates"
        )
    return Cloud.from_points(p)


def _options(base: RansacOptions | None, threshold_m: float, confidence: float) -> RansacOptions:
    b = base or RansacOptions(threshold_m=threshold_m)
    return RansacOptions(
        threshold_m=threshold_m,
        confidence=confidence,
        max_iterations=b.max_iterations,
        batch=b.batch,
        preview_points=b.preview_points,
        lo_rounds=b.lo_rounds,
    )


def _coverage_deg(points: FloatArray, center: FloatArray) -> float:
    """Largest angle, seen from the centre, between an inlier and the inliers' mean direction.

    Computed on at most ~512 evenly strided inliers: it is a degeneracy test against a
    threshold of tens of degrees, not a measurement.
    """
    sub = points[:: max(1, len(points) // 512)]
    v = np.ascontiguousarray((sub - center).T)
    v /= np.sqrt(np.einsum("ij,ij->j", v, v))
    m = v.mean(axis=1)
    m /= max(float(np.linalg.norm(m)), 1e-300)
    return float(np.degrees(np.arccos(np.clip(np.min(m @ v), -1.0, 1.0))))


def fit_sphere(
    cloud: Cloud | npt.ArrayLike,
    *,
    threshold_m: float,
    rng: np.random.Generator,
    radius_min_m: float = 0.0,
    radius_max_m: float = np.inf,
    confidence: float = 0.99,
    noise: NoiseModel = "kinect-v1",
    origin_m: npt.ArrayLike = (0.0, 0.0, 0.0),
    refine_cloud: Cloud | None = None,
    min_coverage_deg: float = 20.0,
    options: RansacOptions | None = None,
) -> SphereFit:
    """Fit a sphere: MSAC with 4-point samples, then the ray-aligned refinement.

    Args:
        cloud: the points to search (sensor frame, metres), a :class:`Cloud` or (N, 3).
        threshold_m: inlier distance to the sphere's surface, metres.
        rng: random generator for the samples.
        radius_min_m, radius_max_m: radius limits, metres.
        confidence: probability of drawing at least one all-inlier sample.
        noise: ``"kinect-v1"`` (ray-aligned σ_z-weighted refinement) or ``"none"``.
        origin_m: sensor origin (start of the rays), same frame as the points.
        refine_cloud: point-for-point the same pixels as ``cloud`` but unfiltered; when given the
            final refinement uses these points (smoothing correlates the noise and flattens
            the cap, which biases the radius), while the search uses ``cloud``.
        min_coverage_deg: the inliers must span at least this angle seen from the centre;
            a patch of a plane fitted by a huge sphere does not.
        options: RANSAC options (threshold and confidence above override theirs).

    Returns:
        The fitted sphere.

    Raises:
        FitError: too few or non-finite points, no valid sample, no sphere within the limits,
            or inliers consistent with a plane rather than a sphere.
    """
    if not 0 <= radius_min_m <= radius_max_m:
        raise FitError(
            f"radius limits must satisfy 0 <= min <= max, got {radius_min_m}, {radius_max_m}"
        )
    c = as_cloud(cloud, "sphere")
    n = len(c)
    if n < 4:
        raise FitError(f"no sphere found: {n} points, need ≥ 4")
    if refine_cloud is not None and len(refine_cloud) != n:
        raise PerceptionError(f"refine_cloud has {len(refine_cloud)} points, the cloud has {n}")
    opts = _options(options, threshold_m, confidence)
    model = SphereModel(c.points, radius_min_m=radius_min_m, radius_max_m=radius_max_m)
    found = run_msac(model, n, opts, rng)
    inl = np.flatnonzero(found.inliers)
    if len(inl) < 4:
        raise FitError(f"no sphere found: best model has {len(inl)} inliers, need ≥ 4")
    src = refine_cloud if refine_cloud is not None else c
    ref = refine_sphere(
        src.points[inl],
        found.params,
        sigma_z_m=src.sigma_z_m[inl],
        origin_m=origin_m,
        noise=noise,
    )
    center, radius = ref.params[:3], float(ref.params[3])
    if not radius_min_m <= radius <= radius_max_m:
        raise FitError(
            f"no sphere found: refined radius {radius * 1e3:.2f} mm is outside the limits "
            f"[{radius_min_m * 1e3:.2f}, {radius_max_m * 1e3:.2f}] mm"
        )
    coverage = _coverage_deg(c.points[inl], center)
    if coverage < min_coverage_deg:
        raise FitError(
            f"no sphere found: the {len(inl)} inliers span only {coverage:.1f}° of a "
            f"{radius * 1e3:.0f} mm sphere (need ≥ {min_coverage_deg:.0f}°); the points look "
            "planar — fit a plane instead or set a radius limit"
        )
    sig = np.sqrt(np.maximum(np.diag(ref.covariance), 0.0))
    return SphereFit(
        center_m=center,
        radius_m=radius,
        center_sigma_m=sig[:3],
        radius_sigma_m=float(sig[3]),
        covariance=ref.covariance,
        inliers=found.inliers,
        rms_m=float(np.sqrt(np.mean(ref.surface_residuals_m**2))),
        iterations=found.iterations,
    )


def fit_plane(
    cloud: Cloud | npt.ArrayLike,
    *,
    threshold_m: float,
    rng: np.random.Generator,
    confidence: float = 0.99,
    origin_m: npt.ArrayLike = (0.0, 0.0, 0.0),
    options: RansacOptions | None = None,
) -> PlaneFit:
    """Fit a plane: MSAC with 3-point samples, then total least squares on the inliers.

    Args:
        cloud: the points (metres), a :class:`Cloud` or (N, 3).
        threshold_m: inlier distance to the plane, metres.
        rng: random generator for the samples.
        confidence: probability of drawing at least one all-inlier sample.
        origin_m: sensor origin; the normal is oriented toward it.
        options: RANSAC options (threshold and confidence above override theirs).

    Raises:
        FitError: too few or non-finite points, or all samples collinear.
    """
    c = as_cloud(cloud, "plane")
    n = len(c)
    if n < 3:
        raise FitError(f"no plane found: {n} points, need ≥ 3")
    found = run_msac(PlaneModel(c.points), n, _options(options, threshold_m, confidence), rng)
    ref = refine_plane(c.points[found.inliers], origin_m=origin_m)
    return PlaneFit(
        normal=ref.params[:3],
        d_m=float(ref.params[3]),
        normal_sigma=ref.normal_sigma,
        d_sigma_m=ref.d_sigma_m,
        inliers=found.inliers,
        rms_m=float(np.sqrt(np.mean(ref.residuals_m**2))),
        iterations=found.iterations,
    )


def fit_cylinder(
    cloud: Cloud | npt.ArrayLike,
    *,
    threshold_m: float,
    rng: np.random.Generator,
    radius_min_m: float = 0.0,
    radius_max_m: float = np.inf,
    confidence: float = 0.99,
    origin_m: npt.ArrayLike = (0.0, 0.0, 0.0),
    normals: npt.ArrayLike | None = None,
    options: RansacOptions | None = None,
) -> CylinderFit:
    """Fit a cylinder: MSAC with samples of 2 points + normals, then a geometric refinement.

    Args:
        cloud: the points (metres), a :class:`Cloud` or (N, 3); organised clouds get their
            normals from the pixel grid, others from k-NN PCA.
        threshold_m: inlier distance to the surface, metres.
        rng: random generator for the samples.
        radius_min_m, radius_max_m: radius limits, metres.
        confidence: probability of drawing at least one all-inlier sample.
        origin_m: sensor origin (normals are oriented toward it).
        normals: optional (N, 3) unit normals to use instead of estimating them.
        options: RANSAC options (threshold and confidence above override theirs).

    Raises:
        FitError: too few or non-finite points, no usable normals, or no cylinder found.
    """
    if not 0 <= radius_min_m <= radius_max_m:
        raise FitError(
            f"radius limits must satisfy 0 <= min <= max, got {radius_min_m}, {radius_max_m}"
        )
    c = as_cloud(cloud, "cylinder")
    if len(c) < 5:
        raise FitError(f"no cylinder found: {len(c)} points, need ≥ 5")
    if normals is None:
        nrm, ok = estimate_normals(c, origin_m=origin_m)
    else:
        nrm = np.asarray(normals, dtype=np.float64)
        if nrm.shape != c.points.shape or not np.all(np.isfinite(nrm)):
            raise FitError(f"normals must be finite and {c.points.shape}, got {nrm.shape}")
        ok = np.ones(len(c), dtype=bool)
    idx = np.flatnonzero(ok)
    if len(idx) < 5:
        raise FitError(f"no cylinder found: only {len(idx)} points have a normal, need ≥ 5")
    model = CylinderModel(
        c.points[idx], nrm[idx], radius_min_m=radius_min_m, radius_max_m=radius_max_m
    )
    found = run_msac(model, len(idx), _options(options, threshold_m, confidence), rng)
    ref = refine_cylinder(model.points[found.inliers], found.params)
    radius = float(ref.params[6])
    if not radius_min_m <= radius <= radius_max_m:
        raise FitError(
            f"no cylinder found: refined radius {radius * 1e3:.2f} mm is outside the limits"
        )
    inliers = np.zeros(len(c), dtype=bool)
    inliers[idx[found.inliers]] = True
    return CylinderFit(
        axis_point_m=ref.params[:3],
        axis_direction=ref.params[3:6],
        radius_m=radius,
        axis_point_sigma_m=ref.axis_point_sigma_m,
        axis_direction_sigma=ref.axis_direction_sigma,
        radius_sigma_m=ref.radius_sigma_m,
        inliers=inliers,
        rms_m=float(np.sqrt(np.mean(ref.residuals_m**2))),
        iterations=found.iterations,
    )
