"""Penalty contact of the gripper with the twin's fixed solids (DESIGN §7).

Boxes, levers, buttons and pipes get penalty contact of the same form as Zhu eq. 8,
F = K·depth along the surface normal, against box, cylinder and sphere shapes; and the
hand controller's force is saturated to the device's maximum. Plain Python floats inside:
numpy's per-call overhead dominates on 3-vectors in a 1 kHz loop. Forces are world-frame
newtons on the probe (the finger), i.e. what the operator feels.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import cast

import numpy as np
import numpy.typing as npt

from teletwin.errors import MasterError
from teletwin.geometry import SE3

__all__ = [
    "Box",
    "Cylinder",
    "PenaltyContact",
    "Shape",
    "Sphere",
    "penalty_contact",
    "penalty_force_n",
    "saturate",
    "vec3",
]

FloatArray = npt.NDArray[np.float64]
V3 = tuple[float, float, float]


@dataclass(frozen=True)
class Box:
    """An oriented box: centre and axes from ``T_world_box``, half sizes along its axes."""

    T_world_box: SE3
    half_extents_m: tuple[float, float, float]
    _frame: tuple[float, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        h = tuple(float(v) for v in self.half_extents_m)
        if len(h) != 3 or not all(v > 0.0 for v in h):
            raise MasterError(f"Box: half_extents_m={self.half_extents_m!r} must be 3 values > 0")
        object.__setattr__(self, "half_extents_m", h)
        object.__setattr__(self, "_frame", _frame(self.T_world_box))


@dataclass(frozen=True)
class Cylinder:
    """A solid cylinder along the z axis of ``T_world_cylinder`` (pipes, lever handles)."""

    T_world_cylinder: SE3
    radius_m: float
    half_length_m: float
    _frame: tuple[float, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not (self.radius_m > 0.0 and self.half_length_m > 0.0):
            raise MasterError(
                f"Cylinder: radius_m={self.radius_m!r}, half_length_m={self.half_length_m!r} "
                "must be > 0"
            )
        object.__setattr__(self, "_frame", _frame(self.T_world_cylinder))


@dataclass(frozen=True)
class Sphere:
    """A sphere (a fixed obstacle; the graspable ball goes through :func:`ball_contact`)."""

    centre_m: tuple[float, float, float]
    radius_m: float

    def __post_init__(self) -> None:
        if not self.radius_m > 0.0:
            raise MasterError(f"Sphere: radius_m={self.radius_m!r} must be > 0")
        object.__setattr__(self, "centre_m", vec3(self.centre_m, "centre_m"))


Shape = Box | Cylinder | Sphere


@dataclass(frozen=True)
class PenaltyContact:
    """Penalty contact of a probe sphere with a shape.

    Attributes:
        depth_m: penetration, m, >= 0 (0 = no contact).
        normal: (3,) unit outward surface normal at the contact, world.
        force_n: (3,) K · depth · normal, the force on the probe, world, N.
    """

    depth_m: float
    normal: FloatArray
    force_n: FloatArray


def penalty_contact(
    p_m: npt.ArrayLike, probe_radius_m: float, shape: Shape, *, stiffness_n_per_m: float
) -> PenaltyContact:
    """Penalty contact F = K · depth · n of a probe (a point if radius 0) with a shape."""
    depth, n = _depth(vec3(p_m, "p_m"), probe_radius_m, shape)
    f = stiffness_n_per_m * depth
    return PenaltyContact(depth, np.array(n), np.array((f * n[0], f * n[1], f * n[2])))


def penalty_force_n(
    p_m: npt.ArrayLike,
    probe_radius_m: float,
    shapes: Iterable[Shape],
    *,
    stiffness_n_per_m: float,
) -> FloatArray:
    """(3,) sum of the penalty forces of every shape on the probe, world, N."""
    p = vec3(p_m, "p_m")
    fx = fy = fz = 0.0
    for shape in shapes:
        depth, n = _depth(p, probe_radius_m, shape)
        if depth > 0.0:
            f = stiffness_n_per_m * depth
            fx, fy, fz = fx + f * n[0], fy + f * n[1], fz + f * n[2]
    return np.array((fx, fy, fz))


def saturate(force_n: npt.ArrayLike, max_norm_n: float) -> FloatArray:
    """(3,) force scaled down to norm ``max_norm_n`` if it is larger (direction kept).

    Raises:
        MasterError: if the force is not a finite 3-vector.
    """
    x, y, z = vec3(force_n, "force_n")
    norm = math.sqrt(x * x + y * y + z * z)
    k = max_norm_n / norm if norm > max_norm_n else 1.0
    return np.array((x * k, y * k, z * k))


def _depth(p: V3, r: float, shape: Shape) -> tuple[float, V3]:
    if isinstance(shape, Sphere):
        c = shape.centre_m
        v = (p[0] - c[0], p[1] - c[1], p[2] - c[2])
        d = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
        sd, n = d - shape.radius_m, _unit(v, (0.0, 0.0, 1.0))
    else:
        f = shape._frame  # rotation rows r00..r22, then translation
        x, y, z = p[0] - f[9], p[1] - f[10], p[2] - f[11]
        # Local coordinates: R^T (p - t); R is stored row-major.
        lx = f[0] * x + f[3] * y + f[6] * z
        ly = f[1] * x + f[4] * y + f[7] * z
        lz = f[2] * x + f[5] * y + f[8] * z
        if isinstance(shape, Box):
            sd, nl = _box_sd((lx, ly, lz), shape.half_extents_m)
        else:
            sd, nl = _cylinder_sd((lx, ly, lz), shape.radius_m, shape.half_length_m)
        n = (
            f[0] * nl[0] + f[1] * nl[1] + f[2] * nl[2],
            f[3] * nl[0] + f[4] * nl[1] + f[5] * nl[2],
            f[6] * nl[0] + f[7] * nl[1] + f[8] * nl[2],
        )
    depth = r - sd
    return (depth, n) if depth > 0.0 else (0.0, n)


def _box_sd(p: V3, h: tuple[float, float, float]) -> tuple[float, V3]:
    """Signed distance (negative inside) and outward normal of an axis-aligned box."""
    q = (p[0] - h[0] if p[0] > h[0] else (p[0] + h[0] if p[0] < -h[0] else 0.0),
         p[1] - h[1] if p[1] > h[1] else (p[1] + h[1] if p[1] < -h[1] else 0.0),
         p[2] - h[2] if p[2] > h[2] else (p[2] + h[2] if p[2] < -h[2] else 0.0))  # fmt: skip
    if q != (0.0, 0.0, 0.0):  # outside: distance to the closest point
        return math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2]), _unit(q, (0.0, 0.0, 1.0))
    gaps = (h[0] - abs(p[0]), h[1] - abs(p[1]), h[2] - abs(p[2]))  # inside: nearest face
    i = min(range(3), key=gaps.__getitem__)
    n = [0.0, 0.0, 0.0]
    n[i] = 1.0 if p[i] >= 0.0 else -1.0
    return -gaps[i], (n[0], n[1], n[2])


def _cylinder_sd(p: V3, radius: float, half_length: float) -> tuple[float, V3]:
    """Signed distance and outward normal of a solid cylinder along z."""
    rho = math.hypot(p[0], p[1])
    radial = (p[0] / rho, p[1] / rho, 0.0) if rho > 1e-12 else (1.0, 0.0, 0.0)
    dr, dz = rho - radius, abs(p[2]) - half_length
    axial = (0.0, 0.0, 1.0 if p[2] >= 0.0 else -1.0)
    if dr <= 0.0 and dz <= 0.0:  # inside: nearest of side and cap
        return (dr, radial) if dr >= dz else (dz, axial)
    if dr > 0.0 and dz > 0.0:  # beyond a rim edge
        d = math.hypot(dr, dz)
        n = (radial[0] * dr / d, radial[1] * dr / d, axial[2] * dz / d)
        return d, n
    return (dr, radial) if dr > 0.0 else (dz, axial)


def _frame(T: SE3) -> tuple[float, ...]:
    if not isinstance(T, SE3) or T.batch_shape != ():
        raise MasterError(f"shape pose must be a single SE3, got {T!r}")
    r = T.rotation().as_matrix()
    return (*(float(v) for v in r.reshape(9)), *(float(v) for v in T.translation()))


def _unit(v: V3, fallback: V3) -> V3:
    n = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    return (v[0] / n, v[1] / n, v[2] / n) if n > 1e-12 else fallback


def vec3(value: npt.ArrayLike, name: str) -> V3:
    """A finite 3-vector as floats; fast paths for tuples and (3,) arrays (1 kHz loop)."""
    if type(value) is tuple and len(value) == 3:
        a, b, c = cast(V3, value)
    elif type(value) is np.ndarray and value.shape == (3,):
        a, b, c = value.tolist()
    else:
        arr = np.asarray(value, dtype=np.float64)
        if arr.shape != (3,):
            raise MasterError(f"{name} must be a 3-vector, got shape {arr.shape}")
        a, b, c = arr.tolist()
    try:
        x, y, z = float(a), float(b), float(c)
    except (TypeError, ValueError) as exc:
        raise MasterError(f"{name}={value!r} is not a vector of numbers") from exc
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        raise MasterError(f"{name}={(x, y, z)} has NaN or inf entries")
    return (x, y, z)
