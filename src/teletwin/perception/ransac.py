"""Batched MSAC: random minimal samples, many hypotheses scored at once, adaptive stopping.

The pieces are small functions, each testable alone (as scikit-image's ``measure/fit.py``):

- :func:`required_iterations` — the stopping rule, ``k = log(1 − p) / log(1 − wˢ)``
  (Fischler & Bolles 1981) for confidence p, inlier ratio w and sample size s;
- :func:`msac_cost` — MSAC score ``Σ min(e², t²)`` (Torr & Zisserman 2000);
- :func:`support`, :func:`chance_inliers` — is the best model a surface or a chance
  alignment (its inliers against what the best of M models collects from shapeless points);
- :func:`run_msac` — the loop. Hypotheses come in batches; each batch is first scored on a
  fixed random preview subset of the points (cheap), and only the best of the batch is scored
  on all points. A new best model is locally optimised (LO-RANSAC, Chum et al. 2003): refit
  on its inliers, re-select, repeat while the cost falls. The iteration count adapts to the
  best model's inlier ratio.

A model plugs in through :class:`SacModel`: a minimal solver over index samples, a batched
residual, and a non-minimal least-squares refit. A model may also offer ``costs(params, idx,
threshold_m)`` (:class:`CostedSacModel`), the MSAC costs in one pass over the points with no
residual array (the plane and the cylinder compile it); :func:`model_costs` uses it when there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

from teletwin.errors import FitError

__all__ = [
    "CostedSacModel",
    "RansacOptions",
    "RansacResult",
    "SacModel",
    "chance_inliers",
    "model_costs",
    "msac_cost",
    "required_iterations",
    "run_msac",
    "sample_indices",
    "support",
]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


class SacModel(Protocol):
    """A geometric model bound to its data (points, and normals where it needs them)."""

    @property
    def name(self) -> str:
        """What is fitted, for messages ("sphere")."""
        ...

    @property
    def sample_size(self) -> int:
        """Points in a minimal sample."""
        ...

    def minimal(self, samples: IntArray) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
        """(M, s) point indices → (M, P) parameters and (M,) whether each is valid."""
        ...

    def residuals(self, params: FloatArray, idx: IntArray | None) -> FloatArray:
        """(M, P) parameters → (M, n) signed distances, metres, of points ``idx`` (all if None)."""
        ...

    def refit(self, params: FloatArray, idx: IntArray) -> FloatArray | None:
        """Least-squares parameters (P,) from the points ``idx``, starting at ``params``."""
        ...


@runtime_checkable
class CostedSacModel(SacModel, Protocol):
    """A :class:`SacModel` that scores hypotheses without a residual array."""

    def costs(self, params: FloatArray, idx: IntArray | None, threshold_m: float) -> FloatArray:
        """(M, P) parameters → (M,) MSAC costs ``Σ min(e², t²)`` of points ``idx`` (all if None)."""
        ...


@dataclass(frozen=True)
class RansacOptions:
    """Options of :func:`run_msac`.

    Attributes:
        threshold_m: inlier threshold t on the residual, metres.
        confidence: probability p of drawing at least one all-inlier sample.
        max_iterations: hard cap on the number of samples.
        batch: hypotheses drawn and scored together.
        preview_points: size of the subset each batch is pre-scored on.
        lo_rounds: local-optimisation rounds on each new best model.
    """

    threshold_m: float
    confidence: float = 0.99
    max_iterations: int = 20_000
    batch: int = 64
    preview_points: int = 256
    lo_rounds: int = 2

    def __post_init__(self) -> None:
        if not (math.isfinite(self.threshold_m) and self.threshold_m > 0):
            raise FitError(f"RANSAC threshold must be a positive distance, got {self.threshold_m}")
        if not 0 < self.confidence < 1:
            raise FitError(f"RANSAC confidence must be in (0, 1), got {self.confidence}")
        if self.max_iterations < 1 or self.batch < 1 or self.preview_points < 1:
            raise FitError("RANSAC max_iterations, batch and preview_points must be ≥ 1")


@dataclass(frozen=True)
class RansacResult:
    """Best model found: parameters (P,), inlier mask (N,), MSAC cost, samples drawn."""

    params: FloatArray
    inliers: npt.NDArray[np.bool_]
    cost: float
    iterations: int


def required_iterations(inlier_ratio: float, sample_size: int, confidence: float) -> int:
    """Samples needed to draw one all-inlier sample with probability ``confidence``.

    ``k = log(1 − p) / log(1 − wˢ)``; 0 inliers gives ``sys.maxsize``-like ∞ (returned as a
    very large int), all inliers gives 1.
    """
    w = min(max(inlier_ratio, 0.0), 1.0)
    good = w**sample_size
    if good >= 1.0:
        return 1
    if good <= 0.0:
        return 2**62
    return max(1, math.ceil(math.log(1.0 - confidence) / math.log1p(-good)))


def msac_cost(residuals: FloatArray, threshold_m: float) -> FloatArray:
    """MSAC cost ``Σ min(e², t²)`` along the last axis (Torr & Zisserman 2000)."""
    return np.minimum(residuals * residuals, threshold_m * threshold_m).sum(axis=-1)


def model_costs(
    model: SacModel, params: FloatArray, idx: IntArray | None, threshold_m: float
) -> FloatArray:
    """(M,) MSAC costs of (M, P) hypotheses: the model's own pass if it has one, else
    :func:`msac_cost` of its residuals (the same sums)."""
    if isinstance(model, CostedSacModel):
        return model.costs(params, idx, threshold_m)
    return msac_cost(model.residuals(params, idx), threshold_m)


def support(residuals: FloatArray, threshold_m: float) -> tuple[int, int]:
    """(inliers, points in the band beside them): counts of ``|e| < t`` and ``t ≤ |e| < 2t``.

    The band is as wide as the inlier band, so on points with no surface near the model it
    holds about as many points as the inlier band would by chance (see :func:`chance_inliers`).
    """
    a = np.abs(np.asarray(residuals))
    return int(np.count_nonzero(a < threshold_m)), int(
        np.count_nonzero((a >= threshold_m) & (a < 2.0 * threshold_m))
    )


def chance_inliers(n_band: int, hypotheses: int) -> float:
    """Inliers the best of ``hypotheses`` random models collects from points with no surface.

    Why the support test needs it: RANSAC always returns *some* model. Near a model the
    density of shapeless points is smooth, so the band beside the threshold (``n_band``, as
    wide as the inlier band) estimates what one model collects by chance: λ = n_band + 1 (the
    1 keeps λ > 0 for an empty band). But the model returned is the best of M hypotheses, and
    the largest of M Poisson(λ) counts lies near ``λ + √(2 λ ln M) + ln M`` (its Chernoff
    bound): on 3,000 points of uniform noise at t = 5 mm the best plane holds 55–67 points
    against a band of 21–50, on 300 points 14–16 against 1–8 — ratios up to 16, which a plain
    ratio test cannot tell from a surface. A real surface whose noise is within t leaves the
    band nearly empty (Gaussian noise with t = 2σ: 95 % within, 4.5 % beside).

    Args:
        n_band: points with t ≤ |e| < 2t.
        hypotheses: models scored (RANSAC's samples drawn, M ≥ 1).
    """
    lam = n_band + 1.0
    log_m = math.log(max(hypotheses, 2))
    return lam + math.sqrt(2.0 * lam * log_m) + log_m


def sample_indices(rng: np.random.Generator, n: int, m: int, s: int) -> IntArray:
    """(m, s) random indices in [0, n), distinct within each row (needs n ≥ s)."""
    if n < s:
        raise FitError(f"cannot draw samples of {s} from {n} points")
    idx = rng.integers(0, n, size=(m, s))
    while True:
        srt = np.sort(idx, axis=1)
        dup = np.any(srt[:, 1:] == srt[:, :-1], axis=1)
        if not np.any(dup):
            return idx
        idx[dup] = rng.integers(0, n, size=(int(dup.sum()), s))


def _local_optimise(
    model: SacModel, params: FloatArray, cost: float, t: float, rounds: int, res: FloatArray
) -> tuple[FloatArray, float, FloatArray]:
    """LO-RANSAC: refit on the inliers while the MSAC cost falls; returns |residuals| too.

    ``cost`` and ``res`` are the MSAC cost and |residuals| of ``params``; a refit's cost comes
    from the residuals that the next round needs anyway (one pass over the points a round).
    """
    for _ in range(rounds):
        inl = np.flatnonzero(res < t)
        if len(inl) < model.sample_size:
            break
        new = model.refit(params, inl)
        if new is None:
            break
        new_res = np.abs(model.residuals(new[None], None)[0])
        new_cost = float(msac_cost(new_res, t))
        if not new_cost < cost:
            break
        params, cost, res = new, new_cost, new_res
    return params, cost, res


def run_msac(
    model: SacModel, n_points: int, options: RansacOptions, rng: np.random.Generator
) -> RansacResult:
    """Find the model with the lowest MSAC cost over ``n_points`` points.

    Raises:
        FitError: fewer points than the minimal sample, or no valid hypothesis at all.
    """
    s = model.sample_size
    if n_points < s:
        raise FitError(f"no {model.name} found: {n_points} points, need ≥ {s}")
    t = options.threshold_m
    preview = (
        None
        if n_points <= options.preview_points
        else np.sort(rng.choice(n_points, options.preview_points, replace=False))
    )
    best_params: FloatArray | None = None
    best_res = np.zeros(0)
    best_cost = math.inf
    needed = options.max_iterations
    drawn = 0
    while drawn < min(needed, options.max_iterations):
        m = min(options.batch, options.max_iterations - drawn)
        samples = sample_indices(rng, n_points, m, s)
        drawn += m
        params, ok = model.minimal(samples)
        if not np.any(ok):
            continue
        params = params[ok]
        pre_cost = model_costs(model, params, preview, t)
        cand = params[int(np.argmin(pre_cost))]
        if best_params is None:
            # The first candidate becomes the best whatever its cost: its residuals, which
            # LO needs, give the cost too (one pass over the points fewer).
            cand_res = np.abs(model.residuals(cand[None], None)[0])
            cand_cost = float(msac_cost(cand_res, t))
        else:
            cand_cost = float(model_costs(model, cand[None], None, t)[0])
            cand_res = None
        if cand_cost < best_cost:
            if cand_res is None:
                cand_res = np.abs(model.residuals(cand[None], None)[0])
            best_params, best_cost, best_res = _local_optimise(
                model, cand, cand_cost, t, options.lo_rounds, cand_res
            )
            n_in = int(np.count_nonzero(best_res < t))
            needed = required_iterations(n_in / n_points, s, options.confidence)
    if best_params is None:
        raise FitError(
            f"no {model.name} found: all {drawn} samples of {s} points were degenerate "
            "or outside the parameter limits"
        )
    return RansacResult(best_params, best_res < t, best_cost, drawn)
