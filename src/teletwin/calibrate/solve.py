"""Model-based image measurement end to end (Oyama §3.2, and beyond it).

1. Robust Marquardt solves from several starts — the nominal design values and draws from
   the parameters' prior sigma — keeping the smallest residual (Oyama §3.2 (6)).
2. Points whose normalised residual is improbable under the stated pixel sigma are flagged
   as probable mis-clicks.
3. A plain weighted least-squares polish on the remaining points gives the estimate; its
   covariance is ``s² (JᵀWJ)⁻¹`` with ``s² = E / (m − n)`` on the observable subspace, and
   the unobservable combinations are named (see :mod:`teletwin.calibrate.observability`).
4. Along an unobservable combination the points say nothing, so the estimate is moved back
   to the design values there: of all estimates that fit the points equally, the one
   nearest the nominal in prior-sigma units (an unobserved parameter keeps its nominal
   value instead of wherever a random start left it).
5. The estimate is judged against the design data: a parameter more than
   :data:`PRIOR_LIMIT_SIGMA` prior sigma from its nominal value is ``outside_prior`` (the
   clicks or the prior are wrong: under the prior that happens with probability 6e-7), and
   one the points determine no better than the design data (posterior sigma ≥ prior sigma,
   or infinite) is ``undetermined``. Either makes the result not :attr:`trusted`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from teletwin.calibrate.correspondences import Correspondence
from teletwin.calibrate.lm import (
    LMResult,
    levenberg_marquardt,
    levenberg_marquardt_poses,
    numerical_jacobian,
)
from teletwin.calibrate.model import MeasurementModel
from teletwin.calibrate.observability import Covariance, Unobservable, analyse
from teletwin.errors import CalibrationError
from teletwin.scene import Scene

__all__ = [
    "MAX_RESIDUAL_SCALE",
    "MAX_STARTS",
    "PRIOR_LIMIT_SIGMA",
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
_STEP_Z = 1e-5  # the same in prior-sigma units (sigma ~ 0.01 m or rad)

PRIOR_LIMIT_SIGMA = 5.0
# One LM iteration moves a parameter by at most this many prior sigma: a fit that runs off
# along a degenerate valley stops at a finite, judgeable estimate (no good fit needs more
# than a few prior sigma in all).
_MAX_STEP_PRIOR_SIGMA = 100.0
# s² = E / (m − n) ~ χ²(m − n) / (m − n) when the stated pixel sigma is right; s > 3 has
# probability < 1e-6 for m − n ≥ 4: the model does not fit the clicks, or sigma_px is wrong.
MAX_RESIDUAL_SCALE = 3.0
# Each start is one robust LM run (a 4-parameter lever: ≈ 0.05 ms compiled when only poses are
# estimated, ≈ 1 ms in Python with shapes or camera mounts); 100 starts from the prior find a
# basin holding 5 % of its mass with probability 1 − 0.95¹⁰⁰ > 99 %.
MAX_STARTS = 100

Status = Literal["ok", "outside_prior", "undetermined"]


@dataclass(frozen=True)
class ParameterEstimate:
    """One estimated parameter, in its unit (m or rad).

    Attributes:
        sigma: posterior sigma, ``inf`` when unobservable.
        prior_sigma: the design data's sigma (the scene file's).
        status: ``"ok"``, ``"outside_prior"`` (more than :data:`PRIOR_LIMIT_SIGMA` prior
            sigma from nominal) or ``"undetermined"`` (posterior sigma ≥ prior sigma).
        why: the status in words, empty when ok.
    """

    name: str
    unit: str
    nominal: float
    estimate: float
    sigma: float
    prior_sigma: float = np.inf
    status: Status = "ok"
    why: str = ""

    @property
    def prior_z(self) -> float:
        """(estimate − nominal) / prior sigma."""
        return (self.estimate - self.nominal) / self.prior_sigma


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
    solver: str = ""

    @property
    def problems(self) -> tuple[str, ...]:
        """Why the result is not to be trusted, one line each; empty when it is."""
        out = [p.why for p in self.parameters if p.status != "ok"]
        if not self.converged:
            out.append(f"the solver did not converge ({self.solver})")
        if self.residual_scale > MAX_RESIDUAL_SCALE:
            out.append(
                f"the kept points lie {self.residual_scale:.3g}× their stated sigma_px from the "
                f"fitted model (limit {MAX_RESIDUAL_SCALE:g}×): a wrong model, wrong clicks or "
                "a too small sigma_px"
            )
        return tuple(out)

    @property
    def trusted(self) -> bool:
        """Converged, the points fit, and every parameter determined and within its prior."""
        return not self.problems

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
        """The result in full, JSON-able (non-finite numbers as None); :meth:`from_json`
        reads it back (``trusted`` and ``problems`` are derived, written for readers)."""

        def num(v: float) -> float | None:
            return None if not np.isfinite(v) else float(v)

        return {
            "parameters": {
                p.name: {
                    "unit": p.unit,
                    "nominal": p.nominal,
                    "estimate": p.estimate,
                    "sigma": num(p.sigma),
                    "prior_sigma": num(p.prior_sigma),
                    "status": p.status,
                    "why": p.why,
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
            "trusted": self.trusted,
            "problems": list(self.problems),
            "residual_scale": self.residual_scale,
            "covariance": [[num(v) for v in row] for row in np.asarray(self.covariance)],
            "starts": [
                {
                    "x0": list(s.x0),
                    "cost": num(s.cost),
                    "converged": s.converged,
                    "iterations": s.iterations,
                }
                for s in self.starts
            ],
            "evaluations": self.evaluations,
            "solver": self.solver,
        }

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> CalibrationResult:
        """The result :meth:`to_json` wrote (a recording's ``/calibration``, a
        ``calibration.json``). Files written before the covariance, the starts' iterations,
        the parameters' ``why`` and the solver were saved read with NaN, 0 and "" there.

        Raises:
            CalibrationError: ``data`` is not such a result (which key, which value).
        """

        def num(v: Any) -> float:
            return np.nan if v is None else float(v)

        def inf(v: Any) -> float:
            return np.inf if v is None else float(v)

        try:
            params = tuple(
                ParameterEstimate(
                    name=str(name),
                    unit=str(p["unit"]),
                    nominal=float(p["nominal"]),
                    estimate=float(p["estimate"]),
                    sigma=inf(p["sigma"]),
                    prior_sigma=inf(p["prior_sigma"]),
                    status=_status(p["status"]),
                    why=str(p.get("why", "")),
                )
                for name, p in dict(data["parameters"]).items()
            )
            n = len(params)
            cov = data.get("covariance")
            return cls(
                parameters=params,
                rms_px_before=float(data["rms_px_before"]),
                rms_px_after=float(data["rms_px_after"]),
                points=tuple(
                    PointResidual(
                        index=int(r["index"]),
                        camera=str(r["camera"]),
                        feature=str(r["feature"]),
                        pixel=_pair(r["pixel"]),
                        residual_before_px=_pair(r["residual_before_px"]),
                        residual_after_px=_pair(r["residual_after_px"]),
                        normalised=float(r["normalised"]),
                        outlier=bool(r["outlier"]),
                    )
                    for r in data["points"]
                ),
                outliers=tuple(int(i) for i in data["outliers"]),
                unobservable=tuple(
                    Unobservable(
                        weights={str(k): float(v) for k, v in dict(u["weights"]).items()},
                        singular_ratio=float(u["singular_ratio"]),
                        text=str(u["text"]),
                    )
                    for u in data["unobservable"]
                ),
                converged=bool(data["converged"]),
                residual_scale=float(data["residual_scale"]),
                covariance=(
                    np.full((n, n), np.nan)
                    if cov is None
                    else np.array([[num(v) for v in row] for row in cov], dtype=float).reshape(n, n)
                ),
                starts=tuple(
                    StartOutcome(
                        x0=tuple(float(v) for v in s["x0"]),
                        cost=num(s["cost"]),
                        converged=bool(s["converged"]),
                        iterations=int(s.get("iterations", 0)),
                    )
                    for s in data["starts"]
                ),
                evaluations=int(data["evaluations"]),
                solver=str(data.get("solver", "")),
            )
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise CalibrationError(
                f"not a calibration result as CalibrationResult.to_json() writes it: "
                f"{type(exc).__name__}: {exc}"
            ) from exc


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
    if not 1 <= starts <= MAX_STARTS:
        raise CalibrationError(f"starts must be from 1 to {MAX_STARTS}, got {starts}")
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
    # Pose-only (the common case): the same LM compiled, ~25 × faster per start.
    problem = model.pose_problem()
    max_step = _MAX_STEP_PRIOR_SIGMA * model.sigma_prior
    for x0 in inits:
        if problem is not None:
            res = levenberg_marquardt_poses(
                problem, x0, step=step, loss=loss, robust_scale=3.0, max_step=max_step
            )
        else:
            res = levenberg_marquardt(
                model.whitened,
                x0,
                step=step,
                loss=loss,
                robust_scale=3.0,
                jacobian=model.jacobian,
                max_step=max_step,
            )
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

    def jac(x: FloatArray) -> FloatArray:
        return model.jacobian(x)[mask]

    if problem is not None:
        final = levenberg_marquardt_poses(problem.rows(inlier), best.x, step=step, loss="linear")
    else:
        final = levenberg_marquardt(fun, best.x, step=step, loss="linear", jacobian=jac)
    evals += final.evaluations
    x, converged, solver = final.x, bool(final.converged and best.converged), final.reason
    cov, s, evals_cov = _covariance(fun, x, model, jac)
    evals += evals_cov
    if cov.unobservable:
        held = _hold_unobservable(fun, x, model.x0, model.sigma_prior, cov.basis, jac)
        if held is not None:
            evals += held.evaluations
            x = model.x0 + model.sigma_prior * (cov.basis @ held.x)
            converged = converged and held.converged
            solver = held.reason
            cov, s, evals_cov = _covariance(fun, x, model, jac)
            evals += evals_cov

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
        _judge(
            ParameterEstimate(
                name=name,
                unit=model.unit(name),
                nominal=float(model.x0[j]),
                estimate=float(x[j]),
                sigma=float(cov.sigma[j]),
                prior_sigma=float(model.sigma_prior[j]),
            )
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
        converged=converged,
        residual_scale=s,
        covariance=cov.matrix,
        starts=tuple(outcomes),
        evaluations=evals,
        solver=solver,
    )


def _covariance(
    fun: Any, x: FloatArray, model: MeasurementModel, jac: Any = None
) -> tuple[Covariance, float, int]:
    """Covariance at ``x``, the residual scale s, and the residual evaluations used."""
    n = x.size
    r_in = fun(x)
    if jac is not None:
        J = jac(x)
    else:
        J = numerical_jacobian(fun, x, r_in, step=np.full(n, 1e-6), central=True)
    dof = r_in.size - n
    s = float(np.sqrt(np.sum(r_in**2) / dof)) if dof > 0 else 1.0
    return analyse(J, model.names, model.sigma_prior, residual_scale=s), s, 1 + 2 * n


def _hold_unobservable(
    fun: Any,
    x: FloatArray,
    x0: FloatArray,
    sigma_prior: FloatArray,
    basis: FloatArray,
    jac: Any = None,
) -> LMResult | None:
    """Least squares over ``x0 + sigma_prior · (basis @ z)`` from the projection of ``x``.

    Moving along an unobservable direction changes no clicked point, so the estimate
    nearest the design values (in prior-sigma units) among the equally good ones lies in
    the observable subspace through ``x0``. None when nothing is observable (x = x0).
    """
    if basis.shape[1] == 0:
        return None
    z0 = basis.T @ ((x - x0) / sigma_prior)

    def fun_z(z: FloatArray) -> FloatArray:
        return fun(x0 + sigma_prior * (basis @ z))

    def jac_z(z: FloatArray) -> FloatArray:
        return jac(x0 + sigma_prior * (basis @ z)) @ (sigma_prior[:, None] * basis)

    return levenberg_marquardt(
        fun_z,
        z0,
        step=np.full(z0.size, _STEP_Z),
        loss="linear",
        jacobian=None if jac is None else jac_z,
    )


def _in_units(value: float, unit: str) -> str:
    return f"{value * 1e3:.3g} mm" if unit == "m" else f"{np.degrees(value):.3g}°"


def _judge(p: ParameterEstimate) -> ParameterEstimate:
    """``p`` with its status: within its prior, and determined by the points?"""
    if not np.isfinite(p.sigma):
        why = f"{p.name}: the clicked points cannot determine it (unobservable); kept at nominal"
        return replace(p, status="undetermined", why=why)
    z = p.prior_z
    if not abs(z) <= PRIOR_LIMIT_SIGMA:
        why = (
            f"{p.name}: the estimate is {_in_units(p.estimate - p.nominal, p.unit)} from "
            f"nominal, {abs(z):.3g} prior sigma ({_in_units(p.prior_sigma, p.unit)}); more "
            f"than {PRIOR_LIMIT_SIGMA:g} sigma means wrong clicks or a wrong prior"
        )
        return replace(p, status="outside_prior", why=why)
    if p.sigma >= p.prior_sigma:
        why = (
            f"{p.name}: the clicked points determine it no better than the design data "
            f"(sigma {_in_units(p.sigma, p.unit)} ≥ prior {_in_units(p.prior_sigma, p.unit)})"
        )
        return replace(p, status="undetermined", why=why)
    return p


def _pair(v: Any) -> tuple[float, float]:
    x, y = v
    return (float(x), float(y))


def _status(v: Any) -> Status:
    if v not in ("ok", "outside_prior", "undetermined"):
        raise ValueError(f"a parameter's status is ok, outside_prior or undetermined, not {v!r}")
    return v
