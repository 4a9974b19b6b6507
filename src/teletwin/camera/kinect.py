"""Kinect v1 depth-noise model, as pure numpy functions.

Axial noise after Nguyen, Izadi and Lovell (2012), *Modeling Kinect sensor noise for improved
3D reconstruction and tracking*::

    σ_z(z) = 0.0012 + 0.0019 (z − 0.4)²   [m]

The sensor measures disparity ``d = f b / z`` (px) and reports it in steps of ``1/8`` px, so
the depth step grows as ``Δz = z² · step / (f b)``. :func:`add_kinect_noise` simulates both in
disparity units: Gaussian disparity noise sized so that the depth noise is σ_z, then
quantisation, then back to depth. Invalid depth is 0 (never NaN), as in the Kinect driver.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from teletwin.errors import CameraError

__all__ = [
    "KINECT_V1_BASELINE_M",
    "KINECT_V1_FOCAL_PX",
    "KINECT_V1_SUBPIXEL",
    "add_kinect_noise",
    "quantisation_step_m",
    "sigma_z_m",
    "sigma_z_total_m",
]

KINECT_V1_FOCAL_PX = 580.0
"""Focal length of the Kinect v1 IR camera, px."""
KINECT_V1_BASELINE_M = 0.075
"""Baseline between the Kinect v1 IR projector and IR camera, m."""
KINECT_V1_SUBPIXEL = 1.0 / 8.0
"""Disparity resolution of the Kinect v1, px."""

FloatArray = npt.NDArray[np.float64]


def sigma_z_m(z_m: npt.ArrayLike) -> FloatArray:
    """Axial (depth) noise σ_z of a Kinect v1 at depth z, without quantisation.

    Args:
        z_m: depth(s) along the optical axis, metres, any shape.

    Returns:
        σ_z in metres, same shape, float64 (Nguyen et al. 2012, eq. for axial noise).
    """
    z = np.asarray(z_m, dtype=np.float64)
    return 0.0012 + 0.0019 * (z - 0.4) ** 2


def quantisation_step_m(
    z_m: npt.ArrayLike,
    *,
    focal_px: float = KINECT_V1_FOCAL_PX,
    baseline_m: float = KINECT_V1_BASELINE_M,
    subpixel: float = KINECT_V1_SUBPIXEL,
) -> FloatArray:
    """Depth step of one disparity step at depth z: ``Δz = z² · subpixel / (f b)``, metres."""
    z = np.asarray(z_m, dtype=np.float64)
    return z * z * subpixel / (focal_px * baseline_m)


def sigma_z_total_m(
    z_m: npt.ArrayLike,
    *,
    focal_px: float = KINECT_V1_FOCAL_PX,
    baseline_m: float = KINECT_V1_BASELINE_M,
    subpixel: float = KINECT_V1_SUBPIXEL,
) -> FloatArray:
    """σ_z including quantisation: ``sqrt(σ_z² + Δz²/12)``, metres (the refinement's weight)."""
    step = quantisation_step_m(z_m, focal_px=focal_px, baseline_m=baseline_m, subpixel=subpixel)
    return np.sqrt(sigma_z_m(z_m) ** 2 + step * step / 12.0)


def add_kinect_noise(
    depth_m: npt.ArrayLike,
    rng: np.random.Generator,
    *,
    focal_px: float = KINECT_V1_FOCAL_PX,
    baseline_m: float = KINECT_V1_BASELINE_M,
    subpixel: float = KINECT_V1_SUBPIXEL,
    min_m: float = 0.5,
    max_m: float = 4.0,
) -> npt.NDArray[np.float32]:
    """Turn a true depth image into what a Kinect v1 would report.

    Per valid pixel: ``d = f b / z``; ``d' = d + N(0, σ_d)`` with ``σ_d = σ_z(z) f b / z²``
    (so that the depth noise is σ_z to first order); ``d'`` is rounded to a multiple of
    ``subpixel``; ``z' = f b / d'``. Pixels whose true or noisy depth falls outside
    ``[min_m, max_m]`` (and pixels that were 0 or not finite) become 0.

    Args:
        depth_m: (H, W) true depth along the optical axis, metres; 0 or non-finite = no return.
        rng: random generator (the only source of randomness).
        focal_px, baseline_m, subpixel: sensor constants (Kinect v1 by default).
        min_m, max_m: working range of the sensor, metres.

    Returns:
        (H, W) float32 depth in metres, 0 where invalid.

    Raises:
        CameraError: ``depth_m`` is not 2-D, or a constant is not positive.
    """
    z = np.asarray(depth_m, dtype=np.float64)
    if z.ndim != 2:
        raise CameraError(f"add_kinect_noise: depth must be (H, W), got shape {z.shape}")
    if min(focal_px, baseline_m, subpixel) <= 0 or not 0 <= min_m < max_m:
        raise CameraError(
            "add_kinect_noise: need focal_px, baseline_m, subpixel > 0 and 0 <= min_m < max_m, "
            f"got {focal_px}, {baseline_m}, {subpixel}, {min_m}, {max_m}"
        )
    fb = focal_px * baseline_m
    valid = np.isfinite(z) & (z >= min_m) & (z <= max_m)
    zv = z[valid]
    disparity = fb / zv
    sigma_d = sigma_z_m(zv) * fb / (zv * zv)
    noisy = disparity + sigma_d * rng.standard_normal(zv.shape)
    quantised = np.round(noisy / subpixel) * subpixel
    out = np.zeros(z.shape, dtype=np.float32)
    with np.errstate(divide="ignore"):
        zq = np.where(quantised > 0, fb / np.maximum(quantised, 1e-12), 0.0)
    zq = np.where((zq >= min_m) & (zq <= max_m), zq, 0.0)
    out[valid] = zq.astype(np.float32)
    return out
