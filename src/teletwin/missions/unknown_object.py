"""Mission unknown-object (issue 14): reconstruct an object the design data lacks, grasp it.

1. Park the arm out of the RGB-D sensor's view and ask for three frames over the τ = 3 s
   link. Each is compared with the twin's depth rendered from the same calibrated camera
   (:func:`teletwin.master.detect_changes`); the *unmodelled* components that stand on a
   modelled box (the table) are the object. Their pixels are fused into a TSDF around them
   (3 mm voxels), the surface is extracted (marching cubes) and put in the twin as a
   ``mesh`` object — the console, the figures and the recording draw it.
2. Unseen by the master, the site moves its known box a few centimetres. The master asks
   for a fourth frame: change detection finds the box *moved*, ICP re-poses it
   (:func:`teletwin.master.repose_object`) and the twin is updated (an event); the frame
   is also fused into the object's TSDF and its mesh replaced. Both happen before the hand
   touches anything, so no model changes under the hand here (the bounded-rate blend for
   that case is :class:`teletwin.master.BlendedTsdfContact`). With
   ``MissionSettings.live_update`` off the fourth frame is only compared, never applied.
3. The grasp is planned from the twin's mesh: across the object's upper part at 60 % of
   its height, centred on the circle fitted to that horizontal slice of the surface (the
   revolved mug and bottle) or on the slice's centroid (the bracket's upright), along the
   gripper's closing axis (the arm has no wrist roll: the object's yaw decides what lies
   in the fingers' way). A round body open at the top (a mug) is held by the top 12 mm of
   its wall, above any handle; one closed at the top (a bottle) by its neck, the pads'
   lower edges above where its shoulder widens (a sloping face takes the squeeze at a
   slant); a non-round slice is squeezed to its narrowest extent and lifted further by as
   much as the object may sink turning to hang below the grasp. The virtual grasp force
   comes from the twin's mesh inside the pads' footprints
   (:class:`teletwin.missions.grasp_force.GraspForce`): the object's width there (mirrored
   through the axis for a round slice) less the commanded opening, halved, through the pad
   servo in series with the object's contact stiffness, capped at the commanded grip force.
4. The mesh knows only the side the sensor saw, so before squeezing the hand *feels* the
   width: the pads close gently (1 N per finger, :func:`feel_gap_m`) and hold until the
   site's measured state from after they stopped has come back (2τ̂); the measured finger
   opening plus each pad's depth at 1 N is the object's width between the pads
   (:func:`teletwin.missions.grasp_force.felt_width_m`), which replaces the mesh's in the
   force model (at the bounded rate; at 1 N both are at the cap, so nothing moves). Then
   the servos are taken up to where they hold 1 N uncapped, the cap raised, and the object
   squeezed to 6 N from the felt width. A sheet that turns in the pads (a bracket's upright
   across the closing axis) turns only under a firm grip — 1 N leaves it on its diagonal —
   so it is felt, and held, at 2.5 N (:data:`_SHEET_GRIP_N`): the pads close to 0 and both
   the twin's and the site's are at that cap while it turns to its thickness (which the
   sensor, seeing one face, only bounds from below); the felt width then takes over.
5. The site follows τ later. Success is judged from the site's ground truth: the object
   lifted ≥ 5 cm and held 2 s, contact forces within their limits. The twin's mesh is
   compared with the true mesh (the referee's) for ``reconstruction.mean_mm`` / ``p95_mm``.
"""

from __future__ import annotations

import base64
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy import ndimage

from teletwin.camera import Camera, Intrinsics
from teletwin.errors import TeletwinError
from teletwin.geometry import SE3
from teletwin.link import RgbdFrame
from teletwin.master import (
    Capsule,
    ChangeReport,
    Plan,
    Waypoint,
    detect_changes,
    repose_object,
    robot_capsules,
)
from teletwin.missions.common import AnySession, MissionSettings, park_plan, run_in_session
from teletwin.missions.grasp_force import GraspForce, felt_width_m, turns_in_grip
from teletwin.missions.metrics import unknown_object_final
from teletwin.missions.recording import finish_run, publish
from teletwin.missions.registry import get_mission
from teletwin.perception import TsdfVolume, extract_mesh
from teletwin.render import scene_meshes
from teletwin.scene import RobotSpec, Scene, World, closing_axis_world
from teletwin.sim import PAD_HALF_WIDTH_M, TCP_FROM_PALM_M

__all__ = [
    "GraspForce",
    "GraspGeometry",
    "feel_gap_m",
    "grasp_force_figure",
    "grasp_geometry",
    "mesh_vs_truth_figure",
    "object_region",
    "reconstruction_error_mm",
    "residual_figure",
    "residual_maps",
    "run_unknown_object",
    "unknown_feel_plan",
    "unknown_grasp_plan",
]

FloatArray = npt.NDArray[np.float64]

