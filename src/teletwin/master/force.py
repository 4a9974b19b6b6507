"""Virtual interaction force with the twin's ball (Zhu §5, eqs. 8–13): the four contact cases.

Pure functions on small vectors, fast enough for a 1 kHz haptic loop (plain Python floats
inside: numpy's per-call overhead dominates on 3-vectors). Penalty contact with the fixed
solids is :mod:`teletwin.master.contact`. Forces are world-frame newtons on the fingers
(what the operator feels).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
import numpy.typing as npt

from teletwin.errors import MasterError
from teletwin.master.contact import vec3 as _v3

__all__ = [
    "G_M_PER_S2",
    "BallContact",
    "ContactCase",
    "VirtualBall",
    "ball_contact",
    "grasp_threshold_m",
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
