"""The next best point: which feature, in which camera, would most reduce the largest σ.

The information the points give is ``Λ = JᵀWJ / s²`` (the inverse of the solver's
covariance on its observable part); the design data adds its prior ``D⁻²`` (D = prior σ),
so that an unobservable parameter has its prior σ instead of an infinite one and every
candidate can be compared. One more correspondence with the feature ``f`` in camera ``c``,
claimed at ``σ_c`` px, adds its two rows: ``Λ' = Λ + J_fcᵀ J_fc / σ_c²``. The target is the
parameter with the largest posterior σ relative to its prior; the candidate chosen is the
one whose ``Λ'`` gives it the smallest σ. Its expected information gain is
``½ log det(Λ') − ½ log det(Λ)`` nats (the entropy decrease of the Gaussian posterior).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from teletwin.calibrate.correspondences import Correspondence
from teletwin.calibrate.model import MeasurementModel
from teletwin.calibrate.solve import CalibrationResult
from teletwin.errors import CalibrationError
from teletwin.scene import Scene, visible_features

__all__ = ["NextBest", "next_best_point"]

FloatArray = npt.NDArray[np.float64]
# σ of the point to add when the result has none to take it from: a careful mouse click.
DEFAULT_SIGMA_PX = 1.0


@dataclass(frozen=True)
class NextBest:
    """The point to add next.

    Attributes:
        camera, feature: where to click (or what to make visible).
        pixel: (u, v) where the feature is drawn at the estimate, px.
        target: the parameter with the largest σ relative to its prior.
        sigma_before, sigma_after: the target's σ (with the prior) now and with the point.
        gain_nats: expected information gain of the point.
        unit: the target's unit (m or rad).
    """

    camera: str
    feature: str
    pixel: tuple[float, float]
    target: str
    sigma_before: float
    sigma_after: float
    gain_nats: float
    unit: str

    def text(self) -> str:
        k, u = (1e3, "mm") if self.unit == "m" else (np.degrees(1.0), "deg")
        return (
            f"next best point: {self.feature} in camera {self.camera} at "
            f"[{self.pixel[0]:.0f}, {self.pixel[1]:.0f}] — σ of {self.target} "
            f"{self.sigma_before * k:.3g} → {self.sigma_after * k:.3g} {u} "
            f"({self.gain_nats:.2f} nats)"
        )

    def to_json(self) -> dict[str, object]:
        return {
            "camera": self.camera,
            "feature": self.feature,
            "pixel": list(self.pixel),
            "target": self.target,
            "sigma_before": self.sigma_before,
            "sigma_after": self.sigma_after,
            "gain_nats": self.gain_nats,
        }


def _information(covariance: FloatArray) -> FloatArray:
    """``Λ = C⁺`` on the rows and columns of ``C`` that are finite, zero elsewhere."""
    c = np.asarray(covariance, dtype=np.float64)
    ok = np.all(np.isfinite(c), axis=1) & np.all(np.isfinite(c), axis=0)
    info = np.zeros_like(c)
    if np.any(ok):
        info[np.ix_(ok, ok)] = np.linalg.pinv(c[np.ix_(ok, ok)])
    return info


def _rows(model: MeasurementModel, x: FloatArray) -> FloatArray:
    """(2M, n) ∂(predicted pixel)/∂x by central differences (any parameter kind)."""
    n = x.size
    J = np.empty((2 * len(model.points), n))
    h = 1e-6
    for j in range(n):
        xp, xm = x.copy(), x.copy()
        xp[j] += h
        xm[j] -= h
        J[:, j] = (model.predict(xp) - model.predict(xm)).reshape(-1) / (2 * h)
    return J


def next_best_point(
    scene: Scene,
    points: Sequence[Correspondence],
    result: CalibrationResult,
    *,
    cameras: Sequence[str] | None = None,
    sigma_px: float | None = None,
) -> NextBest | None:
    """The candidate feature and camera that would most reduce the largest σ.

    Args:
        scene: the nominal scene the result was estimated on.
        points: the correspondences of the result (mis-clicks it flagged are left out).
        result: the calibration result (its parameter names, estimate, residual scale).
        cameras: cameras to consider (default: every camera of the scene).
        sigma_px: σ of the new point (default: the median of the points' σ, or
            ``DEFAULT_SIGMA_PX`` for a result without points).

    Returns:
        None when no visible feature changes any estimated parameter.

    Raises:
        CalibrationError: points and result do not belong together.
    """
    names = [p.name for p in result.parameters]
    if len(points) != len(result.points):
        raise CalibrationError(
            f"{len(points)} points but the result has {len(result.points)}; pass its points"
        )
    keep = [p for p, r in zip(points, result.points, strict=True) if not r.outlier]
    x = np.array([result.estimate[n] for n in names])
    prior = np.array([scene.parameters[n].sigma for n in names])
    if keep:
        model = MeasurementModel(scene, keep, names)
        s = max(result.residual_scale, 1e-9)
        Jw = _rows(model, x) / np.repeat(model.sigma_px, 2)[:, None]
        info = Jw.T @ Jw / s**2 + np.diag(1.0 / prior**2)
        point_sigma = float(np.median(model.sigma_px))
    else:
        # No points (an image-only fit, e.g. model edges): the result's covariance is the
        # images' information; a parameter in an unobservable combination adds none.
        info = _information(result.covariance) + np.diag(1.0 / prior**2)
        point_sigma = DEFAULT_SIGMA_PX
    cov = np.linalg.inv(info)
    rel = np.sqrt(np.diag(cov)) / prior
    target = int(np.argmax(rel))
    new_sigma = point_sigma if sigma_px is None else float(sigma_px)
    at_estimate = result.apply(scene)
    best: tuple[float, float, Correspondence] | None = None
    _, logdet0 = np.linalg.slogdet(info)
    for cam in cameras if cameras is not None else sorted(scene.cameras):
        camera = at_estimate.camera(cam)
        seen = visible_features(at_estimate.features(), camera, margin_px=4.0)
        if not seen:
            continue
        pix = camera.project(np.stack([f.p_world for f in seen])).pixels
        cands = [
            Correspondence(cam, f.name, (float(uv[0]), float(uv[1])), new_sigma)
            for f, uv in zip(seen, pix, strict=True)
        ]
        try:
            cm = MeasurementModel(scene, cands, names)
        except CalibrationError:
            continue
        Jc = _rows(cm, x).reshape(len(cands), 2, -1) / new_sigma
        for k, c in enumerate(cands):
            if not np.any(Jc[k]):
                continue
            info_c = info + Jc[k].T @ Jc[k]
            sig = float(np.sqrt(np.linalg.inv(info_c)[target, target]))
            gain = 0.5 * float(np.linalg.slogdet(info_c)[1] - logdet0)
            if best is None or (sig, -gain) < (best[0], -best[1]):
                best = (sig, gain, c)
    if best is None:
        return None
    sig, gain, c = best
    return NextBest(
        camera=c.camera,
        feature=c.feature,
        pixel=c.pixel,
        target=names[target],
        sigma_before=float(np.sqrt(cov[target, target])),
        sigma_after=sig,
        gain_nats=gain,
        unit=scene.parameters[names[target]].unit,
    )
