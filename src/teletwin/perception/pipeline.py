"""The whole RGB-D pipeline on one frame, with per-stage timings (Zhu §3).

hue mask (HSL, eqs. 1–4) → bilateral filter on depth (over the mask's box only, same result
there as on the whole image) → organised cloud → radius outlier removal → MSAC sphere on the
filtered points → ray-aligned σ_z-weighted refinement on the unfiltered depth of the inlier
pixels → ball in the world frame. The filter helps the search; the final fit uses raw depth
because smoothing correlates the noise and flattens the cap (biasing the radius large).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from teletwin.camera import Intrinsics
from teletwin.errors import FitError, PerceptionError
from teletwin.geometry import SE3
from teletwin.perception.bilateral import bilateral_depth_roi
from teletwin.perception.cloud import Cloud, depth_to_cloud
from teletwin.perception.fit import fit_sphere
from teletwin.perception.hue import hue_mask
from teletwin.perception.outliers import radius_outlier_mask
from teletwin.perception.reconstruct import BallEstimate, ball_estimate
from teletwin.perception.results import SphereFit
from teletwin.perception.sphere import NoiseModel

__all__ = ["BallPipelineOptions", "PerceptionResult", "ball_from_mask", "perceive_ball"]

Clock = Callable[[], float]


@dataclass(frozen=True)
class BallPipelineOptions:
    """Settings of :func:`perceive_ball`; the defaults suit a red 35 mm ball at 0.5–2 m.

    Attributes:
        hue_deg: hue range (lo, hi), degrees; lo > hi wraps through 0°.
        min_saturation: HSL saturation floor.
        lightness: HSL lightness range.
        bilateral_diameter_px, bilateral_sigma_depth_m, bilateral_sigma_space_px: depth filter.
        outlier_radius_m, outlier_min_neighbours: radius outlier removal (r, k).
        threshold_m: RANSAC inlier distance, metres.
        radius_min_m, radius_max_m: sphere radius limits, metres.
        confidence: RANSAC confidence.
        noise: refinement noise model.
    """

    hue_deg: tuple[float, float] = (340.0, 20.0)
    min_saturation: float = 0.5
    lightness: tuple[float, float] = (0.1, 0.9)
    bilateral_diameter_px: int = 5
    bilateral_sigma_depth_m: float = 0.01
    bilateral_sigma_space_px: float = 2.0
    outlier_radius_m: float = 0.01
    outlier_min_neighbours: int = 8
    threshold_m: float = 0.005
    radius_min_m: float = 0.01
    radius_max_m: float = 0.2
    confidence: float = 0.99
    noise: NoiseModel = "kinect-v1"


@dataclass(frozen=True, eq=False)
class PerceptionResult:
    """What the pipeline found in one frame.

    Attributes:
        fit: the sphere in the sensor frame, or None when none was found.
        ball: the ball in the world frame (None without a fit or without a pose).
        failure: why nothing was found (the FitError message), or None.
        n_selected: points that passed the hue filter with valid depth.
        n_kept: points left after radius outlier removal.
        timings_s: seconds per stage, in pipeline order.
    """

    fit: SphereFit | None
    ball: BallEstimate | None
    failure: str | None
    n_selected: int
    n_kept: int
    timings_s: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict[str, object]:
        out: dict[str, object] = {
            "found": self.fit is not None,
            "n_selected": self.n_selected,
            "n_kept": self.n_kept,
            "timings_ms": {k: round(v * 1e3, 3) for k, v in self.timings_s.items()},
        }
        if self.fit is not None:
            out["sphere_sensor"] = self.fit.to_dict()
        if self.ball is not None:
            out["ball_world"] = {
                "center": [float(v) for v in self.ball.center_world_m],
                "radius": self.ball.radius_m,
                "sigma": {
                    "center": [float(v) for v in self.ball.center_sigma_world_m],
                    "radius": self.ball.radius_sigma_m,
                },
            }
        if self.failure is not None:
            out["failure"] = self.failure
        return out


def ball_from_mask(
    depth_m: npt.ArrayLike,
    intrinsics: Intrinsics,
    mask: npt.ArrayLike,
    *,
    rng: np.random.Generator,
    options: BallPipelineOptions = BallPipelineOptions(),
    T_world_sensor: SE3 | None = None,
    clock: Clock = time.perf_counter,
    timings_s: dict[str, float] | None = None,
) -> PerceptionResult:
    """The pipeline after colour selection: filter, cloud, outliers, sphere, ball.

    Args:
        depth_m: (H, W) depth, metres, 0 = invalid.
        intrinsics: the (registered) depth camera.
        mask: (H, W) bool, the pixels selected by colour (or any other means).
        rng: random generator for RANSAC.
        options: pipeline settings.
        T_world_sensor: sensor pose; when given the result carries the ball in the world.
        clock: time source for the stage timings (seconds).
        timings_s: timings of earlier stages to extend.

    Returns:
        The result; a failure to find a sphere is reported in it, not raised.

    Raises:
        PerceptionError: malformed inputs (shapes, sizes).
    """
    o = options
    times = dict(timings_s or {})
    t0 = clock()
    m = np.asarray(mask, dtype=bool)
    filtered = bilateral_depth_roi(
        depth_m,
        m,
        diameter_px=o.bilateral_diameter_px,
        sigma_depth_m=o.bilateral_sigma_depth_m,
        sigma_space_px=o.bilateral_sigma_space_px,
    )
    t1 = clock()
    times["bilateral"] = t1 - t0
    cloud = depth_to_cloud(filtered, intrinsics, mask=m)
    assert cloud.rows is not None and cloud.cols is not None
    raw = np.asarray(depth_m, dtype=np.float32)[cloud.rows, cloud.cols].astype(np.float64)
    t2 = clock()
    times["cloud"] = t2 - t1
    keep = radius_outlier_mask(
        cloud, radius_m=o.outlier_radius_m, min_neighbours=o.outlier_min_neighbours
    )
    kept = cloud.select(keep)
    t3 = clock()
    times["outliers"] = t3 - t2
    raw_kept = raw[keep]
    fit: SphereFit | None = None
    failure: str | None = None
    try:
        ok = np.isfinite(raw_kept) & (raw_kept > 0)
        if not np.all(ok):  # filtered depth exists where raw does, but stay defensive
            kept, raw_kept = kept.select(ok), raw_kept[ok]
        scale = raw_kept / kept.points[:, 2]
        refine = Cloud(points=kept.points * scale[:, None], sigma_z_m=kept.sigma_z_m)
        fit = fit_sphere(
            kept,
            threshold_m=o.threshold_m,
            rng=rng,
            radius_min_m=o.radius_min_m,
            radius_max_m=o.radius_max_m,
            confidence=o.confidence,
            noise=o.noise,
            refine_cloud=refine,
        )
    except FitError as exc:
        failure = str(exc)
    t4 = clock()
    times["sphere"] = t4 - t3
    ball = None if fit is None or T_world_sensor is None else ball_estimate(fit, T_world_sensor)
    times["total"] = sum(v for k, v in times.items() if k != "total")
    return PerceptionResult(fit, ball, failure, len(cloud), len(kept), times)


def perceive_ball(
    rgb: npt.ArrayLike,
    depth_m: npt.ArrayLike,
    intrinsics: Intrinsics,
    *,
    rng: np.random.Generator,
    options: BallPipelineOptions = BallPipelineOptions(),
    T_world_sensor: SE3 | None = None,
    clock: Clock = time.perf_counter,
) -> PerceptionResult:
    """Run the whole pipeline on one registered RGB-D frame.

    Args:
        rgb: (H, W, 3) uint8 colour image registered to the depth image.
        depth_m: (H, W) float depth, metres, 0 = invalid.
        intrinsics: the depth camera (its size must match the images).
        rng: random generator for RANSAC.
        options: pipeline settings.
        T_world_sensor: sensor pose, for the ball in the world frame.
        clock: time source for the stage timings.

    Returns:
        The result with per-stage timings; a frame without a ball gives a result whose
        ``failure`` says why.

    Raises:
        PerceptionError: the images do not match each other or the intrinsics.
    """
    c = np.asarray(rgb)
    d = np.asarray(depth_m)
    if c.ndim != 3 or c.shape[2] != 3 or c.shape[:2] != d.shape:
        raise PerceptionError(
            f"rgb must be (H, W, 3) matching depth (H, W); got rgb {c.shape}, depth {d.shape}"
        )
    t0 = clock()
    mask = hue_mask(
        c,
        hue_deg=options.hue_deg,
        min_saturation=options.min_saturation,
        lightness=options.lightness,
    )
    times = {"hue": clock() - t0}
    return ball_from_mask(
        d,
        intrinsics,
        mask,
        rng=rng,
        options=options,
        T_world_sensor=T_world_sensor,
        clock=clock,
        timings_s=times,
    )
