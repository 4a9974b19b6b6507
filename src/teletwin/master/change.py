"""Change detection: a Kinect frame against the twin's depth from the same calibrated camera.

Per pixel, the residual ``r = D_measured − D_twin`` is compared with what the sensor's noise
explains: σ(u) = sqrt(σ_z,total(D_twin)² + σ_model²), with σ_z,total the Kinect v1 axial noise
and disparity quantisation (Nguyen et al. 2012; :func:`teletwin.camera.sigma_z_total_m`) and
σ_model what the calibrated twin itself is good to. A pixel is

* **closer** when ``r < −k σ``: something is in front of every surface the twin has there;
* **farther** when ``r > +k σ``: the twin's surface there is not where the sensor sees.

Pixels within ``edge_px`` of a depth discontinuity of the twin's image are not compared (a
sub-pixel calibration error there is a metre of residual), nor pixels without a reading.
Where the twin has no surface at all, any reading is *closer*. Two things the twin's meshes
leave out can be given so that they are not reported as unmodelled: the site's floor (a
horizontal plane, rendered into the twin's depth where no mesh is) and the arm at its
measured joints (readings within its links' capsules, :func:`robot_capsules`, are not
compared).

Findings, from the connected components (8-neighbour) of those masks:

* ``moved`` — object X's own pixels read *farther* (≥ ``min_fraction`` of the X pixels
  compared and ≥ ``min_pixels``), and a *closer* component lies within ``reach_m`` of X's
  expected position: X went there (the component's centroid is its new approximate place);
* ``missing`` — as above with no such component;
* ``unmodelled`` — every *closer* component of ≥ ``min_pixels`` not claimed by a moved
  object, at the median of its back-projected points.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal, cast

import numpy as np
import numpy.typing as npt
from scipy import ndimage

from teletwin.camera import Camera, sigma_z_total_m
from teletwin.errors import MasterError
from teletwin.render import DepthRender, Mesh, render_depth
from teletwin.scene import RobotSpec, forward_kinematics

__all__ = [
    "Capsule",
    "ChangeFinding",
    "ChangeOptions",
    "ChangeReport",
    "compare_depth",
    "detect_changes",
    "robot_capsules",
]

FloatArray = npt.NDArray[np.float64]
ChangeKind = Literal["moved", "missing", "unmodelled"]

_EDGE_JUMP_FRACTION = 0.04  # a neighbour this much nearer/farther (of the depth) is an edge
# Radii of the arm's capsules from its mount up (pedestal, upper arm, forearm, hand + gripper):
# the simulated arm's geoms (0.09, 0.04, 0.033, 0.028 m; the gripper 0.06 wide with open
# fingers) plus 3 cm for the Kinect's noise and the delayed joints of a still arm.
_ROBOT_RADII_M = (0.12, 0.07, 0.065, 0.10)


@dataclass(frozen=True)
class Capsule:
    """Points within ``radius_m`` of the segment from ``a_world_m`` to ``b_world_m``."""

    a_world_m: tuple[float, float, float]
    b_world_m: tuple[float, float, float]
    radius_m: float

    def contains(self, p_world_m: FloatArray) -> npt.NDArray[np.bool_]:
        """(N,) which of the (N, 3) points lie inside."""
        a, b = np.asarray(self.a_world_m), np.asarray(self.b_world_m)
        ab = b - a
        t = np.clip(((p_world_m - a) @ ab) / max(float(ab @ ab), 1e-12), 0.0, 1.0)
        d = p_world_m - (a + t[:, None] * ab)
        return np.einsum("ij,ij->i", d, d) <= self.radius_m**2


def robot_capsules(spec: RobotSpec, q_rad: npt.ArrayLike) -> tuple[Capsule, ...]:
    """The arm at joints ``q_rad`` as capsules along its links, for :func:`compare_depth`.

    From the mount (the pedestal's foot) to the shoulder, shoulder to elbow, elbow to wrist
    and wrist to the TCP, each as wide as that link of the arm with room for the gripper,
    the sensor's noise and a few mm of lag in the delayed joints.
    """
    frames = forward_kinematics(spec, q_rad).as_matrix()[:, :3, 3]
    mount = spec.base_matrix[:3, 3]
    ends = [mount, frames[1], frames[2], frames[3], frames[4]]

    def xyz(p: FloatArray) -> tuple[float, float, float]:
        return float(p[0]), float(p[1]), float(p[2])

    return tuple(
        Capsule(xyz(a), xyz(b), r)
        for a, b, r in zip(ends[:-1], ends[1:], _ROBOT_RADII_M, strict=True)
    )


def _floor_depth(camera: Camera, floor_z_m: float) -> FloatArray:
    """(H, W) camera-z depth of the plane z = floor_z_m along each pixel's ray; 0 = not seen."""
    h, w = camera.intrinsics.height, camera.intrinsics.width
    vv, uu = np.mgrid[0:h, 0:w]
    pixels = np.stack([uu, vv], axis=-1).astype(np.float64)
    rays_world = camera.T_world_camera.rotation().apply(camera.intrinsics.rays(pixels))
    origin_z = float(camera.T_world_camera.translation()[2])
    dz = rays_world[..., 2]  # the rays have camera z = 1, so t along them is camera z
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (floor_z_m - origin_z) / dz
    return np.where(np.isfinite(t) & (t > 0), t, 0.0)


@dataclass(frozen=True)
class ChangeOptions:
    """Thresholds of :func:`compare_depth`.

    Attributes:
        k_sigma: a residual beyond ``k σ`` is a change (4: 6e-5 of noise pixels per side).
        sigma_model_m: 1-σ of the twin's own depth error (calibration, design data), metres.
        edge_px: pixels this close to a depth edge of the twin's image are not compared.
        min_pixels: smaller components are noise, not findings.
        min_fraction: share of an object's compared pixels that must read farther. Small,
            because only a surface that went away reads farther (an occluder reads closer),
            and a 3 cm move towards the camera uncovers only a thin strip behind the object.
        reach_m: a closer component within this distance of a changed object's expected
            centroid is taken to be that object, moved.
    """

    k_sigma: float = 4.0
    sigma_model_m: float = 0.002
    edge_px: int = 2
    min_pixels: int = 40
    min_fraction: float = 0.05
    reach_m: float = 0.25

    def __post_init__(self) -> None:
        if not (self.k_sigma > 0 and self.sigma_model_m >= 0 and self.edge_px >= 0):
            raise MasterError(
                f"ChangeOptions: need k_sigma > 0, sigma_model_m ≥ 0, edge_px ≥ 0; got "
                f"{self.k_sigma}, {self.sigma_model_m}, {self.edge_px}"
            )
        if not (self.min_pixels >= 1 and 0 < self.min_fraction <= 1 and self.reach_m > 0):
            raise MasterError(
                f"ChangeOptions: need min_pixels ≥ 1, 0 < min_fraction ≤ 1, reach_m > 0; got "
                f"{self.min_pixels}, {self.min_fraction}, {self.reach_m}"
            )


@dataclass(frozen=True, eq=False)
class ChangeFinding:
    """One change between the twin and the site.

    Attributes:
        kind: ``"moved"``, ``"missing"`` or ``"unmodelled"``.
        object: the twin object concerned (None for ``"unmodelled"``).
        position_world_m: (3,) where it is now (moved, unmodelled: median of the component's
            back-projected points) or was expected (missing: of its expected points), metres.
        n_pixels: pixels behind the finding (the component's, or the object's farther ones).
        label: the component's label in :attr:`ChangeReport.labels` (0 for ``"missing"``).
    """

    kind: ChangeKind
    object: str | None
    position_world_m: FloatArray
    n_pixels: int
    label: int

    def __post_init__(self) -> None:
        p = np.array(self.position_world_m, dtype=np.float64)
        p.flags.writeable = False
        object.__setattr__(self, "position_world_m", p)

    def __str__(self) -> str:
        x, y, z = (float(v) for v in self.position_world_m)
        where = f"({x:.3f}, {y:.3f}, {z:.3f}) m"
        if self.kind == "unmodelled":
            return f"something unmodelled at {where}"
        if self.kind == "moved":
            return f"object {self.object} moved (now near {where})"
        return f"object {self.object} missing (expected at {where})"


@dataclass(frozen=True, eq=False)
class ChangeReport:
    """A frame compared with the twin.

    Attributes:
        residual_m: (H, W) measured − twin depth, metres; 0 where not compared.
        z_score: (H, W) residual / σ; 0 where not compared.
        compared: (H, W) bool, the pixels that were compared.
        closer, farther: (H, W) bool, pixels beyond ``−k σ`` / ``+k σ``.
        labels: (H, W) int32 connected components of ``closer`` (0 = none).
        findings: what changed, moved objects first, then missing, then unmodelled.
    """

    residual_m: FloatArray
    z_score: FloatArray
    compared: npt.NDArray[np.bool_]
    closer: npt.NDArray[np.bool_]
    farther: npt.NDArray[np.bool_]
    labels: npt.NDArray[np.int32]
    findings: tuple[ChangeFinding, ...]

    def __post_init__(self) -> None:
        for name in ("residual_m", "z_score", "compared", "closer", "farther", "labels"):
            a = np.array(getattr(self, name))
            a.flags.writeable = False
            object.__setattr__(self, name, a)

    def of_kind(self, kind: ChangeKind) -> list[ChangeFinding]:
        return [f for f in self.findings if f.kind == kind]


def _depth_edges(depth_m: FloatArray, radius_px: int) -> npt.NDArray[np.bool_]:
    """Pixels within ``radius_px`` of a depth discontinuity (or a surface/no-surface border)."""
    z = depth_m
    edge = np.zeros(z.shape, dtype=bool)
    for axis in (0, 1):
        a = np.take(z, np.arange(z.shape[axis] - 1), axis=axis)
        b = np.take(z, np.arange(1, z.shape[axis]), axis=axis)
        jump = (np.abs(a - b) > _EDGE_JUMP_FRACTION * np.minimum(a, b)) | ((a > 0) != (b > 0))
        sl_a = [slice(None)] * 2
        sl_b = [slice(None)] * 2
        sl_a[axis] = slice(0, -1)
        sl_b[axis] = slice(1, None)
        edge[tuple(sl_a)] |= jump
        edge[tuple(sl_b)] |= jump
    if radius_px > 1:
        edge = np.asarray(ndimage.binary_dilation(edge, iterations=radius_px - 1), dtype=bool)
    return edge


def compare_depth(
    measured_depth_m: npt.ArrayLike,
    twin: DepthRender,
    camera: Camera,
    *,
    options: ChangeOptions | None = None,
    floor_z_m: float | None = None,
    robot: Sequence[Capsule] = (),
) -> ChangeReport:
    """Compare a measured depth frame with the twin's rendered depth from the same camera.

    Args:
        measured_depth_m: (H, W) sensor depth, metres, 0 = no reading.
        twin: the twin's depth from ``camera`` (:func:`teletwin.render.render_depth`).
        camera: the calibrated depth camera (its pose places findings in the world).
        options: thresholds.
        floor_z_m: the site's floor, the plane z = floor_z_m of the world, seen where no
            mesh of the twin is (None: the twin has no floor).
        robot: the arm (:func:`robot_capsules` at its measured joints); readings inside
            are not compared.

    Raises:
        MasterError: the frame and the render differ in size, or the frame has NaN.
    """
    opt = options or ChangeOptions()
    d = np.asarray(measured_depth_m, dtype=np.float64)
    e = np.asarray(twin.depth_m, dtype=np.float64)
    if d.shape != e.shape or d.shape != (camera.intrinsics.height, camera.intrinsics.width):
        raise MasterError(
            f"compare_depth: frame {d.shape}, twin render {e.shape} and camera "
            f"{camera.name!r} ({camera.intrinsics.height}, {camera.intrinsics.width}) must agree"
        )
    if not np.all(np.isfinite(d)):
        raise MasterError("compare_depth: the measured depth has NaN/inf; invalid must be 0")
    if floor_z_m is not None:
        e = np.where(e > 0, e, _floor_depth(camera, floor_z_m))
    has_reading = d > 0
    has_model = e > 0
    compared = has_reading & ~_depth_edges(e, opt.edge_px)
    if robot:
        vr, ur = np.nonzero(compared)
        p = camera.back_project(np.stack([ur, vr], axis=1).astype(np.float64), d[vr, ur])
        inside = np.zeros(len(p), dtype=bool)
        for c in robot:
            inside |= c.contains(p)
        compared[vr[inside], ur[inside]] = False
    sigma = np.sqrt(sigma_z_total_m(np.where(has_model, e, d)) ** 2 + opt.sigma_model_m**2)
    residual = np.where(compared & has_model, d - e, 0.0)
    z = np.where(compared & has_model, residual / sigma, 0.0)
    closer = compared & ((z < -opt.k_sigma) | ~has_model)
    farther = compared & has_model & (z > opt.k_sigma)
    labelled = cast(
        tuple[npt.NDArray[np.int32], int], ndimage.label(closer, structure=np.ones((3, 3)))
    )
    labels = np.asarray(labelled[0], dtype=np.int32)
    n_labels = int(labelled[1])

    v_all, u_all = np.nonzero(labels > 0)
    points = camera.back_project(
        np.stack([u_all, v_all], axis=1).astype(np.float64), d[v_all, u_all]
    )
    lab_all = labels[v_all, u_all]
    sizes = np.bincount(lab_all, minlength=n_labels + 1)
    centres: dict[int, FloatArray] = {}
    for lab in np.flatnonzero(sizes >= opt.min_pixels):
        if lab == 0:
            continue
        centres[int(lab)] = np.median(points[lab_all == lab], axis=0)

    findings_moved: list[ChangeFinding] = []
    findings_missing: list[ChangeFinding] = []
    claimed: set[int] = set()
    for name in dict.fromkeys(twin.objects):
        own = twin.object_mask(name) & compared
        n_own = int(own.sum())
        n_far = int((own & farther).sum())
        if n_far < opt.min_pixels or n_far < opt.min_fraction * n_own:
            continue
        vv, uu = np.nonzero(own)
        expected = np.median(
            camera.back_project(np.stack([uu, vv], axis=1).astype(np.float64), e[vv, uu]), axis=0
        )
        near = [
            (float(np.linalg.norm(c - expected)), lab)
            for lab, c in centres.items()
            if lab not in claimed and np.linalg.norm(c - expected) <= opt.reach_m
        ]
        if near:
            _, lab = min(near)
            claimed.add(lab)
            findings_moved.append(ChangeFinding("moved", name, centres[lab], int(sizes[lab]), lab))
        else:
            findings_missing.append(ChangeFinding("missing", name, expected, n_far, 0))
    unmodelled = [
        ChangeFinding("unmodelled", None, c, int(sizes[lab]), lab)
        for lab, c in sorted(centres.items())
        if lab not in claimed
    ]
    return ChangeReport(
        residual_m=residual,
        z_score=z,
        compared=compared,
        closer=closer,
        farther=farther,
        labels=labels,
        findings=(*findings_moved, *findings_missing, *unmodelled),
    )


def detect_changes(
    measured_depth_m: npt.ArrayLike,
    meshes: Sequence[Mesh],
    camera: Camera,
    *,
    options: ChangeOptions | None = None,
    floor_z_m: float | None = None,
    robot: Sequence[Capsule] = (),
) -> ChangeReport:
    """Render the twin's ``meshes`` from ``camera`` and :func:`compare_depth` the frame with it."""
    return compare_depth(
        measured_depth_m,
        render_depth(meshes, camera),
        camera,
        options=options,
        floor_z_m=floor_z_m,
        robot=robot,
    )
