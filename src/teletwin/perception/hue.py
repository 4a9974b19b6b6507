"""HSL colour segmentation (Zhu §3.3, eqs. 1–4), vectorised.

With r, g, b ∈ [0, 1]::

    max = max{r, g, b},  min = min{r, g, b}                                   (Zhu eq. 1)
    h = 0                                   if max = min
        60 (g − b)/(max − min) + 0          if max = r and g ≥ b
        60 (g − b)/(max − min) + 360        if max = r and g < b
        60 (b − r)/(max − min) + 120        if max = g
        60 (r − g)/(max − min) + 240        if max = b                         (Zhu eq. 2)
    l = (max + min) / 2                                                        (Zhu eq. 3)
    s = 0 if l = 0 or max = min;  (max − min)/(2l) if l ≤ ½;  (max − min)/(2 − 2l) if l > ½
                                                                               (Zhu eq. 4)

h ∈ [0°, 360°); a hue range ``(lo, hi)`` with ``lo > hi`` wraps through 0°/360° (red).
"""

from __future__ import annotations

import cv2
import numpy as np
import numpy.typing as npt

from teletwin.errors import PerceptionError

__all__ = ["hue_in_range", "hue_mask", "rgb_to_hsl"]

F32 = npt.NDArray[np.float32]


def _as_unit_rgb(rgb: npt.ArrayLike) -> F32:
    a = np.asarray(rgb)
    if a.shape[-1:] != (3,):
        raise PerceptionError(f"rgb must have a last axis of 3 (r, g, b), got shape {a.shape}")
    if a.dtype == np.uint8:
        return a.astype(np.float32) / np.float32(255.0)
    f = a.astype(np.float32)
    if not np.all(np.isfinite(f)) or f.min(initial=0.0) < 0 or f.max(initial=0.0) > 1:
        raise PerceptionError("float rgb must be finite and within [0, 1]")
    return f


def _hue_deg(r: F32, g: F32, b: F32, vmax: F32, delta: F32) -> F32:
    """Zhu eq. 2 for pixels with delta = max − min > 0 (callers handle delta = 0)."""
    safe = np.where(delta > 0, delta, np.float32(1.0))
    h = np.where(
        vmax == r,
        60.0 * (g - b) / safe,
        np.where(vmax == g, 60.0 * (b - r) / safe + 120.0, 60.0 * (r - g) / safe + 240.0),
    ).astype(np.float32)
    h = np.where(h < 0, h + np.float32(360.0), h)  # the "+360 if g < b" branch
    return np.where(delta > 0, h, np.float32(0.0)).astype(np.float32)


def rgb_to_hsl(rgb: npt.ArrayLike) -> tuple[F32, F32, F32]:
    """RGB → HSL by Zhu eqs. 1–4.

    Args:
        rgb: (..., 3) uint8 (0–255) or float in [0, 1].

    Returns:
        (h, s, l): hue in degrees [0, 360), saturation and lightness in [0, 1]; float32 (...).

    Raises:
        PerceptionError: the last axis is not 3, or float values are outside [0, 1].
    """
    x = _as_unit_rgb(rgb)
    r, g, b = x[..., 0], x[..., 1], x[..., 2]
    vmax = np.maximum(np.maximum(r, g), b)  # Zhu eq. 1
    vmin = np.minimum(np.minimum(r, g), b)
    delta = vmax - vmin
    light = (vmax + vmin) * np.float32(0.5)  # Zhu eq. 3
    denom = np.where(light <= 0.5, 2.0 * light, 2.0 - 2.0 * light).astype(np.float32)
    sat = np.where((delta > 0) & (denom > 0), delta / np.where(denom > 0, denom, 1.0), 0.0)
    sat = np.minimum(sat, 1.0)  # float32 rounding near white can give 1 + 1e-5
    return _hue_deg(r, g, b, vmax, delta), sat.astype(np.float32), light  # Zhu eqs. 2, 4


