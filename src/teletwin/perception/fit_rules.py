"""The rules every primitive fit follows, and the small pieces the three fits share.

Three rules hold for every primitive:

- **Support.** The model must be a surface, not a chance alignment: it needs at least
  ``min_support`` (1.5) times the inliers that the best of its RANSAC hypotheses would collect
  by chance at the density of the band just beyond the threshold
  (:func:`~teletwin.perception.ransac.chance_inliers` explains why); otherwise "no … found".
  A model with every point an inlier has no background to compare with and passes.
- **Determined.** With no more points than parameters the fit is exact whatever the noise, so
  its σ is infinite and the result carries a warning — never a σ of 1e-15.
- **Large clouds.** Beyond ``max_points`` the search and the refinement run on a seeded random
  subsample of that many points (the result's ``n_fitted``); the inliers, the rms and the
  support are then counted on the whole cloud, in chunks.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import ParamSpec, TypeVar

import numpy as np
import numpy.typing as npt

from teletwin.errors import FitError
from teletwin.perception.cloud import Cloud
from teletwin.perception.ransac import RansacOptions, chance_inliers, support

__all__ = [
    "DEFAULT_MAX_POINTS",
    "as_cloud",
    "check_extent",
    "check_options",
    "chunked",
    "inlier_rms",
    "judge",
    "quiet",
    "ransac_options",
    "subsample",
    "unit_normals",
]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
P = ParamSpec("P")
R = TypeVar("R")

# 200,000 points pin a primitive's parameters far below any sensor's noise (σ shrinks as
# 1/√n: 0.2 % of the single-point σ) and keep a fit under a few seconds and a few hundred MB.
DEFAULT_MAX_POINTS = 200_000
CHUNK = 1 << 18


def quiet(fit: Callable[P, R]) -> Callable[P, R]:
    """Run a fit with numpy's floating-point warnings off.

    Extreme inputs (1e38, a point at the sensor origin) overflow or divide by zero on the way;
    every result is checked for finiteness and a bad one is a FitError, so the warnings would
    only be extra lines on the user's terminal.
    """

    @functools.wraps(fit)
    def quiet(*args: P.args, **kwargs: P.kwargs) -> R:
        with np.errstate(all="ignore"):
            return fit(*args, **kwargs)

    return quiet


def check_extent(points: FloatArray, threshold_m: float, what: str) -> None:
    """A cloud no larger than the inlier band fits any model: that is no measurement."""
    # Column by column: np.ptp(points, axis=0) on (N, 3) is ~7× slower (5.5 against 0.8 ms
    # on 120,000 points).
    span = float(np.linalg.norm([np.ptp(points[:, k]) for k in range(points.shape[1])]))
    if span < 2.0 * threshold_m:
        raise FitError(
            f"no {what} found: the {len(points)} points span {span:.3g} m, less than twice the "
            f"threshold ({threshold_m:g} m), so any {what} near them fits; lower the threshold"
        )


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


def ransac_options(
    base: RansacOptions | None, threshold_m: float, confidence: float
) -> RansacOptions:
    b = base or RansacOptions(threshold_m=threshold_m)
    return RansacOptions(
        threshold_m=threshold_m,
        confidence=confidence,
        max_iterations=b.max_iterations,
        batch=b.batch,
        preview_points=b.preview_points,
        lo_rounds=b.lo_rounds,
    )


def check_options(max_points: int, min_support: float, weight: float | None = None) -> None:
    if max_points < 10:
        raise FitError(f"max_points must be ≥ 10, got {max_points}")
    if not (np.isfinite(min_support) and min_support >= 0):
        raise FitError(f"min_support must be a finite number ≥ 0, got {min_support}")
    if weight is not None and not 0.0 <= weight <= 1.0:
        raise FitError(f"normal_distance_weight must be in [0, 1], got {weight}")


def subsample(n: int, max_points: int, rng: np.random.Generator) -> IntArray | None:
    """Sorted indices of a random subsample of ``max_points`` of ``n``, or None if n fits."""
    if n <= max_points:
        return None
    return np.sort(rng.choice(n, max_points, replace=False))


def unit_normals(normals: npt.ArrayLike, n: int, what: str) -> tuple[FloatArray, np.ndarray]:
    """(N, 3) unit normals and (N,) whether each is usable (finite, non-zero)."""
    nrm = np.asarray(normals, dtype=np.float64)
    if nrm.shape != (n, 3):
        raise FitError(
            f"no {what} found: normals must be ({n}, 3) like the points, got {nrm.shape}"
        )
    from teletwin.perception._compiled import unit_rows  # compiled on first use

    # One compiled pass (NumPy's length, test, division and zeroing took 2 ms on 120,000).
    out = np.empty((n, 3))
    ok = np.empty(n, dtype=np.bool_)
    unit_rows(np.ascontiguousarray(nrm), out, ok)
    return out, ok


def chunked(n: int, residuals: Callable[[slice], FloatArray]) -> FloatArray:
    """|residuals| of every point, ``CHUNK`` points at a time (bounded memory)."""
    out = np.empty(n)
    for start in range(0, n, CHUNK):
        sl = slice(start, min(start + CHUNK, n))
        out[sl] = np.abs(residuals(sl))
    return out


def judge(
    what: str,
    score: FloatArray,
    threshold_m: float,
    min_support: float,
    hypotheses: int,
    sigma_known: bool,
    n_params: int,
    n_kept: int,
) -> tuple[np.ndarray, tuple[str, ...]]:
    """Inlier mask over the whole cloud and warnings; FitError on too little support."""
    n_in, n_band = support(score, threshold_m)
    need = min_support * chance_inliers(n_band, hypotheses)
    if n_in == 0 or (n_in < len(score) and n_in < need):
        t = threshold_m * 1e3
        raise FitError(
            f"no {what} found: the best {what} has {n_in} of {len(score)} points within "
            f"{t:g} mm and {n_band} at {t:g}–{2 * t:g} mm; the best of {hypotheses} random "
            f"{what}s gets that many from points with no surface: a {what} needs "
            f"≥ {need:.0f} inliers (--min-support {min_support:g} × chance; lower it to accept)"
        )
    warnings: tuple[str, ...] = ()
    if not sigma_known:
        warnings = (
            f"undetermined: the fit kept {n_kept} points for the {what}'s {n_params} "
            f"parameters, so it passes through them exactly; σ is infinite (it needs "
            f"≥ {n_params + 1} points)",
        )
    return score < threshold_m, warnings


def inlier_rms(distances: FloatArray, inliers: np.ndarray) -> float:
    d = distances[inliers]
    return float(np.sqrt(np.mean(d * d))) if len(d) else 0.0
