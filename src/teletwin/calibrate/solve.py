"""Model-based image measurement end to end (Oyama §3.2, and beyond it).

1. Robust Marquardt solves from several starts — the nominal design values and draws from
   the parameters' prior sigma — keeping the smallest residual (Oyama §3.2 (6)).
2. Points whose normalised residual is improbable under the stated pixel sigma are flagged
   as probable mis-clicks.
3. A plain weighted least-squares polish on the remaining points gives the estimate; its
   covariance is ``s² (JᵀWJ)⁻¹`` with ``s² = E / (m − n)`` on the observable subspace, and
   the unobservable combinations are named (see :mod:`teletwin.calibrate.observability`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from teletwin.calibrate.correspondences import Correspondence
from teletwin.calibrate.lm import LMResult, levenberg_marquardt, numerical_jacobian
from teletwin.calibrate.model import MeasurementModel
from teletwin.calibrate.observability import Unobservable, analyse
from teletwin.errors import CalibrationError
from teletwin.scene import Scene

__all__ = [
    "CalibrationResult",
    "ParameterEstimate",
    "PointResidual",
    "StartOutcome",
    "calibrate",
]

FloatArray = npt.NDArray[np.float64]

# A 2-D residual normalised by its sigma has e² ~ χ²(2); P(e > 3.72) = 0.1 %.
_OUTLIER_E = 3.72
_MEDIAN_CHI2_2 = 2.0 * np.log(2.0)
_STEP = 1e-7  # finite-difference step, m or rad


@dataclass(frozen=True)
class ParameterEstimate:
    name: str
    unit: str
    nominal: float
    estimate: float
    sigma: float  # inf when unobservable


@dataclass(frozen=True)
class PointResidual:
    index: int
    camera: str
    feature: str
    pixel: tuple[float, float]
    residual_before_px: tuple[float, float]
    residual_after_px: tuple[float, float]
    normalised: float  # |residual after| / sigma_px
    outlier: bool


@dataclass(frozen=True)
class StartOutcome:
    x0: tuple[float, ...]
    cost: float
    converged: bool
    iterations: int


@dataclass(frozen=True)
class CalibrationResult:
    """What the solver found and what a user needs to trust it.

    ``rms_px_*`` is the root mean square of the 2-D pixel residual norm; "after" counts the
    points that were not flagged as mis-clicks.
    """

    parameters: tuple[ParameterEstimate, ...]
    rms_px_before: float
    rms_px_after: float
    points: tuple[PointResidual, ...]
    outliers: tuple[int, ...]
    unobservable: tuple[Unobservable, ...]
    converged: bool
    residual_scale: float
    covariance: FloatArray
    starts: tuple[StartOutcome, ...]
    evaluations: int

    @property
    def estimate(self) -> dict[str, float]:
        return {p.name: p.estimate for p in self.parameters}

    @property
    def sigma(self) -> dict[str, float]:
        return {p.name: p.sigma for p in self.parameters}

    def apply(self, scene: Scene) -> Scene:
        """The scene with the estimated parameters set."""
        return scene.with_values(self.estimate, where="calibration result")

    def to_json(self) -> dict[str, Any]:
        def num(v: float) -> float | None:
            return None if not np.isfinite(v) else float(v)

        return {
            "parameters": {
                p.name: {
                    "unit": p.unit,
                    "nominal": p.nominal,
                    "estimate": p.estimate,
                    "sigma": num(p.sigma),
                }
                for p in self.parameters
            },
            "rms_px_before": self.rms_px_before,
            "rms_px_after": self.rms_px_after,
            "points": [
                {
                    "index": r.index,
                    "camera": r.camera,
                    "feature": r.feature,
                    "pixel": list(r.pixel),
                    "residual_before_px": list(r.residual_before_px),
                    "residual_after_px": list(r.residual_after_px),
                    "normalised": r.normalised,
                    "outlier": r.outlier,
                }
                for r in self.points
            ],
            "outliers": list(self.outliers),
            "unobservable": [
                {"weights": u.weights, "singular_ratio": u.singular_ratio, "text": u.text}
                for u in self.unobservable
            ],
            "converged": self.converged,
            "residual_scale": self.residual_scale,
            "starts": [
                {"x0": list(s.x0), "cost": num(s.cost), "converged": s.converged}
                for s in self.starts
            ],
            "evaluations": self.evaluations,
        }


def _rms(res_px: FloatArray) -> float:
    return float(np.sqrt(np.mean(np.sum(res_px**2, axis=1)))) if len(res_px) else 0.0


def calibrate(
    scene: Scene,
    points: Sequence[Correspondence],
    estimate: Sequence[str],
    *,
    starts: int = 8,
    rng: np.random.Generator,
    start_spread: float = 1.0,
    robust: bool = True,
    x_init: npt.ArrayLike | None = None,
) -> CalibrationResult:
    """Estimate ``estimate`` from clicked ``points`` (weighted LM, several starts).

    Args:
        scene: the model whose parameters are estimated (the nominal design data).
        points: correspondences between real-image pixels and model features.
        estimate: parameter names (``lever.position.x`` …).
        starts: number of starts; the first is the nominal (or ``x_init``), the rest are
            drawn from N(nominal, (start_spread · prior sigma)²).
        rng: random generator for the starts.
        robust: flag and drop probable mis-clicks (Cauchy loss for the search).

    Raises:
        CalibrationError: bad input (see :class:`MeasurementModel`), or no start gave a
            finite residual.
    """
    if starts < 1:
        raise CalibrationError(f"starts must be ≥ 1, got {starts}")
    model = MeasurementModel(scene, points, estimate)
    n = len(model.names)
    step = np.full(n, _STEP)
    x_first = model.x0 if x_init is None else np.asarray(x_init, dtype=np.float64)
    inits = [x_first] + [
        x_first + rng.normal(0.0, start_spread * model.sigma_prior) for _ in range(starts - 1)
    ]
    loss = "cauchy" if robust else "linear"
    runs: list[LMResult] = []
    outcomes = []
    evals = 0
    for x0 in inits:
        res = levenberg_marquardt(model.whitened, x0, step=step, loss=loss, robust_scale=3.0)
        runs.append(res)
        evals += res.evaluations
        outcomes.append(StartOutcome(tuple(x0.tolist()), res.cost, res.converged, res.iterations))
    finite = [r for r in runs if np.isfinite(r.cost)]
    if not finite:
        raise CalibrationError("no start gave a finite residual; check the clicked points")
    best = min(finite, key=lambda r: r.cost)

    e = np.sqrt((best.residuals.reshape(-1, 2) ** 2).sum(axis=1))
    if robust:
        scale = max(1.0, float(np.sqrt(np.median(e**2) / _MEDIAN_CHI2_2)))
        inlier = e <= _OUTLIER_E * scale
        if 2 * int(inlier.sum()) < n:
            inlier = np.ones_like(inlier)
    else:
        inlier = np.ones(len(points), dtype=bool)
    mask = np.repeat(inlier, 2)

    def fun(x: FloatArray) -> FloatArray:
        return model.whitened(x)[mask]

    final = levenberg_marquardt(fun, best.x, step=step, loss="linear")
    evals += final.evaluations
    x = final.x
    r_in = fun(x)
    J = numerical_jacobian(fun, x, r_in, step=np.full(n, 1e-6), central=True)
    evals += 2 * n
    dof = r_in.size - n
    s = float(np.sqrt(np.sum(r_in**2) / dof)) if dof > 0 else 1.0
    cov = analyse(J, model.names, model.sigma_prior, residual_scale=s)

    before = model.residuals_px(model.x0)
    after = model.residuals_px(x)
    point_rows = tuple(
        PointResidual(
            index=i,
            camera=p.camera,
            feature=p.feature,
            pixel=p.pixel,
            residual_before_px=(float(before[i, 0]), float(before[i, 1])),
            residual_after_px=(float(after[i, 0]), float(after[i, 1])),
            normalised=float(np.linalg.norm(after[i]) / p.sigma_px),
            outlier=not bool(inlier[i]),
        )
        for i, p in enumerate(points)
    )
    params = tuple(
        ParameterEstimate(
            name=name,
            unit=model.unit(name),
            nominal=float(model.x0[j]),
            estimate=float(x[j]),
            sigma=float(cov.sigma[j]),
        )
        for j, name in enumerate(model.names)
    )
    return CalibrationResult(
        parameters=params,
        rms_px_before=_rms(before),
        rms_px_after=_rms(after[inlier]),
        points=point_rows,
        outliers=tuple(int(i) for i in np.flatnonzero(~inlier)),
        unobservable=cov.unobservable,
        converged=bool(final.converged and best.converged),
        residual_scale=s,
        covariance=cov.matrix,
        starts=tuple(outcomes),
        evaluations=evals,
    )