def hue_in_range(h_deg: npt.ArrayLike, lo_deg: float, hi_deg: float) -> npt.NDArray[np.bool_]:
    """Whether hue lies in [lo, hi]; when lo > hi the range wraps through 0°/360°."""
    h = np.asarray(h_deg)
    if lo_deg <= hi_deg:
        return (h >= lo_deg) & (h <= hi_deg)
    return (h >= lo_deg) | (h <= hi_deg)


def hue_mask(
    rgb: npt.ArrayLike,
    *,
    hue_deg: tuple[float, float],
    min_saturation: float = 0.0,
    lightness: tuple[float, float] = (0.0, 1.0),
) -> npt.NDArray[np.bool_]:
    """Pixels whose HSL colour is in the hue range, saturated enough and in the lightness range.

    Same maths as :func:`rgb_to_hsl`, pixel for pixel; for (H, W, 3) uint8 images a loose
    saturation/lightness pre-screen runs on the whole image (OpenCV) and eqs. 1–4 only on the
    pixels that pass it.

    Args:
        rgb: (..., 3) uint8 or float in [0, 1].
        hue_deg: (lo, hi) in degrees within [0, 360]; lo > hi wraps through 0°.
        min_saturation: keep s ≥ this, in [0, 1].
        lightness: keep lo ≤ l ≤ hi, within [0, 1].

    Returns:
        (...) bool mask.

    Raises:
        PerceptionError: a range is outside its valid interval.
    """
    lo, hi = (float(v) for v in hue_deg)
    l_lo, l_hi = (float(v) for v in lightness)
    if not (0 <= lo <= 360 and 0 <= hi <= 360):
        raise PerceptionError(f"hue range must lie within [0, 360] degrees, got {hue_deg}")
    if not 0 <= min_saturation <= 1:
        raise PerceptionError(f"min_saturation must be in [0, 1], got {min_saturation}")
    if not 0 <= l_lo <= l_hi <= 1:
        raise PerceptionError(f"lightness range must satisfy 0 <= lo <= hi <= 1, got {lightness}")
    a = np.asarray(rgb)

    def exact(x: npt.ArrayLike) -> npt.NDArray[np.bool_]:
        h, s, light = rgb_to_hsl(x)
        return hue_in_range(h, lo, hi) & (s >= min_saturation) & (light >= l_lo) & (light <= l_hi)

    if a.dtype != np.uint8 or a.ndim != 3 or a.shape[2] != 3 or min_saturation <= 0:
        return exact(a)
    # Pre-screen the whole image with a few OpenCV passes, slightly loosely, then apply the
    # exact eqs. 1–4 to the survivors only: the result equals exact(a) pixel for pixel.
    r8, g8, b8 = cv2.split(np.ascontiguousarray(a))
    vmax = cv2.max(cv2.max(r8, g8), b8)
    vmin = cv2.min(cv2.min(r8, g8), b8)
    total = cv2.add(vmax, vmin, dtype=cv2.CV_32F)  # 510 · l
    delta = cv2.subtract(vmax, vmin, dtype=cv2.CV_32F)
    denom = cv2.min(total, np.float32(510.0) - np.asarray(total))  # 2·255·l or 2·255·(1 − l)
    keep = cv2.compare(delta, cv2.multiply(denom, min_saturation - 1e-4), cv2.CMP_GE)
    keep = cv2.bitwise_and(keep, cv2.inRange(total, 510.0 * l_lo - 1.0, 510.0 * l_hi + 1.0))
    pts = cv2.findNonZero(keep)
    out = np.zeros(a.shape[:2], dtype=bool)
    if pts is None:
        return out
    xy = np.asarray(pts).reshape(-1, 2).astype(np.intp)
    cols, rows = xy[:, 0], xy[:, 1]
    out[rows, cols] = exact(a[rows, cols])
    return out
