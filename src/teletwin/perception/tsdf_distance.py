"""Signed distance and outward normal at arbitrary points of a TSDF (trilinear), for contact.

The fused value is μ·F, interpolated trilinearly between the eight voxel centres around p:
``s(p)``, positive in free space, negative inside, with the exact gradient of that
interpolant. s is a *projective* distance (along the sensors' optical axes, Curless–Levoy),
which overstates the Euclidean distance by 1/cos of the viewing angle — up to 2× on a surface
seen at 60°. The first-order Euclidean distance to the zero level set corrects that:

    d(p) = s(p) / max(1, |∇s(p)|),      n(p) = ∇s(p) / |∇s(p)|

(Taubin 1991's first-order distance to an implicit surface; |∇s| < 1 only where the band
saturates, and there s itself is the better answer), which is what a penalty contact
``F = K · max(0, −d) · n`` wants. A point is ``valid`` only when all eight corners have been
observed and |∇s| is not vanishing; elsewhere the answer is "free, one band away"
(d = μ, zero normal) — never NaN.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from teletwin.errors import PerceptionError
from teletwin.perception.tsdf import TsdfField

__all__ = ["SignedDistance", "signed_distance", "signed_distance_at"]

FloatArray = npt.NDArray[np.float64]

_MIN_GRADIENT = 0.1


@dataclass(frozen=True, eq=False)
class SignedDistance:
    """Signed distance at query points.

    Attributes:
        distance_m: (N,) first-order Euclidean distance to the surface, metres, > 0 in free
            space, < 0 inside; μ where not valid.
        normal_world: (N, 3) unit outward normal ∇s/|∇s|, world frame; zero where not valid.
        projective_m: (N,) the fused projective distance s, metres; μ where not valid.
        gradient: (N, 3) ∇s, world frame, 1/m · m; zero where not valid.
        valid: (N,) bool, the point lies among eight observed voxels.
    """

    distance_m: FloatArray
    normal_world: FloatArray
    projective_m: FloatArray
    gradient: FloatArray
    valid: npt.NDArray[np.bool_]

    def __post_init__(self) -> None:
        for name in ("distance_m", "normal_world", "projective_m", "gradient", "valid"):
            a = np.array(getattr(self, name))
            a.flags.writeable = False
            object.__setattr__(self, name, a)


def signed_distance(field: TsdfField, points_world_m: npt.ArrayLike) -> SignedDistance:
    """Trilinear signed distance and normal of ``field`` at ``points_world_m`` ((N, 3) or (3,)).

    Raises:
        PerceptionError: the points are not (N, 3) finite metres.
    """
    p = np.asarray(points_world_m, dtype=np.float64)
    p2 = p.reshape(1, 3) if p.shape == (3,) else p
    if p2.ndim != 2 or p2.shape[1] != 3 or not np.all(np.isfinite(p2)):
        raise PerceptionError(
            f"signed_distance: points must be (N, 3) finite metres, got shape {p.shape}"
        )
    n = p2.shape[0]
    shape = np.asarray(field.shape)
    g = (p2 - field.origin_world_m) / field.voxel_m  # continuous voxel coordinates
    i0 = np.floor(g).astype(np.int64)
    inside = np.all((i0 >= 0) & (i0 <= shape - 2), axis=1)
    i0 = np.clip(i0, 0, shape - 2)
    t = np.clip(g - i0, 0.0, 1.0)
    F = field.tsdf
    W = field.weight
    c = np.empty((n, 2, 2, 2))
    seen = np.ones(n, dtype=bool)
    for a in (0, 1):
        for b in (0, 1):
            for e in (0, 1):
                idx = (i0[:, 0] + a, i0[:, 1] + b, i0[:, 2] + e)
                c[:, a, b, e] = F[idx]
                seen &= W[idx] > 0
    tx, ty, tz = t[:, 0], t[:, 1], t[:, 2]
    # Interpolate along z, then y, then x; keep the partial differences for the gradient.
    cz = c[:, :, :, 0] * (1 - tz)[:, None, None] + c[:, :, :, 1] * tz[:, None, None]  # (n,2,2)
    dz = c[:, :, :, 1] - c[:, :, :, 0]
    cy = cz[:, :, 0] * (1 - ty)[:, None] + cz[:, :, 1] * ty[:, None]  # (n,2)
    dy = cz[:, :, 1] - cz[:, :, 0]
    value = cy[:, 0] * (1 - tx) + cy[:, 1] * tx
    gx = cy[:, 1] - cy[:, 0]
    gy = dy[:, 0] * (1 - tx) + dy[:, 1] * tx
    dzy = dz[:, :, 0] * (1 - ty)[:, None] + dz[:, :, 1] * ty[:, None]
    gz = dzy[:, 0] * (1 - tx) + dzy[:, 1] * tx
    mu = field.truncation_m
    grad = np.stack([gx, gy, gz], axis=1) * (mu / field.voxel_m)
    norm = np.linalg.norm(grad, axis=1)
    # |∇s| of a fused band is ≈ 1 … 2; a tenth of that means no usable direction.
    valid = inside & seen & (norm > _MIN_GRADIENT)
    safe = np.where(valid, norm, 1.0)
    projective = np.where(valid, mu * value, mu)
    # Where a corner is saturated (|F| = 1, the band's edge) the interpolant flattens and |∇s|
    # falls below 1; a projective distance never overstates less than 1×: divide by ≥ 1.
    distance = np.where(valid, mu * value / np.maximum(safe, 1.0), mu)
    normal = np.where(valid[:, None], grad / safe[:, None], 0.0)
    grad[~valid] = 0.0
    return SignedDistance(
        distance_m=distance,
        normal_world=normal,
        projective_m=projective,
        gradient=grad,
        valid=valid,
    )


def signed_distance_at(
    field: TsdfField, x_m: float, y_m: float, z_m: float
) -> tuple[float, tuple[float, float, float], bool]:
    """:func:`signed_distance` of one point in plain floats, for a 1 kHz loop.

    NumPy's per-call overhead dominates on one point (≈ 100 µs against ≈ 10 µs here); the
    arithmetic is the same (float64 on the stored float32 values).

    Returns:
        (distance_m, normal_world, valid), as :class:`SignedDistance` has them.
    """
    o = field.origin_world_m
    v = field.voxel_m
    mu = field.truncation_m
    nx, ny, nz = field.shape
    gx, gy, gz = (x_m - float(o[0])) / v, (y_m - float(o[1])) / v, (z_m - float(o[2])) / v
    if not (math.isfinite(gx) and math.isfinite(gy) and math.isfinite(gz)):
        raise PerceptionError(f"signed_distance_at: point ({x_m}, {y_m}, {z_m}) is not finite")
    i, j, k = math.floor(gx), math.floor(gy), math.floor(gz)
    free = (mu, (0.0, 0.0, 0.0), False)
    if not (0 <= i <= nx - 2 and 0 <= j <= ny - 2 and 0 <= k <= nz - 2):
        return free
    W = field.weight
    if not (W[i : i + 2, j : j + 2, k : k + 2] > 0).all():
        return free
    c = field.tsdf[i : i + 2, j : j + 2, k : k + 2].tolist()
    tx, ty, tz = gx - i, gy - j, gz - k
    # Along z, then y, then x, with the partial differences (as signed_distance).
    cz = [[c[a][b][0] * (1 - tz) + c[a][b][1] * tz for b in (0, 1)] for a in (0, 1)]
    dz = [[c[a][b][1] - c[a][b][0] for b in (0, 1)] for a in (0, 1)]
    cy = [cz[a][0] * (1 - ty) + cz[a][1] * ty for a in (0, 1)]
    dy = [cz[a][1] - cz[a][0] for a in (0, 1)]
    dzy = [dz[a][0] * (1 - ty) + dz[a][1] * ty for a in (0, 1)]
    value = cy[0] * (1 - tx) + cy[1] * tx
    s = mu / v
    g = (
        (cy[1] - cy[0]) * s,
        (dy[0] * (1 - tx) + dy[1] * tx) * s,
        (dzy[0] * (1 - tx) + dzy[1] * tx) * s,
    )
    norm = math.sqrt(g[0] * g[0] + g[1] * g[1] + g[2] * g[2])
    if norm <= _MIN_GRADIENT:
        return free
    return mu * value / max(norm, 1.0), (g[0] / norm, g[1] / norm, g[2] / norm), True