TWIN_OBJECT = "unknown"
"""The twin's name of the reconstructed object."""
MOVED_OBJECT = "blue_box"
"""The known object the site moves during a run."""
GRASP_FORCE_TOPIC = "/master/grasp_force"
RESIDUAL_TOPIC = "/master/change/residual"
"""The residual maps of change detection (:func:`residual_maps`), for the replay's figure."""
"""Where the recording holds the virtual grasp force (t_s (N,), finger_n (N, 2))."""
LOOK_FRAMES = 3
VOXEL_M = 0.003
_PARK_M = (0.10, -0.35, 0.45)  # out of the RGB-D sensor's view (and of the stereo pair's)
_MARGIN_M = 0.03  # the TSDF box around the object's observed points
_DILATE_PX = 4  # the object's pixels grown by this much: its foot, its silhouette
_GRIP_FORCE_N = 6.0
_OBJECT_STIFFNESS_N_PER_M = 3000.0  # the twin's assumption (the space-ball ball's K)
_CIRCLE_SHARE = 0.6  # of the slice's points on the circle, for a round body (a mug's handle
# is the rest)
_CIRCLE_ARC_RAD = math.radians(90.0)  # one sensor sees ≈ 180° of a round body (the TSDF
# ≈ 110° of a 1 cm neck at 3 mm voxels); a 4 cm flat face on the ≤ 50 mm circle that fits it
# spans ≤ 47°
_UNSEEN_MARGIN_M = 0.01  # a non-round slice's far face is unseen: close this much further
_PALM_CLEARANCE_M = 0.035  # of the hand above the TCP, less a margin
_PAD_THICK_M = 0.012  # a pad's thickness along the closing axis (the gripper's design)
_RIM_BAND_M = 0.012  # a vessel is held by the top 12 mm of its wall (see grasp_geometry)
_PROTRUDE_M = 0.003  # a slice point this far outside the fitted circle is not the round body
_CLEAR_M = 0.003  # the fingertips this far above a protrusion in the pads' way
_WIDER_M = 0.001  # a layer of a round body this much wider than its slice: a shoulder
_SHOULDER_CLEAR_M = 0.005  # the fingertips this far above the top of a shoulder's layer (the
# 3 mm voxels round the shoulder's edge: its widening shows up to 2 mm below where it starts)
_MIN_HOLD_M = 0.010  # of a bottle's neck left between the fingertips and its top
_TURN_RAD = math.radians(30.0)  # a slice turned farther from the closing axis turns in the pads
_LIFT_PLAN_M = 0.065  # 5 cm judged, plus the arm's sag under the load
_SETTLE_AFTER_GRASP_S = 1.0
_FEEL_FORCE_N = 1.0  # per finger, while the gripper measures the width (see feel_gap_m)
_SHEET_GRIP_N = 2.5
"""A sheet that turns in the pads (a bracket's upright) is felt and held at this force per
finger: it turns only under a firm grip (1 N leaves it on its diagonal), and below the
3.1 N at which a 5.1 mm sheet between closed pads (1200 N/m · 5.1 mm / 2) leaves the cap,
so both the twin's pads (on the seen diagonal, ≥ 4.2 mm of overlap) and the site's (on the
sheet, turned or not) are at the cap while it turns: its unseen thickness is not needed
until the felt width brings it. 2 × 0.8 × 2.5 N = 4 N of friction hold a 0.15 kg bracket."""
_FEEL_MARGIN_M = 0.005  # the feel closes this far inside the seen width
_FEEL_SETTLE_S = 0.5  # at the site, after the feel's last command, before its opening counts
_FEEL_STEADY_S = 0.5  # … and the opening within _FEEL_STILL_M over this long (a sheet turning
_FEEL_STILL_M = 0.0002  # in the pads takes ≈ 1.5 s to come to rest)
_SATURATED_M = 0.0005  # a servo this much past its cap's deflection is at its cap


# ----------------------------------------------------------------------- perception
def _support_tops(scene: Scene) -> list[tuple[SE3, FloatArray, float]]:
    """(T_world_box, half size, top z) of the twin's level boxes (what objects stand on)."""
    out = []
    for g in scene.geoms():
        if g.shape != "box":
            continue
        R = g.T_world_geom.rotation().as_matrix()
        if abs(R[2, 2]) < 0.999:
            continue
        h = 0.5 * np.asarray(g.size, dtype=np.float64)
        out.append((g.T_world_geom, h, float(g.T_world_geom.translation()[2] + h[2])))
    return out


def object_region(
    report: ChangeReport,
    depth_m: FloatArray,
    camera: Camera,
    scene: Scene,
    *,
    merge_m: float = 0.12,
) -> tuple[npt.NDArray[np.bool_], float] | None:
    """The unmodelled object's pixels in a compared frame, and the top z of what it stands on.

    The unmodelled findings whose position lies over a level box of the twin (within its
    footprint, up to 0.35 m above its top) are candidates; the largest is the object, and the
    others within ``merge_m`` of it horizontally are parts of it (a thin neck split off).
    None when there is no candidate.
    """
    best: tuple[int, int, float] | None = None
    cands: list[tuple[int, FloatArray, float]] = []
    supports = _support_tops(scene)
    for f in report.of_kind("unmodelled"):
        p = f.position_world_m
        for T, h, top in supports:
            q = T.inverse().apply(p[None, :])[0]
            if abs(q[0]) <= h[0] and abs(q[1]) <= h[1] and top < p[2] < top + 0.35:
                cands.append((f.label, p, top))
                if best is None or f.n_pixels > best[1]:
                    best = (f.label, f.n_pixels, top)
                break
    if best is None:
        return None
    centre = next(p for lab, p, _ in cands if lab == best[0])
    labels = [lab for lab, p, _ in cands if float(np.linalg.norm((p - centre)[:2])) <= merge_m]
    mask = np.isin(report.labels, labels)
    mask = np.asarray(ndimage.binary_dilation(mask, iterations=_DILATE_PX), dtype=bool)
    return mask & (np.asarray(depth_m) > 0), best[2]


def _region_box(
    mask: npt.NDArray[np.bool_], depth_m: FloatArray, camera: Camera, support_z: float
) -> tuple[FloatArray, FloatArray]:
    vv, uu = np.nonzero(mask)
    pts = camera.back_project(np.stack([uu, vv], axis=1).astype(np.float64), depth_m[vv, uu])
    pts = pts[pts[:, 2] > support_z + 0.004]
    lo = np.percentile(pts, 1, axis=0) - _MARGIN_M
    hi = np.percentile(pts, 99, axis=0) + _MARGIN_M
    lo[2] = support_z + 0.003  # the table's own surface stays out of the object's volume
    return lo, hi


def _surroundings(session: AnySession) -> tuple[float, tuple[Capsule, ...]]:
    """What the twin's meshes leave out, for change detection: the floor, the plane the arm's
    pedestal stands on, and the arm at its last measured joints (still: it is parked)."""
    robot = session.twin.scene.robot
    st = session.station.state
    arm = robot_capsules(robot, st.q_rad) if st is not None else ()
    return float(robot.base_matrix[2, 3]), arm


def _intrinsics(frame: RgbdFrame) -> Intrinsics:
    K, d = frame.K, frame.depth_m()
    return Intrinsics(K[0, 0], K[1, 1], K[0, 2], K[1, 2], d.shape[1], d.shape[0])


def reconstruction_error_mm(
    vertices_world_m: FloatArray, truth: Scene, name: str
) -> dict[str, float]:
    """Distance of the twin's reconstructed surface (its vertices) to the true mesh, mm."""
    obj = truth.objects[name]
    assert obj.mesh is not None
    q = truth.T_world_object(name).inverse().apply(np.asarray(vertices_world_m))
    d = 1000 * np.asarray(obj.mesh.distance_m(q))
    return {
        "mean_mm": float(d.mean()),
        "p95_mm": float(np.percentile(d, 95)),
        "max_mm": float(d.max()),
        "vertices": len(d),
    }


