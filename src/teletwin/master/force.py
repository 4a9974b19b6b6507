"""Virtual interaction force (Zhu §5): finger–ball contact cases and penalty contact.

Pure functions on small vectors, fast enough for a 1 kHz haptic loop (plain Python floats
inside: numpy's per-call overhead dominates on 3-vectors). The ball follows Zhu eqs. 8–13;
boxes, levers, buttons and pipes get penalty contact of the same form, F = K·depth along the
surface normal, against box, cylinder and sphere shapes. Forces are in the world frame, in
newtons; they are the forces the objects exert on the fingers (what the operator feels).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from enum import IntEnum
from typing import cast

import numpy as np
import numpy.typing as npt

from teletwin.errors import MasterError
from teletwin.geometry import SE3

__all__ = [
    "G_M_PER_S2",
    "BallContact",
    "Box",
    "ContactCase",
    "Cylinder",
    "PenaltyContact",
    "Shape",
    "Sphere",
    "VirtualBall",
    "ball_contact",
    "grasp_threshold_m",
    "penalty_contact",
    "penalty_force_n",
    "saturate",
]

G_M_PER_S2 = 9.81
FloatArray = npt.NDArray[np.float64]
_V3 = tuple[float, float, float]


class ContactCase(IntEnum):
    """Zhu's four finger–ball cases (§5)."""

    NO_CONTACT = 1  # OP1 > r and OP2 > r
    ELASTIC = 2  # some finger at r − Δl0 < OPi ≤ r, none deeper: can squeeze more
    ONE_FIRM = 3  # exactly one finger at r − Δlmax ≤ OPi ≤ r − Δl0: cannot hold
    GRASPED = 4  # both fingers there: held, the ball moves with the gripper


def grasp_threshold_m(
    *,
    mass_kg: float,
    mu: float,
    stiffness_n_per_m: float,
    theta_rad: float = 0.0,
    g_m_per_s2: float = G_M_PER_S2,
) -> float:
    """Critical deformation Δl0 = m g cos θ / (2 μ K), metres (Zhu eq. 10).

    From the grasp condition f = 2 μ F = 2 μ K Δl ≥ m g cos θ (Zhu eq. 9); θ is the
    supplementary angle of the angle between gravity and the friction force.
    """
    if not (mass_kg >= 0.0 and mu > 0.0 and stiffness_n_per_m > 0.0):
        raise MasterError(
            f"grasp_threshold_m: need mass_kg >= 0, mu > 0, stiffness_n_per_m > 0; got "
            f"{mass_kg!r}, {mu!r}, {stiffness_n_per_m!r}"
        )
    return mass_kg * g_m_per_s2 * abs(math.cos(theta_rad)) / (2.0 * mu * stiffness_n_per_m)


@dataclass(frozen=True)
class BallContact:
    """Result of :func:`ball_contact`.

    Attributes:
        case: which of Zhu's four cases holds.
        penetration_m: (2,) Δl per finger, clamped to [0, Δlmax]; 0 without contact.
        finger_force_norm_n: (2,) F = K Δl per finger (Zhu eq. 8).
        direction_cosines: (2, 3) (cos α, cos β, cos γ) of each finger's force: the outward
            normal of the ball at the finger.
        finger_force_n: (2, 3) (Fx, Fy, Fz) per finger (Zhu eqs. 11–13), world, N.
        net_force_n: (3,) sum over fingers, plus the ball's weight when grasped, N.
        threshold_m: Δl0 used (Zhu eq. 10).
        in_contact: (2,) whether each finger touches (OPi ≤ r).
    """

    case: ContactCase
    penetration_m: FloatArray
    finger_force_norm_n: FloatArray
    direction_cosines: FloatArray
    finger_force_n: FloatArray
    net_force_n: FloatArray
    threshold_m: float
    in_contact: tuple[bool, bool]

    @property
    def held(self) -> bool:
        """Only in case 4 is the ball held (and does the virtual ball follow the gripper)."""
        return self.case is ContactCase.GRASPED


def ball_contact(
    p1_m: npt.ArrayLike,
    p2_m: npt.ArrayLike,
    centre_m: npt.ArrayLike,
    radius_m: float,
    *,
    stiffness_n_per_m: float,
    mass_kg: float,
    mu: float,
    dl_max_m: float,
    theta_rad: float = 0.0,
    g_m_per_s2: float = G_M_PER_S2,
) -> BallContact:
    """Contact of two finger points P1, P2 with a ball of centre O and radius r (Zhu §5).

    Args:
        p1_m, p2_m: (3,) finger contact points, world, m.
        centre_m: (3,) ball centre O, world, m.
        radius_m: ball radius r, m.
        stiffness_n_per_m: K of eq. 8.
        mass_kg, mu, theta_rad: ball mass, static friction and angle of eqs. 9–10.
        dl_max_m: Δlmax, the deepest deformation the virtual ball allows; a finger further
            in is treated as at Δlmax (the force saturates at K Δlmax).
    """
    if not (radius_m > 0.0 and dl_max_m > 0.0):
        raise MasterError(
            f"ball_contact: radius_m={radius_m!r} and dl_max_m={dl_max_m!r} must be > 0"
        )
    dl0 = grasp_threshold_m(
        mass_kg=mass_kg,
        mu=mu,
        stiffness_n_per_m=stiffness_n_per_m,
        theta_rad=theta_rad,
        g_m_per_s2=g_m_per_s2,
    )
    o = _v3(centre_m, "centre_m")
    p1, p2 = _v3(p1_m, "p1_m"), _v3(p2_m, "p2_m")
    dl1, n1, c1 = _finger(p1, p2, o, radius_m, dl_max_m)
    dl2, n2, c2 = _finger(p2, p1, o, radius_m, dl_max_m)
    firm1, firm2 = c1 and dl1 >= dl0, c2 and dl2 >= dl0
    if firm1 and firm2:
        case = ContactCase.GRASPED
    elif firm1 or firm2:
        case = ContactCase.ONE_FIRM
    elif c1 or c2:
        case = ContactCase.ELASTIC
    else:
        case = ContactCase.NO_CONTACT
    f1, f2 = stiffness_n_per_m * dl1, stiffness_n_per_m * dl2  # Zhu eq. 8
    # Zhu eqs. 11–13: Fx = F cos α, Fy = F cos β, Fz = F cos γ.
    fv1 = (f1 * n1[0], f1 * n1[1], f1 * n1[2])
    fv2 = (f2 * n2[0], f2 * n2[1], f2 * n2[2])
    weight = mass_kg * g_m_per_s2 if case is ContactCase.GRASPED else 0.0
    return BallContact(
        case=case,
        penetration_m=np.array((dl1, dl2)),
        finger_force_norm_n=np.array((f1, f2)),
        direction_cosines=np.array((n1, n2)),
        finger_force_n=np.array((fv1, fv2)),
        net_force_n=np.array((fv1[0] + fv2[0], fv1[1] + fv2[1], fv1[2] + fv2[2] - weight)),
        threshold_m=dl0,
        in_contact=(c1, c2),
    )


