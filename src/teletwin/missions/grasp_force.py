"""The virtual grasp force on a reconstructed object: the pads' footprints on the twin's mesh.

The fingers close along the closing axis ``y`` through the grasp point ``c``. Each pad is a
box (``pad_half_width_m`` to either side of the axis, from ``pad_below_m`` below the TCP to
``pad_above_m`` above it, the site's pad): the object's extent along ``y`` inside that
footprint, ``[lo, hi]`` relative to ``c``, is what the pads meet. On the twin's surface
(the TSDF's mesh, only the side the sensor saw):

* a **round** slice (a body of revolution about the vertical through ``c``, the circle the
  grasp was planned on) is as wide on its unseen side as on its seen one: the extent is
  mirrored through the axis, ``[min(lo, −hi), max(hi, −lo)]``;
* any other slice has its observed extent, a lower bound of the true one (the far face can
  only add to it) — or, for a slice that turns in the closing pads until they hold it by
  its narrowest extent (``turned_width_m``; :func:`turns_in_grip`: a sheet, a bracket's
  upright, but not a bottle's neck whose seen arc was not taken for a circle), that width.

The object is free to slide between the two position-servoed fingers, so in equilibrium
both push alike and each has gone ``δ = max(0, (hi − lo) − gap) / 2`` into it, the gap
being the commanded opening; through the pad servo in series with the object's contact
stiffness it feels ``F = min(K_series δ, F_cap)`` (Zhu eq. 8 with compliant pads, capped by
the gripper's force limit, as the site's servo is).

**Felt width.** The far face is unseen, so the mesh gives a non-round slice's width only as
a lower bound; the gripper measures it once it closes. Closed on the object with a known
per-finger force F below the commanded opening (the pads' servo saturated at its cap), the
fingers stop at the measured opening O with each pad ``F / K`` into the object, so its width
between the pads is ``W = O + 2 F / K`` (:func:`felt_width_m`; K the object's contact
stiffness the twin assumes). :meth:`GraspForce.feel` makes that the model's width: the measured
robot state, not the site's ground truth.

A model update (:meth:`GraspForce.update`, :meth:`GraspForce.feel`) under the hand moves the
force to the new value at a bounded rate (:func:`teletwin.master.blend_alpha`, 10 N/s by
default, the bound of :class:`teletwin.master.BlendedTsdfContact`); the largest
model-induced rate is recorded.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt

from teletwin.errors import MissionError
from teletwin.master import DEFAULT_MAX_RATE_N_PER_S, blend_alpha

__all__ = ["GraspForce", "felt_width_m", "footprint_extent_m", "turns_in_grip"]

FloatArray = npt.NDArray[np.float64]

_OFF_OBJECT_M = 0.015  # a hand this far off the grasp point is not on the grasped slice
_SHEET_SHARE = 0.5  # a slice whose narrowest extent is under this share of its width turns


def turns_in_grip(narrowest_m: float, width_m: float) -> bool:
    """Whether a non-round slice turns in the closing pads to its narrowest extent: a sheet,
    whose narrowest extent is under half its width along the closing axis (a bracket's
    upright seen obliquely: 2–4 mm of 10–30 mm), not a body as thick one way as the other
    (a bottle's neck seen as an arc: 5–6 mm of 8–11 mm)."""
    return narrowest_m < _SHEET_SHARE * width_m


def felt_width_m(opening_m: float, force_n: float, object_stiffness_n_per_m: float) -> float:
    """The object's width between the pads, m: ``W = O + 2 F / K`` for pads measured ``O``
    apart while each pushes with ``F`` into a contact of stiffness ``K`` (Zhu eq. 8: each pad
    is ``F / K`` into the surface).

    Raises:
        MissionError: a negative or non-finite opening or force, or a non-positive stiffness.
    """
    if not (
        math.isfinite(opening_m)
        and opening_m >= 0
        and math.isfinite(force_n)
        and force_n >= 0
        and math.isfinite(object_stiffness_n_per_m)
        and object_stiffness_n_per_m > 0
    ):
        raise MissionError(
            "felt_width_m: need opening_m ≥ 0, force_n ≥ 0 and object_stiffness_n_per_m > 0; "
            f"got {opening_m}, {force_n}, {object_stiffness_n_per_m}"
        )
    return opening_m + 2.0 * force_n / object_stiffness_n_per_m


def footprint_extent_m(
    vertices_world_m: npt.ArrayLike,
    centre_world_m: npt.ArrayLike,
    axis_world: npt.ArrayLike,
    *,
    revolved: bool,
    pad_half_width_m: float,
    pad_below_m: float,
    pad_above_m: float,
) -> tuple[float, float] | None:
    """(lo, hi), m along ``axis_world`` from ``centre_world_m``: the surface's extent inside
    the pads' footprint (mirrored through the vertical axis when ``revolved``); None when
    no vertex lies in it.

    Args:
        vertices_world_m: (N, 3) the twin's surface, world frame.
        centre_world_m: (3,) the TCP at the grasp.
        axis_world: (3,) unit closing axis (horizontal).
    """
    v = np.asarray(vertices_world_m, dtype=np.float64) - np.asarray(centre_world_m, np.float64)
    y = np.asarray(axis_world, dtype=np.float64)
    x = np.cross(y, (0.0, 0.0, 1.0))
    x /= np.linalg.norm(x)
    sel = (np.abs(v @ x) <= pad_half_width_m) & (v[:, 2] >= -pad_below_m) & (v[:, 2] <= pad_above_m)
    if not sel.any():
        return None
    a = v[sel] @ y
    lo, hi = float(a.min()), float(a.max())
    if revolved:
        lo, hi = min(lo, -hi), max(hi, -lo)
    return lo, hi


class GraspForce:
    """Session tap: the virtual grasp force per finger from the twin's surface, every step.

    Args:
        vertices_world_m: (N, 3) the twin's mesh of the object.
        centre_world_m, axis_world: ``c`` and the unit closing axis ``y``.
        revolved: the grasp slice is round (see the module doc).
        stiffness_n_per_m: K_series, N/m.
        force_cap_n: the gripper's per-finger force limit, N.
        pad_half_width_m, pad_below_m, pad_above_m: the pad's footprint about the TCP.
        max_rate_n_per_s: bound on the model-induced |dF/dt| during an update.
        turned_width_m: a non-round object's width once turned in the grip, m (None: the
            footprint's extent).

    Raises:
        MissionError: a non-positive stiffness, cap, rate or pad size.
    """

    def __init__(
        self,
        vertices_world_m: npt.ArrayLike,
        centre_world_m: npt.ArrayLike,
        axis_world: npt.ArrayLike,
        *,
        revolved: bool,
        stiffness_n_per_m: float,
        force_cap_n: float,
        pad_half_width_m: float,
        pad_below_m: float,
        pad_above_m: float,
        max_rate_n_per_s: float = DEFAULT_MAX_RATE_N_PER_S,
        turned_width_m: float | None = None,
    ) -> None:
        sizes = (stiffness_n_per_m, force_cap_n, max_rate_n_per_s, pad_half_width_m)
        if not all(math.isfinite(s) and s > 0 for s in sizes) or min(pad_below_m, pad_above_m) < 0:
            raise MissionError(
                "GraspForce: need stiffness_n_per_m, force_cap_n, max_rate_n_per_s, "
                f"pad_half_width_m > 0 and pad spans ≥ 0; got {sizes}, {pad_below_m}, "
                f"{pad_above_m}"
            )
        self.c = np.asarray(centre_world_m, dtype=np.float64)
        self.y = np.asarray(axis_world, dtype=np.float64)
        self.k = float(stiffness_n_per_m)
        self.cap_n = float(force_cap_n)
        self.revolved = revolved
        self._pad = (float(pad_half_width_m), float(pad_below_m), float(pad_above_m))
        self.max_rate_n_per_s = float(max_rate_n_per_s)
        self._turned = None if revolved or turned_width_m is None else float(turned_width_m)
        self.extent_m = self._extent(vertices_world_m)
        self.felt_width_m: float | None = None
        self._old: list[tuple[tuple[float, float] | None, float]] = []  # extents, weights
        self._alpha = 1.0
        self.t_s: list[float] = []
        self.finger_n: list[FloatArray] = []
        self.on = False
        self.updates_in_contact = 0
        self.max_model_rate_n_per_s = 0.0
        self._grip_offset: FloatArray | None = None
        self._last_t_s: float | None = None

    def _extent(self, vertices_world_m: npt.ArrayLike) -> tuple[float, float] | None:
        hw, below, above = self._pad
        seen = footprint_extent_m(
            vertices_world_m, self.c, self.y, revolved=self.revolved, pad_half_width_m=hw,
            pad_below_m=below, pad_above_m=above,
        )  # fmt: skip
        t = self._turned
        return seen if t is None else (-0.5 * t, 0.5 * t)

    def _model_force(self, extent: tuple[float, float] | None, gap_m: float, cap_n: float) -> float:
        if extent is None:
            return 0.0
        depth = max(0.0, (extent[1] - extent[0]) - gap_m) / 2
        return min(self.k * depth, cap_n)

    def update(self, vertices_world_m: npt.ArrayLike) -> None:
        """A new model of the object (a refined mesh); the force moves to it at the bound.

        An update during a blend starts from the mix rendered at that moment. A felt width
        (:meth:`feel`) stays: the gripper measured what the mesh only bounds.
        """
        if self.felt_width_m is not None:
            return
        self._replace(self._extent(vertices_world_m))

    def feel(self, width_m: float) -> None:
        """The object's width between the pads as the gripper measured it
        (:func:`felt_width_m`) replaces the mesh's; the force moves to it at the bound.

        Raises:
            MissionError: a non-positive or non-finite width.
        """
        if not (math.isfinite(width_m) and width_m > 0):
            raise MissionError(f"GraspForce.feel: width_m must be > 0, got {width_m}")
        self.felt_width_m = float(width_m)
        self._replace((-0.5 * width_m, 0.5 * width_m))

    def _replace(self, extent: tuple[float, float] | None) -> None:
        if self._grip_offset is not None:
            self.updates_in_contact += 1
        if self._alpha >= 1.0:
            self._old = [(self.extent_m, 1.0)]
        else:
            a = self._alpha
            self._old = [(e, w * (1 - a)) for e, w in self._old] + [(self.extent_m, a)]
        self.extent_m = extent
        self._alpha = 0.0

    def force_n(
        self, p_plus: FloatArray, p_minus: FloatArray, t_s: float, *, cap_n: float | None = None
    ) -> float:
        """Per-finger force for pads at ``p_plus`` (the +y finger) and ``p_minus`` at ``t_s``, N,
        capped at ``cap_n`` (the commanded grip force: the pads' servo pushes no harder) and at
        the gripper's limit.

        Once the pads grip (> 0.5 N), the object follows the hand, as Zhu's grasped ball
        does (case 4): it keeps its offset from the pads' midpoint until they let go.
        """
        p_plus, p_minus = np.asarray(p_plus), np.asarray(p_minus)
        mid = 0.5 * (p_plus + p_minus)
        c = self.c if self._grip_offset is None else mid - self._grip_offset
        r = mid - c
        gap = float((p_plus - p_minus) @ self.y)
        dt = 0.0 if self._last_t_s is None else max(0.0, t_s - self._last_t_s)
        self._last_t_s = t_s
        cap = self.cap_n if cap_n is None else min(self.cap_n, max(0.0, cap_n))
        if float(np.linalg.norm(r - (r @ self.y) * self.y)) > _OFF_OBJECT_M:
            f = 0.0
        else:
            f = self._model_force(self.extent_m, gap, cap)
            if self._alpha < 1.0:
                f_old = sum(w * self._model_force(e, gap, cap) for e, w in self._old)
                alpha = blend_alpha(self._alpha, abs(f - f_old), dt, self.max_rate_n_per_s)
                if dt > 0:
                    rate = abs(f - f_old) * (alpha - self._alpha) / dt
                    self.max_model_rate_n_per_s = max(self.max_model_rate_n_per_s, rate)
                self._alpha = alpha
                f = f_old + alpha * (f - f_old)
        if f > 0.5 and self._grip_offset is None:
            self._grip_offset = mid - self.c
        elif f <= 0.0:
            self._grip_offset = None
        return f

    def __call__(self, session: Any) -> None:
        st = session.station
        est, cmd = st.estimate, st.last_command
        if not self.on or est is None or cmd is None:
            return
        p1, p2 = st.finger_points(est.position_m, cmd.gripper_target_m, math.pi / 2)
        f = self.force_n(p1, p2, session.now_s, cap_n=cmd.gripper_force_n)
        self.t_s.append(session.now_s)
        self.finger_n.append(np.array([f, f]))
