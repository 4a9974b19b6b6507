"""Smoke as atmospheric scattering on a rendered image, using its depth (DESIGN §8).

Koschmieder's model: a pixel seeing a surface of radiance J at range d through smoke of
extinction β, lit by airlight A, shows::

    I = J e^(−β d) + A (1 − e^(−β d))

The RGB-D sensor's infrared pattern crosses the smoke twice, so a depth pixel survives with
probability ``e^(−2 β d)`` (drop-outs grow with density and range).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from teletwin.camera import Intrinsics
from teletwin.errors import SimError

__all__ = [
    "AIRLIGHT_RGB",
    "THICK_SMOKE_BETA_PER_M",
    "apply_smoke",
    "depth_survival",
    "range_from_depth",
]

AIRLIGHT_RGB = (0.78, 0.78, 0.76)
"""Colour of the lit smoke, 0–1."""
THICK_SMOKE_BETA_PER_M = 5.0
"""The missions' "thick smoke" density, 1/m: e^(−β d) < 1 % beyond 1 m."""

FloatArray = npt.NDArray[np.float64]


def range_from_depth(depth_m: npt.ArrayLike, intrinsics: Intrinsics) -> FloatArray:
    """Camera-z depth (H, W) → distance along each pixel's ray (H, W), metres."""
    z = np.asarray(depth_m, dtype=np.float64)
    h, w = z.shape
    u = (np.arange(w) - intrinsics.cx) / intrinsics.fx
    v = (np.arange(h) - intrinsics.cy) / intrinsics.fy
    return z * np.sqrt(1.0 + u[None, :] ** 2 + v[:, None] ** 2)


def _check_beta(beta_per_m: float) -> None:
    if not (np.isfinite(beta_per_m) and beta_per_m >= 0):
        raise SimError(f"smoke density beta must be a finite number >= 0 per m, got {beta_per_m}")


def apply_smoke(
    rgb: npt.NDArray[np.uint8],
    range_m: npt.ArrayLike,
    beta_per_m: float,
    *,
    airlight_rgb: tuple[float, float, float] = AIRLIGHT_RGB,
) -> npt.NDArray[np.uint8]:
    """Scatter ``rgb`` (H, W, 3) uint8 with smoke of density β (1/m) at ranges (H, W) m.

    Pixels with no surface (range 0 or not finite, the background) see pure airlight.

    Raises:
        SimError: β is negative or not finite, or the shapes disagree.
    """
    _check_beta(beta_per_m)
    d = np.asarray(range_m, dtype=np.float64)
    if rgb.shape[:2] != d.shape or rgb.ndim != 3:
        raise SimError(f"apply_smoke: rgb {rgb.shape} and range {d.shape} do not match")
    if beta_per_m == 0.0:
        return rgb.copy()
    d = np.where(np.isfinite(d) & (d > 0), d, np.inf)
    t = np.exp(-beta_per_m * d)[..., None]  # transmission
    airlight = 255.0 * np.asarray(airlight_rgb, dtype=np.float64)
    out = rgb.astype(np.float64) * t + airlight * (1.0 - t)
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def depth_survival(range_m: npt.ArrayLike, beta_per_m: float) -> FloatArray:
    """Probability (H, W) that a depth pixel returns through smoke: ``e^(−2 β d)``."""
    _check_beta(beta_per_m)
    d = np.asarray(range_m, dtype=np.float64)
    return np.exp(-2.0 * beta_per_m * np.where(np.isfinite(d), d, np.inf))