# ----------------------------------------------------------------------- grasp
@dataclass(frozen=True)
class GraspGeometry:
    """Where and how wide to grasp the reconstructed surface (from the twin alone).

    Attributes:
        centre_world_m: (3,) where the TCP goes: over the grasped slice's centre, world, m
            (above a vessel's rim when its pads hold only the rim).
        width_m: the object's width along the closing axis there, m.
        narrowest_m: the width the closing pads end on, m: a non-round slice whose long
            axis is turned more than 30° from the closing axis turns in the pads to its
            narrowest extent; one within 30° is held by its ends (``width_m``), as is a
            round one.
        support_z_m: top of what it stands on, m.
        top_z_m: its highest observed point, m.
        circle: the slice was fitted by a circle (a revolved body).
        vessel: the round body is open at the top (no top face seen): held by its rim.
        hang_drop_m: how far its lowest point may sink if it turns in the grip until it
            hangs below it (0 for a round body held on its axis), m.
    """

    centre_world_m: FloatArray
    width_m: float
    narrowest_m: float
    support_z_m: float
    top_z_m: float
    circle: bool
    vessel: bool = False
    hang_drop_m: float = 0.0

    def to_json(self) -> dict[str, Any]:
        return {
            "centre_world_m": self.centre_world_m.tolist(),
            "width_mm": 1000 * self.width_m,
            "narrowest_mm": 1000 * self.narrowest_m,
            "support_z_m": self.support_z_m,
            "top_z_m": self.top_z_m,
            "circle": self.circle,
            "vessel": self.vessel,
            "hang_drop_mm": 1000 * self.hang_drop_m,
        }


def _circle(xy: FloatArray) -> tuple[FloatArray, float, float]:
    """Kåsa's algebraic circle fit: centre, radius, rms radial residual."""
    A = np.column_stack([2 * xy, np.ones(len(xy))])
    b = (xy**2).sum(axis=1)
    sol, *_ = np.linalg.lstsq(A, b, rcond=None)
    c = sol[:2]
    r = math.sqrt(max(float(sol[2] + c @ c), 0.0))
    res = np.linalg.norm(xy - c, axis=1) - r
    return c, r, float(np.sqrt(np.mean(res**2)))


