"""Edge-preserving bilateral filter on a depth image (Zhu §3.2, Tomasi & Manduchi 1998).

``z'(p) = Σ_q G_s(|p − q|) G_r(|z(p) − z(q)|) z(q) / Σ_q G_s G_r`` over a window, run by OpenCV
on float32 metres. Invalid depth is 0 and never NaN into OpenCV; with a range σ of centimetres
a 0 neighbour of a surface at ≥ 0.5 m weighs ``exp(−(0.5/σ_r)²/2) ≈ 0``, and every pixel that
was 0 is set back to 0 after filtering, so holes stay holes.
"""

from __future__ import annotations

import cv2
import numpy as np
import numpy.typing as npt

from teletwin.errors import PerceptionError
from teletwin.perception.cloud import sanitize_depth

__all__ = ["bilateral_depth", "bilateral_depth_roi"]


def _check(diameter_px: int, sigma_depth_m: float, sigma_space_px: float) -> None:
    if diameter_px < 1 or diameter_px % 2 == 0:
        raise PerceptionError(f"bilateral diameter must be an odd number ≥ 1 px, got {diameter_px}")
    if not (sigma_depth_m > 0 and sigma_space_px > 0):
        raise PerceptionError(
            f"bilateral sigmas must be > 0, got depth {sigma_depth_m} m, space {sigma_space_px} px"
        )


def bilateral_depth(
    depth_m: npt.ArrayLike,
    *,
    diameter_px: int = 5,
    sigma_depth_m: float = 0.01,
    sigma_space_px: float = 2.0,
) -> npt.NDArray[np.float32]:
    """Bilateral-filter a depth image; holes (0) stay 0.

    Args:
        depth_m: (H, W) depth, metres; 0, NaN, inf or negative = invalid.
        diameter_px: odd window diameter, px.
        sigma_depth_m: range σ, metres.
        sigma_space_px: spatial σ, px.

    Returns:
        (H, W) float32 filtered depth, 0 where the input was invalid.

    Raises:
        PerceptionError: bad image shape or filter parameters.
    """
    _check(diameter_px, sigma_depth_m, sigma_space_px)
    d = sanitize_depth(depth_m)
    if not np.any(d > 0):
        return d
    out = np.asarray(
        cv2.bilateralFilter(d, diameter_px, sigma_depth_m, sigma_space_px), dtype=np.float32
    )
    out[d == 0] = 0.0
    return out


def bilateral_depth_roi(
    depth_m: npt.ArrayLike,
    mask: npt.ArrayLike,
    *,
    diameter_px: int = 5,
    sigma_depth_m: float = 0.01,
    sigma_space_px: float = 2.0,
) -> npt.NDArray[np.float32]:
    """:func:`bilateral_depth` computed only on the bounding box of ``mask`` (padded).

    The crop is padded by more than the filter radius, so inside the box the result equals the
    whole-image filter; outside the box the depth is returned unfiltered. This is what makes a
    full frame fast when only one object's pixels are needed.

    Args:
        depth_m: (H, W) depth, metres.
        mask: (H, W) bool, the pixels whose filtered depth is needed.
        diameter_px, sigma_depth_m, sigma_space_px: as :func:`bilateral_depth`.

    Returns:
        (H, W) float32 depth, filtered inside the padded box of ``mask``.
    """
    _check(diameter_px, sigma_depth_m, sigma_space_px)
    d = np.asarray(depth_m, dtype=np.float32)
    if d.ndim != 2:
        raise PerceptionError(f"depth image must be (H, W), got shape {d.shape}")
    m = np.asarray(mask, dtype=bool)
    if m.shape != d.shape:
        raise PerceptionError(f"mask must be {d.shape}, got {m.shape}")
    rows = np.flatnonzero(np.any(m, axis=1))
    if len(rows) == 0:
        return sanitize_depth(d)
    cols = np.flatnonzero(np.any(m, axis=0))
    # Two radii: the output box needs a radius of context, and OpenCV's border handling at the
    # crop edge must not reach the output box.
    pad = diameter_px
    r0, r1 = max(rows[0] - pad, 0), min(rows[-1] + pad + 1, d.shape[0])
    c0, c1 = max(cols[0] - pad, 0), min(cols[-1] + pad + 1, d.shape[1])
    crop = bilateral_depth(
        d[r0:r1, c0:c1],
        diameter_px=diameter_px,
        sigma_depth_m=sigma_depth_m,
        sigma_space_px=sigma_space_px,
    )
    out = sanitize_depth(d)
    if np.shares_memory(out, np.asarray(depth_m)):
        out = out.copy()  # never write into the caller's image
    b0, b1, e0, e1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
    out[b0:b1, e0:e1] = crop[b0 - r0 : b1 - r0, e0 - c0 : e1 - c0]
    return out