class VirtualBall:
    """The twin's ball under the fingers: it stays put unless grasped (case 4); while
    grasped it moves with the gripper, keeping its offset from the fingers' midpoint.
    Released, it stays where it was let go (the twin has no ball dynamics).

    Args:
        centre_m: (3,) initial centre, world, m.
        radius_m: ball radius, m.
        stiffness_n_per_m, mass_kg, mu, dl_max_m, theta_rad: as :func:`ball_contact`.
    """

    def __init__(
        self,
        centre_m: npt.ArrayLike,
        radius_m: float,
        *,
        stiffness_n_per_m: float,
        mass_kg: float,
        mu: float,
        dl_max_m: float,
        theta_rad: float = 0.0,
    ) -> None:
        self._centre = _v3(centre_m, "centre_m")
        self.radius_m = float(radius_m)
        self._params = {
            "stiffness_n_per_m": float(stiffness_n_per_m),
            "mass_kg": float(mass_kg),
            "mu": float(mu),
            "dl_max_m": float(dl_max_m),
            "theta_rad": float(theta_rad),
        }
        self._offset: _V3 | None = None

    @property
    def centre_m(self) -> FloatArray:
        """(3,) current centre, world, m."""
        return np.array(self._centre)

    @property
    def held(self) -> bool:
        """Whether the last :meth:`update` found the ball grasped."""
        return self._offset is not None

    def update(self, p1_m: npt.ArrayLike, p2_m: npt.ArrayLike) -> BallContact:
        """Move the ball with the fingers if it was held, then compute the contact."""
        p1, p2 = _v3(p1_m, "p1_m"), _v3(p2_m, "p2_m")
        mid = ((p1[0] + p2[0]) / 2, (p1[1] + p2[1]) / 2, (p1[2] + p2[2]) / 2)
        if self._offset is not None:
            off = self._offset
            self._centre = (mid[0] + off[0], mid[1] + off[1], mid[2] + off[2])
        contact = ball_contact(p1, p2, self._centre, self.radius_m, **self._params)
        if not contact.held:
            self._offset = None
        elif self._offset is None:
            c = self._centre
            self._offset = (c[0] - mid[0], c[1] - mid[1], c[2] - mid[2])
        return contact


def _finger(p: _V3, other: _V3, o: _V3, r: float, dl_max: float) -> tuple[float, _V3, bool]:
    dx, dy, dz = p[0] - o[0], p[1] - o[1], p[2] - o[2]
    d = math.sqrt(dx * dx + dy * dy + dz * dz)
    if d > r:
        return 0.0, (0.0, 0.0, 0.0), False
    if d < 1e-12:  # at the centre the normal is undefined: push away from the other finger
        dx, dy, dz = p[0] - other[0], p[1] - other[1], p[2] - other[2]
        d = math.sqrt(dx * dx + dy * dy + dz * dz)
        if d < 1e-12:
            dx, dy, dz, d = 0.0, 0.0, 1.0, 1.0
        return dl_max, (dx / d, dy / d, dz / d), True
    return min(r - d, dl_max), (dx / d, dy / d, dz / d), True


# --------------------------------------------------------------------------- penalty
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
        object.__setattr__(self, "centre_m", _v3(self.centre_m, "centre_m"))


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
    depth, n = _depth(_v3(p_m, "p_m"), probe_radius_m, shape)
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
    p = _v3(p_m, "p_m")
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
    x, y, z = _v3(force_n, "force_n")
    norm = math.sqrt(x * x + y * y + z * z)
    k = max_norm_n / norm if norm > max_norm_n else 1.0
    return np.array((x * k, y * k, z * k))


def _depth(p: _V3, r: float, shape: Shape) -> tuple[float, _V3]:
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


def _box_sd(p: _V3, h: tuple[float, float, float]) -> tuple[float, _V3]:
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


def _cylinder_sd(p: _V3, radius: float, half_length: float) -> tuple[float, _V3]:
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


def _unit(v: _V3, fallback: _V3) -> _V3:
    n = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    return (v[0] / n, v[1] / n, v[2] / n) if n > 1e-12 else fallback


def _v3(value: npt.ArrayLike, name: str) -> _V3:
    """A finite 3-vector as floats; fast paths for tuples and (3,) arrays (1 kHz loop)."""
    if type(value) is tuple and len(value) == 3:
        a, b, c = cast(_V3, value)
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