def _robust_circle(xy: FloatArray, *, tol_m: float = 0.002) -> tuple[FloatArray, float, float]:
    """The circle (radius 8–50 mm) through most slice points within ``tol_m`` — a mug's body
    rather than its handle — from every 7th triple of points in order (deterministic),
    refined by Kåsa's fit on its inliers."""
    n = len(xy)
    best, best_in = None, 0
    idx = np.arange(n)
    for k in range(0, min(n, 600), 1):
        i, j, m = idx[k % n], idx[(k * 7 + n // 3) % n], idx[(k * 13 + 2 * n // 3) % n]
        if len({int(i), int(j), int(m)}) < 3:
            continue
        c, r, _ = _circle(xy[[i, j, m]])
        if not 0.008 <= r <= 0.05:
            continue
        inl = int((np.abs(np.linalg.norm(xy - c, axis=1) - r) < tol_m).sum())
        if inl > best_in:
            best, best_in = (c, r), inl
    if best is None:
        return _circle(xy)
    c, r = best
    for _ in range(2):
        keep = np.abs(np.linalg.norm(xy - c, axis=1) - r) < 2 * tol_m
        if keep.sum() < 10:
            break
        c, r, _ = _circle(xy[keep])
    keep = np.abs(np.linalg.norm(xy - c, axis=1) - r) < 2 * tol_m
    res = np.linalg.norm(xy[keep] - c, axis=1) - r
    if keep.mean() < _CIRCLE_SHARE or _arc_rad(xy[keep] - c) < _CIRCLE_ARC_RAD:
        return c, r, math.inf  # a circle through a few corners or a flat face, not a round body
    return c, r, float(np.sqrt(np.mean(res**2))) if len(res) else math.inf


def _arc_rad(d: FloatArray) -> float:
    """The angle (rad) the directions ``d`` (N, 2) span around their centre."""
    if len(d) < 2:
        return 0.0
    a = np.sort(np.arctan2(d[:, 1], d[:, 0]))
    gaps = np.diff(np.r_[a, a[0] + 2 * np.pi])
    return float(2 * np.pi - gaps.max())


def grasp_geometry(
    vertices_world_m: FloatArray, scene: Scene, *, support_z_m: float
) -> GraspGeometry:
    """The grasp of a reconstructed surface: at 60 % of its height, or higher when that
    is more than 3.5 cm below its top (where the hand would meet the top), centred on the
    circle through most points of that horizontal slice (radius 8–50 mm, 2 mm rms, ≥ 60 %
    of the slice on it, spanning ≥ 120° around its centre) or else on the slice's centroid.

    The arm has no wrist roll: the fingers close across the line from the base, whatever
    the object's yaw, so a grasp avoids what is in their way by its height. A round body
    open at the top (the sensor sees no top face near its axis: a mug) may carry a
    handle on its side — seen (points outside the circle in the pads' way) or hidden on
    its far side, which one sensor never sees — joined to the wall below the rim by at least
    its own thickness: it is held by the top ``_RIM_BAND_M`` (12 mm) of its wall, the
    fingertips above every protrusion seen in the pads' way. 12 mm of pad at 6 N per finger
    and μ ≈ 1 hold 12 N, five times a 0.25 kg mug's weight. A non-round slice (a bracket's
    upright) turned more than 30° from the closing axis turns in the closing pads until
    they hold it by its narrowest extent (nearer the axis the pads hold it by its ends),
    and the object may then turn about the closing axis to hang below the grasp:
    ``hang_drop_m`` bounds how far it sinks (the farthest surface point's distance from the
    grasp point, less the grasp point's height), for the plan to lift that much more.

    Raises:
        MissionError: the surface has too few points above its support, the grasped width
            exceeds the gripper's opening, or a vessel's protrusions leave no rim to hold.
    """
    from teletwin.errors import MissionError

    robot = scene.robot
    v = np.asarray(vertices_world_m, dtype=np.float64)
    v = v[v[:, 2] > support_z_m + 0.005]
    if len(v) < 30:
        raise MissionError(f"grasp: {len(v)} surface points above the support; need ≥ 30")
    top = float(np.percentile(v[:, 2], 99.5))
    # The hand stops ≈ 5 cm above the TCP on whatever it meets: grasp within 3.5 cm of the
    # top (a bottle by its neck), the fingertips clear of the support.
    z = support_z_m + 0.6 * (top - support_z_m)
    z = max(z, top - _PALM_CLEARANCE_M, support_z_m + robot.finger_tip_m + 0.015)
    sl = v[np.abs(v[:, 2] - z) < 0.008]
    if len(sl) < 10:
        sl = v
    xy = sl[:, :2]
    c, r, rms = _robust_circle(xy)
    circle = 0.008 <= r <= 0.05 and rms <= 0.002
    if not circle:
        c = xy.mean(axis=0)
    centre = np.array([c[0], c[1], z])
    y = closing_axis_world(robot, centre)
    vessel, hang_drop = False, 0.0
    if circle:
        width = narrowest = 2 * r
        vessel = _open_at_top(v, c, r, top)
        if vessel:
            tip_z = max(top - _RIM_BAND_M, _protrusion_top_m(v, c, r, y, robot) + _CLEAR_M)
            if tip_z > top - 0.004:
                raise MissionError(
                    f"grasp: a protrusion in the pads' way reaches {1000 * (top - tip_z):.0f} mm"
                    " below the rim; need ≥ 4 mm of rim above it to hold"
                )
            centre = np.array([c[0], c[1], tip_z + robot.finger_tip_m])
        else:
            # Closed at the top (a bottle held by its neck): the pads' lower edges above where
            # the body widens below the slice (a shoulder), so that they meet the straight
            # part squarely, not a sloping face; kept where it leaves ≥ 1 cm of it to hold.
            for _ in range(2):  # the slice's circle again where the pads now are
                tip_z = max(z - robot.finger_tip_m, _widens_below_m(v, c, r, z) + _SHOULDER_CLEAR_M)
                if tip_z > top - _MIN_HOLD_M or tip_z + robot.finger_tip_m <= z:
                    break
                z = tip_z + robot.finger_tip_m
                up = v[np.abs(v[:, 2] - z) < 0.008]
                if len(up) >= 10:
                    c2, r2, rms2 = _robust_circle(up[:, :2])
                    if 0.008 <= r2 <= 0.05 and rms2 <= 0.002:
                        c, r = c2, r2
                centre = np.array([c[0], c[1], z])
                width = narrowest = 2 * r
    else:
        s = (xy - c) @ y[:2]
        width = float(s.max() - s.min())
        thin, long_axis = _principal_extent(xy)
        turns = abs(float(long_axis @ y[:2])) < math.cos(_TURN_RAD)
        narrowest = min(width, thin) if turns else width
        reach = float(np.linalg.norm(v - centre, axis=1).max())
        hang_drop = max(0.0, reach - (z - support_z_m))
    opening = 0.95 * robot.gripper_max_opening_m
    if width > opening - 0.01:
        raise MissionError(
            f"grasp: the object is {1000 * width:.0f} mm wide along the closing axis; the "
            f"gripper opens {1000 * opening:.0f} mm and needs ≥ 5 mm clear on each side"
        )
    return GraspGeometry(centre, width, narrowest, support_z_m, top, circle, vessel, hang_drop)


def _open_at_top(v: FloatArray, c: FloatArray, r: float, top: float) -> bool:
    """Whether the round body (c, r) has no top face: no surface point within half its
    radius of its axis in its top 4 mm (a bottle's cap, seen from above, has; a cup's
    inside lies deep below its rim)."""
    near = v[v[:, 2] > top - 0.004]
    return int((np.linalg.norm(near[:, :2] - c, axis=1) < 0.5 * r).sum()) < 5


def _widens_below_m(v: FloatArray, c: FloatArray, r: float, z_m: float) -> float:
    """The highest height below ``z_m`` at which the round body (c, r) is wider than its
    slice: the top of the highest 1 mm layer (≥ 5 points) whose median distance from the
    axis exceeds r by ``_WIDER_M``, m (−inf if none)."""
    below = v[v[:, 2] < z_m]
    if not len(below):
        return -math.inf
    radial = np.linalg.norm(below[:, :2] - c, axis=1)
    layer = np.floor((z_m - below[:, 2]) / 0.001).astype(np.int64)
    for k in range(int(layer.max()) + 1):
        sel = layer == k
        if int(sel.sum()) >= 5 and float(np.median(radial[sel])) > r + _WIDER_M:
            return z_m - 0.001 * k
    return -math.inf


def _protrusion_top_m(
    v: FloatArray, c: FloatArray, r: float, y: FloatArray, robot: RobotSpec
) -> float:
    """The highest surface point outside the circle (c, r) in the pads' way: within a pad's
    half width (and 5 mm) of the closing axis through c, no farther out than the open pads'
    outer faces (m; −inf if none)."""
    d = v[:, :2] - c
    along = d @ y[:2]
    across = np.abs(d @ np.array([-y[1], y[0]]))
    reach = 0.5 * 0.95 * robot.gripper_max_opening_m + _PAD_THICK_M
    radial = np.linalg.norm(d, axis=1)
    way = (radial > r + _PROTRUDE_M) & (across <= PAD_HALF_WIDTH_M + 0.005)
    way &= np.abs(along) <= reach
    return float(v[way, 2].max()) if way.any() else -math.inf


def _principal_extent(xy: FloatArray) -> tuple[float, FloatArray]:
    """The extent (2nd–98th percentile, m) of the points ``xy`` (N, 2) along their minor
    principal axis, and their major axis (2,) (a unit vector)."""
    d = xy - xy.mean(axis=0)
    _, vecs = np.linalg.eigh(d.T @ d)
    s = d @ vecs[:, 0]
    return float(np.percentile(s, 98) - np.percentile(s, 2)), vecs[:, 1]


def _wp(label: str, p: FloatArray, g: float, dt: float, f: float = 10.0) -> Waypoint:
    return Waypoint(label, (float(p[0]), float(p[1]), float(p[2])), math.pi / 2, g, dt, f)


def feel_gap_m(
    scene: Scene,
    grasp: GraspGeometry,
    *,
    force_n: float = _FEEL_FORCE_N,
    stiffness_n_per_m: float = _OBJECT_STIFFNESS_N_PER_M,
) -> float:
    """The opening the pads close to when feeling the object's width, m: the width the twin
    saw (a round slice's diameter, a non-round one's ``narrowest_m``, a lower bound of what
    the pads will meet) less twice the depth ``force_n`` takes through the pad servo in
    series with the object, less 5 mm, at least 0 — so that both the twin's pads and the
    site's close on the object until their servos hold ``force_n``."""
    kf = scene.robot.finger_stiffness_n_per_m
    k_series = stiffness_n_per_m * kf / (stiffness_n_per_m + kf)
    seen = grasp.width_m if grasp.circle else grasp.narrowest_m
    return max(0.0, seen - 2 * force_n / k_series - _FEEL_MARGIN_M)


def unknown_feel_plan(
    scene: Scene,
    grasp: GraspGeometry,
    *,
    start: tuple[FloatArray, float, float],
    gap_m: float,
    force_n: float = _FEEL_FORCE_N,
) -> Plan:
    """From above: open fully, descend to the grasp point, close to ``gap_m`` (below the
    object's width: :func:`feel_gap_m`) with at most ``force_n`` per finger, and stay there
    (the plan's last target holds) while the gripper's measured opening travels back."""
    robot = scene.robot
    opening = 0.95 * robot.gripper_max_opening_m
    c = grasp.centre_world_m
    above = np.array([c[0], c[1], max(grasp.top_z_m + 0.06, c[2] + 0.10)])
    p0 = start[0]
    d = float(np.linalg.norm(above - p0))
    wps = (
        _wp("approach object", above, opening, max(1.5, 1.875 * d / 0.12)),
        _wp("descend", c, opening, 1.8),
        _wp("feel object", c, gap_m, 1.0, force_n),
    )
    return Plan((float(p0[0]), float(p0[1]), float(p0[2])), start[1], start[2], wps)


def unknown_grasp_plan(
    scene: Scene,
    grasp: GraspGeometry,
    *,
    start: tuple[FloatArray, float, float],
    felt_width_m: float | None = None,
    felt_force_n: float = _FEEL_FORCE_N,
    grip_force_n: float | None = None,
    stiffness_n_per_m: float = _OBJECT_STIFFNESS_N_PER_M,
    lift_m: float = _LIFT_PLAN_M,
    hold_s: float = 4.0,
) -> Plan:
    """Squeeze with ``grip_force_n`` per finger (the pads' servo in series with the object's
    stiffness, as :func:`teletwin.master.grip_opening_m`; default 6 N), lift ``lift_m`` and
    the grasp's ``hang_drop_m`` (as slowly as 6.5 cm in 1.5 s), hold.

    With ``felt_width_m`` (the width the gripper measured, :func:`felt_width_m`, while each
    finger held ``felt_force_n``) the hand is at the grasp point already: it first opens to
    where its servos hold ``felt_force_n`` uncapped (nothing moves), then raises the cap and
    squeezes from that width — the force rises smoothly instead of stepping with the cap.
    Without it the plan first comes from above (open fully, descend) and squeezes from the
    width the twin saw: a round slice's diameter, or a non-round one's narrowest extent less
    1 cm more, its far face being unseen (the gripper's force cap stops it).

    A sheet that turns in the pads (:func:`teletwin.missions.grasp_force.turns_in_grip`) is
    held closed at its grip force (default :data:`_SHEET_GRIP_N`) as the cap, felt or not:
    a sheet that stopped turning part way may turn on when lifted, and closed pads follow it
    where a position short of closed would let it drop."""
    robot = scene.robot
    opening = 0.95 * robot.gripper_max_opening_m
    sheet = not grasp.circle and turns_in_grip(grasp.narrowest_m, grasp.width_m)
    grip = grip_force_n if grip_force_n is not None else _SHEET_GRIP_N if sheet else _GRIP_FORCE_N
    per_side = grip / stiffness_n_per_m + grip / robot.finger_stiffness_n_per_m
    cap = grip if sheet else 2.5 * grip
    take_up = math.nan
    if sheet:
        squeeze = 0.0
    elif felt_width_m is not None:
        squeeze = max(0.0, felt_width_m - 2 * per_side)
        k_felt = felt_force_n / stiffness_n_per_m + felt_force_n / robot.finger_stiffness_n_per_m
        take_up = max(squeeze, felt_width_m - 2 * k_felt)
    else:
        squeeze = max(
            0.0,
            (grasp.width_m if grasp.circle else grasp.narrowest_m)
            - 2 * per_side
            - (0.0 if grasp.circle else _UNSEEN_MARGIN_M),
        )
    c = grasp.centre_world_m
    above = np.array([c[0], c[1], max(grasp.top_z_m + 0.06, c[2] + 0.10)])
    rise = lift_m + grasp.hang_drop_m
    lifted = c + np.array([0.0, 0.0, rise])
    p0 = start[0]
    d = float(np.linalg.norm(above - p0))
    if felt_width_m is None:
        come = (
            _wp("approach object", above, opening, max(1.5, 1.875 * d / 0.12)),
            _wp("descend", c, opening, 1.8),
        )
    elif sheet:
        come = ()  # already closed at the cap
    else:
        come = (_wp("take up", grasp.centre_world_m, take_up, 0.5, felt_force_n),)
    wps = (
        *come,
        _wp("grasp object", c, squeeze, 1.0, cap),
        _wp("settle grasp", c, squeeze, 1.5, cap),
        _wp("lift object", lifted, squeeze, 1.5 * rise / _LIFT_PLAN_M, cap),
        _wp("hold object", lifted, squeeze, hold_s, cap),
    )
    return Plan((float(p0[0]), float(p0[1]), float(p0[2])), start[1], start[2], wps)


# ----------------------------------------------------------------------- the run
def run_unknown_object(
    world: World,
    settings: MissionSettings,
    *,
    step: Callable[[str], Any] | None = None,
) -> dict[str, Any]:
    """Run the mission; returns its metrics (and writes figures to ``settings.out_dir``)."""
    return run_in_session("unknown-object", _unknown_object, world, settings, step=step)


def _ask_frames(session: AnySession, n: int, *, timeout_s: float) -> list[RgbdFrame]:
    """Ask for ``n`` RGB-D frames 0.1 s apart; the ones that arrived, in order."""
    t_req = session.now_s
    for k in range(n):
        session.station.request("request.rgbd")
        if k < n - 1:
            session.run_for(0.1)
    frames: list[RgbdFrame] = []
    last = t_req
    while len(frames) < n:

        def new(last: float = last) -> bool:
            r = session.station.rgbd
            return r is not None and r[0] > last

        if not session.run_until(new, timeout_s=timeout_s):
            break
        r = session.station.rgbd
        assert r is not None
        last = r[0]
        frames.append(r[1])
    return frames


def _mean_rgb(frames: Sequence[RgbdFrame], mask: npt.NDArray[np.bool_]) -> tuple[float, ...]:
    rgb = np.median(frames[0].rgb[mask].reshape(-1, 3), axis=0) / 255.0
    return (float(rgb[0]), float(rgb[1]), float(rgb[2]), 1.0)


def _unknown_object(
    session: AnySession, settings: MissionSettings, *, note: Callable[[str], Any], t_wall: float
) -> dict[str, Any]:
    mission = get_mission("unknown-object")
    world = session.world
    delay = session.config.delay_s
    out = settings.out_dir
    live = settings.live_update
    truth = session.true_scene()
    true_name = next(iter(world.unmodelled), None)
    metrics: dict[str, Any] = {"delay_s": delay, "live_update": live, "object": true_name}
    wait_s = 2 * delay + max(5.0, session.frame_wait_s)

    note("parking the arm out of the RGB-D sensor's view")
    park = park_plan(session, p_world=_PARK_M)
    session.perform(park)
    session.run_for(park.duration_s + delay + 0.5)

    note(f"asking for {LOOK_FRAMES} RGB-D frames over the {delay:g} s link")
    frames = _ask_frames(session, LOOK_FRAMES, timeout_s=wait_s)
    metrics["frames_used"] = len(frames)
    if not frames:
        metrics.update({"success": False, "failure": "no RGB-D frame arrived"})
        return metrics
    camera = session.twin.scene.camera(frames[0].sensor)
    intr = _intrinsics(frames[0])
    depths = [np.asarray(fr.depth_m(), dtype=np.float64) for fr in frames]
    twin_meshes = scene_meshes(session.twin.scene)
    floor_z_m, arm = _surroundings(session)
    first = detect_changes(depths[0], twin_meshes, camera, floor_z_m=floor_z_m, robot=arm)
    metrics["changes_first_frame"] = [str(f) for f in first.findings]
    region = object_region(first, depths[0], camera, session.twin.scene)
    if region is None:
        metrics.update({"success": False, "failure": "no unmodelled object on a support"})
        return metrics
    mask, support_z = region
    lo, hi = _region_box(mask, depths[0], camera, support_z)
    note(f"fusing the unmodelled region into a TSDF ({1000 * VOXEL_M:.0f} mm voxels)")
    volume = TsdfVolume(lo, hi, voxel_m=VOXEL_M)
    for fr, d in zip(frames, depths, strict=True):
        volume.integrate(np.where(mask, d, 0.0), intr, fr.T_world_sensor)
    field = volume.field()
    mesh = extract_mesh(field)
    rgba = _mean_rgb(frames, mask)

    def place(mesh_world: Any) -> None:
        session.twin.scene = session.twin.scene.with_mesh_object(
            TWIN_OBJECT,
            mesh_world.vertices_world_m,
            mesh_world.faces,
            rgba=rgba,  # type: ignore[arg-type]
            stiffness_n_per_m=_OBJECT_STIFFNESS_N_PER_M,
        )
        session.station.refresh_twin()

    place(mesh)
    publish(
        session,
        "/twin/changes",
        {
            "event": f"something unmodelled, fused into the twin as {TWIN_OBJECT!r}",
            "findings": [str(f) for f in first.findings],
            "mesh_vertices": len(mesh.vertices_world_m),
        },
    )
    note(f"the twin has the object: a mesh of {len(mesh.faces)} triangles")
    if true_name is not None:
        metrics["reconstruction"] = reconstruction_error_mm(mesh.vertices_world_m, truth, true_name)
        metrics["reconstruction"]["frames"] = len(frames)

    # The site moves its known box, unseen by the master (embedded site only).
    moved = _move_known_object(session, settings.seed)
    metrics["moved_object"] = moved
    report4: ChangeReport | None = None
    if moved is not None:
        note("asking for a frame: has anything changed?")
        nxt = _ask_frames(session, 1, timeout_s=wait_s)
        if nxt:
            fr4 = nxt[0]
            d4 = np.asarray(fr4.depth_m(), dtype=np.float64)
            floor_z_m, arm = _surroundings(session)
            report4 = detect_changes(
                d4, scene_meshes(session.twin.scene), camera, floor_z_m=floor_z_m, robot=arm
            )
            found = [f for f in report4.of_kind("moved") if f.object == MOVED_OBJECT]
            moved["detected_in_frame"] = 1 if found else None
            moved["findings"] = [str(f) for f in report4.findings]
            for f in report4.findings:
                note(f"change: {f}")
            T_true = moved.pop("_T_true")
            if found and live:
                T_twin = session.twin.scene.T_world_object(MOVED_OBJECT)
                try:
                    res = repose_object(
                        found[0],
                        d4,
                        camera,
                        scene_meshes(session.twin.scene),
                        T_twin,
                        np.random.default_rng(settings.seed),
                    )
                except TeletwinError as exc:
                    moved["repose_failure"] = str(exc)
                else:
                    _apply_pose(session, MOVED_OBJECT, res.T_world_object)
                    note(
                        f"the twin's {MOVED_OBJECT} re-posed by ICP (rms {1000 * res.rms_m:.1f} mm)"
                    )
                    publish(
                        session,
                        "/twin/changes",
                        {"event": f"object {MOVED_OBJECT} moved", "rms_m": res.rms_m},
                    )
                # The new frame also refines the object (before the hand is near it).
                volume.integrate(np.where(mask, d4, 0.0), intr, fr4.T_world_sensor)
                mesh = extract_mesh(volume.field())
                place(mesh)
                metrics["frames_used"] += 1
                if true_name is not None:
                    metrics["reconstruction"] = reconstruction_error_mm(
                        mesh.vertices_world_m, truth, true_name
                    )
                    metrics["reconstruction"]["frames"] = LOOK_FRAMES + 1
            moved.update(_pose_error(session.twin.scene.T_world_object(MOVED_OBJECT), T_true))
        else:
            moved.pop("_T_true", None)
            moved["detected_in_frame"] = None

    try:
        grasp = grasp_geometry(mesh.vertices_world_m, session.twin.scene, support_z_m=support_z)
    except TeletwinError as exc:
        metrics.update({"success": False, "failure": f"no grasp: {exc}"})
        return metrics
    metrics["grasp"] = grasp.to_json()
    scene = session.twin.scene
    sheet = turns_in_grip(grasp.narrowest_m, grasp.width_m)
    tap = GraspForce(
        mesh.vertices_world_m,
        grasp.centre_world_m,
        closing_axis_world(scene.robot, grasp.centre_world_m),
        revolved=grasp.circle,
        stiffness_n_per_m=_series_stiffness(scene),
        force_cap_n=2.5 * _GRIP_FORCE_N,
        pad_half_width_m=PAD_HALF_WIDTH_M,
        pad_below_m=scene.robot.finger_tip_m,
        pad_above_m=TCP_FROM_PALM_M,
    )  # a sheet's seen footprint (its diagonal, before it turns) until the gripper feels it
    taps = getattr(session, "taps", None)
    if taps is not None:
        taps.append(tap)
    t_plan = session.now_s
    tap.on = True
    # A sheet is felt, and held, at its grip force (see _SHEET_GRIP_N); a body gently.
    feel_n = _SHEET_GRIP_N if sheet else _FEEL_FORCE_N
    note("closing gently on the twin's object: the gripper measures its width")
    gap = feel_gap_m(scene, grasp, force_n=feel_n)
    feel = unknown_feel_plan(
        scene, grasp, start=session.current_target(), gap_m=gap, force_n=feel_n
    )
    t_grasp_wp = t_plan + sum(w.duration_s for w in feel.waypoints[:2])
    session.perform(feel)
    felt = _feel_width(
        session,
        t_plan + feel.duration_s,
        gap,
        feel_n,
        timeout_s=feel.duration_s + wait_s + _FEEL_SETTLE_S + 3.0,
    )
    metrics["felt"] = felt
    width = felt.get("width_m") if felt is not None else None
    if felt is not None and width is not None:
        tap.feel(width)
        note(f"the gripper felt the object {1000 * width:.1f} mm wide; the twin takes it")
        publish(session, "/twin/changes", {"event": "object width felt", **felt})
    note("grasping and lifting the twin's object; the site follows τ later")
    plan = unknown_grasp_plan(
        scene,
        grasp,
        start=session.current_target(),
        felt_width_m=width,
        felt_force_n=feel_n,
    )
    op = session.perform(plan)
    session.run_for(plan.duration_s + delay + 0.5)

    tau = session.station.phantom.tau_s or delay
    judge = mission.judge
    end = {
        "t_plan_s": t_plan,
        "t_grasp_s": t_grasp_wp,
        "plan_end_s": op.end_s,
        "tau_s": tau,
        "object": true_name,
        "object_lift_m": judge.object_lift_m,
        "object_hold_s": judge.object_hold_s,
        "finger_force_limit_n": world.scene.robot.finger_force_limit_n,
        "wrist_force_limit_n": session.force_limit_n,
        "link": session.link_counters(),
        "sim_s": session.now_s,
        "wall_s": time.perf_counter() - t_wall,
        # a model change under the hand moves the virtual force at a bounded rate
        # (grasp_force); in the end snapshot, so that a replay reports it too
        "model_update": {
            "updates_in_contact": tap.updates_in_contact,
            "max_rate_n_per_s": tap.max_model_rate_n_per_s,
            "bound_n_per_s": tap.max_rate_n_per_s,
        },
    }
    # The virtual grasp force is the tap's, not the master log's: recorded for the replay.
    vt, vf = np.asarray(tap.t_s), np.asarray(tap.finger_n).reshape(-1, 2)
    publish(session, GRASP_FORCE_TOPIC, {"t_s": vt, "finger_n": vf})
    maps = residual_maps(first, report4)
    publish(session, RESIDUAL_TOPIC, maps)  # the frames are not recorded: their residuals are
    final, series = unknown_object_final(finish_run(session, metrics, end), vt, vf)
    if out is not None and series is not None:
        grasp_force_figure(vt - t_plan, series, out / "force.png", end["finger_force_limit_n"])
    metrics.update(final)
    if out is not None:
        residual_figure(maps, out / "residual.png")
        if true_name is not None:
            mesh_vs_truth_figure(mesh.vertices_world_m, truth, true_name, out / "mesh_vs_truth.png")
    return metrics


def _feel_width(
    session: AnySession, t_still_s: float, gap_m: float, force_n: float, *, timeout_s: float
) -> dict[str, Any] | None:
    """The object's width from the gripper's measured opening once the feel has settled.

    The feel's command is constant from master time ``t_still_s``; the site carries it out τ̂
    later, and its first state at least ``_FEEL_SETTLE_S`` after that (executing that
    command) whose opening has moved by no more than ``_FEEL_STILL_M`` over the
    ``_FEEL_STEADY_S`` before it is what counts (a sheet may still be turning). The
    opening ``O`` it reports is the object's width less the pads' depth in it
    when the pads' servos hold ``force_n`` — which they do when ``O`` is more than their
    deflection at the cap beyond the commanded ``gap_m``; otherwise the fingers stopped on
    nothing (or on less than the cap) and no width is learnt (``width_m`` None).

    Returns:
        None when no such state arrived within ``timeout_s``, else the opening, whether the
        servos were at their cap, and ``width_m``.
    """
    st = session.station
    tau = st.tau_s or session.config.delay_s
    seen: list[tuple[float, float]] = []  # (state time, opening) since the feel held still

    def settled() -> bool:
        s, t = st.state, st.state_master_t_s
        if s is None or t is None or s.executed_command_t_s is None:
            return False
        if s.executed_command_t_s < t_still_s or t < t_still_s + tau:
            return False
        if not seen or t > seen[-1][0]:
            seen.append((t, float(s.gripper_opening_m)))
        recent = [o for ts, o in seen if ts >= t - _FEEL_STEADY_S]
        return (
            t >= t_still_s + tau + _FEEL_SETTLE_S
            and seen[0][0] <= t - _FEEL_STEADY_S
            and max(recent) - min(recent) <= _FEEL_STILL_M
        )

    if not session.run_until(settled, timeout_s=timeout_s) or st.state is None:
        return None
    opening = float(st.state.gripper_opening_m)
    robot = session.twin.scene.robot
    at_cap = opening - gap_m >= 2 * force_n / robot.finger_stiffness_n_per_m + _SATURATED_M
    width = felt_width_m(opening, force_n, _OBJECT_STIFFNESS_N_PER_M) if at_cap else None
    return {
        "opening_mm": 1000 * opening,
        "gap_mm": 1000 * gap_m,
        "force_n": force_n,
        "at_cap": at_cap,
        "width_m": width,
        "t_s": st.state_master_t_s,
    }


def _series_stiffness(scene: Scene) -> float:
    """The pad servo in series with the object's contact: what a pad pushed δ in feels per m."""
    kf = scene.robot.finger_stiffness_n_per_m
    k = _OBJECT_STIFFNESS_N_PER_M
    return k * kf / (k + kf)


def _move_known_object(session: AnySession, seed: int) -> dict[str, Any] | None:
    """Move the site's known box 2–4 cm and up to 8° (the referee's act; embedded site only)."""
    site = getattr(session, "site", None)
    if site is None or not hasattr(site, "move_object"):
        return None
    rng = np.random.default_rng([seed, 14])
    dist = rng.uniform(0.02, 0.04)
    ang = rng.uniform(-np.pi, np.pi)
    dyaw = math.radians(rng.uniform(-8.0, 8.0))
    T_before = session.twin.scene.T_world_object(MOVED_OBJECT)
    T_new = site.move_object(
        MOVED_OBJECT, dx_m=dist * math.cos(ang), dy_m=dist * math.sin(ang), dyaw_rad=dyaw
    )
    return {
        "name": MOVED_OBJECT,
        "moved_mm": 1000 * dist,
        "turned_deg": math.degrees(dyaw),
        "t_s": session.now_s,
        "_T_true": T_new,
        **{f"before_{k}": v for k, v in _pose_error(T_before, T_new).items()},
    }


def _pose_error(T_twin: SE3, T_true: SE3) -> dict[str, float]:
    dp = T_twin.translation() - T_true.translation()
    R = T_twin.rotation().as_matrix().T @ T_true.rotation().as_matrix()
    ang = math.degrees(math.acos(max(-1.0, min(1.0, (np.trace(R) - 1) / 2))))
    return {"pose_error_mm": 1000 * float(np.linalg.norm(dp)), "pose_error_deg": ang}


def _apply_pose(session: AnySession, name: str, T: SE3) -> None:
    p = T.translation()
    yaw = T.rotation().as_rpy_radians()[2]
    vals = {
        f"{name}.position.x": float(p[0]),
        f"{name}.position.y": float(p[1]),
        f"{name}.position.z": float(p[2]),
        f"{name}.yaw": float(yaw),
    }
    session.twin.scene = session.twin.scene.with_values(vals, where="change detection")
    session.station.refresh_twin()


# ----------------------------------------------------------------------- figures
_Z_STEP = 0.1
"""The residual maps are recorded in steps of 0.1 σ_z, clipped to ±10 σ_z (int8; −128 where
a pixel was not compared): what the figure shows, at a tenth of the float map's size."""


def residual_maps(first: ChangeReport, later: ChangeReport | None) -> dict[str, Any]:
    """The residual maps the figure shows, as recorded on :data:`RESIDUAL_TOPIC`: per frame
    its title, shape, z-score (``int8`` steps of :data:`_Z_STEP`, base64) and the pixels
    nearer than the twin (packed bits, base64)."""
    reps = [("first frame: the object is unmodelled", first)]
    if later is not None:
        reps.append(("after the site moved its box", later))
    panels = []
    for title, rep in reps:
        q = np.round(np.clip(rep.z_score, -10, 10) / _Z_STEP).astype(np.int8)
        q[~rep.compared] = -128
        panels.append(
            {
                "title": title,
                "shape": list(q.shape),
                "z_steps": base64.b64encode(q.tobytes()).decode("ascii"),
                "closer": base64.b64encode(np.packbits(rep.closer).tobytes()).decode("ascii"),
            }
        )
    return {"panels": panels}


def residual_figure(maps: dict[str, Any], path: Path) -> None:
    """The residual maps of :func:`residual_maps` (the live run's figure and the replay's)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = maps["panels"]
    fig, axes = plt.subplots(1, len(panels), figsize=(6 * len(panels), 4.6), squeeze=False)
    for ax, panel in zip(axes[0], panels, strict=True):
        shape = tuple(panel["shape"])
        q = np.frombuffer(base64.b64decode(panel["z_steps"]), dtype=np.int8).reshape(shape)
        closer = np.unpackbits(
            np.frombuffer(base64.b64decode(panel["closer"]), dtype=np.uint8),
            count=math.prod(shape),
        ).reshape(shape)
        z = np.where(q == -128, np.nan, q * _Z_STEP)
        title = panel["title"]
        im = ax.imshow(z, cmap="coolwarm", vmin=-10, vmax=10)
        ax.contour(closer, levels=[0.5], colors="k", linewidths=0.5)
        ax.set_title(title, fontsize=9)
        ax.set_axis_off()
        fig.colorbar(im, ax=ax, fraction=0.04, label="residual / σ_z (measured − twin)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def mesh_vs_truth_figure(vertices_world_m: FloatArray, truth: Scene, name: str, path: Path) -> None:
    """The twin's mesh beside the true mesh (the live run's figure and the replay's)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    obj = truth.objects[name]
    assert obj.mesh is not None
    true_v = truth.T_world_object(name).apply(obj.mesh.vertices_m)
    err = reconstruction_error_mm(vertices_world_m, truth, name)
    fig = plt.figure(figsize=(10, 4.6))
    for k, (title, v, colour) in enumerate(
        (
            (f"true mesh ({name}, the referee's)", true_v, "0.4"),
            (
                f"twin's mesh: mean {err['mean_mm']:.2f} mm, p95 {err['p95_mm']:.2f} mm",
                vertices_world_m,
                "tab:red",
            ),
        )
    ):
        ax = fig.add_subplot(1, 2, k + 1, projection="3d")
        ax.scatter(v[:, 0], v[:, 1], v[:, 2], s=1, c=colour)  # pyright: ignore[reportArgumentType]
        ax.set_title(title, fontsize=9)
        c = true_v.mean(axis=0)
        h = 0.6 * float(np.ptp(true_v, axis=0).max())
        ax.set_xlim(c[0] - h, c[0] + h)
        ax.set_ylim(c[1] - h, c[1] + h)
        ax.set_zlim(c[2] - h, c[2] + h)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def grasp_force_figure(t_s: FloatArray, series: Any, path: Path, full_scale_n: float) -> None:
    """The virtual (TSDF contact) vs measured grasp force figure (the live run's and the
    replay's): ``t_s`` since the grasp plan's start, ``series`` from the force comparison."""
    from teletwin.report import plot_forces

    v, m, settled = series
    plot_forces(
        t_s,
        v,
        m,
        path,
        full_scale_n=full_scale_n,
        settled=settled,
        title="grasp force per finger: virtual (TSDF contact) vs measured (site, at t + τ)",
    )
