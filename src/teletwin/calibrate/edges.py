"""Calibration without clicks from the model's edges (Oyama §5, "automatic matching through
image awareness based on known data"; the moving-edges idea of ViSP's model-based tracker).

At the current estimate the model's visible edges are projected and sampled (the sampler
is passed in: :func:`teletwin.render.visible_edge_samples`, occlusion included). From each
sample the image is searched along the edge's normal for the gradient of the edge's
polarity — the sign most of its neighbours along the edge see, so a bright-on-dark edge is
not pulled onto a dark-on-bright one next to it. The found points give point-to-line
residuals ``r = nᵀ (π(x) − u_found) / σ`` (Oyama eq. 3 with a line instead of a point),
weighted by Tukey's biweight with the scale re-estimated (MAD) each pass, and the weighted
LM takes two steps on the named pose parameters of all cameras' samples at once; then the
samples are projected again, searched again, until the estimate stops moving. The
visibility test (occlusion, back faces) and the sampling run again only when the model has
moved more than ``resample_px`` in the image since they last ran: re-projecting fixed
samples is cheap, finding the visible edges is not. The finest level ends only on a pass
over edges drawn at its estimate, and only when that pass moves the estimate by less than
its sigma: a fixed point of re-projected samples (visibility and a cylinder's limbs of some
passes before) need not be one of the model's edges. Coarse to fine: an image pyramid (of
the part of each image around the model), the search range shrinking with the level, so
the design data's few-centimetre error is inside the basin of the coarsest level.

A cylinder's limbs are not where the model draws them: shading darkens a limb, which moves
the image gradient's peak outward (on the bench's rendered handle 0.2-0.25 px in the left
camera, 0.16 px in the right; the box's edges 0.02 px). Taken up by the pose, that reads as
a wider, nearer handle (0.8 mm along the line of sight). When two or more cameras see the
model and only poses are estimated, each camera's limb offset — px outward of the model's
limb, the same for all of that camera's limb samples — is estimated with the pose, a
nuisance parameter with a 1 px prior (``EdgeOptions.limb_offset_px``): the cameras' views
of the handle's centre line fix its distance, so its apparent width need not. One camera
alone does not estimate it (there the width is much of what fixes the distance).

σ of the estimate is ``s² (JᵀWJ)⁻¹`` from the final residuals, with each edge sample's
weight divided by the variance inflation of the residuals' correlation along its edge
(samples along one edge share the blur and the rendering of that edge), marginal over the
limb offsets.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np
import numpy.typing as npt

from teletwin.calibrate.correspondences import Correspondence
from teletwin.calibrate.lm import COMPILED_STOPS, LMResult, levenberg_marquardt
from teletwin.calibrate.model import (
    MeasurementModel,
    camera_arrays,
    camera_transforms,
    rpy_matrix_and_derivatives,
)
from teletwin.calibrate.observability import analyse
from teletwin.calibrate.solve import (
    CalibrationResult,
    ParameterEstimate,
    PointResidual,
    StartOutcome,
    _judge,
)
from teletwin.camera import Camera
from teletwin.errors import CalibrationError, SceneError
from teletwin.geometry import SE3
from teletwin.scene import Geom, Scene, mount_values_to_T

__all__ = [
    "EDGE_SIGMA_PX",
    "MIN_SUPPORT",
    "ONE_CAMERA_OPTIONS",
    "EdgeOptions",
    "EdgeSampleSet",
    "EdgeSampler",
    "calibrate_edges",
    "correlation_inflation",
    "image_pyramid",
    "search_along_normals",
    "tukey_weights",
]

FloatArray = npt.NDArray[np.float64]
Image = npt.NDArray[np.uint8]

_POSE = ("position.x", "position.y", "position.z", "roll", "pitch", "yaw")
# Stated sigma of one edge sample at full resolution (doubling per pyramid level); the
# residual scale s is measured against it, and s > MAX_RESIDUAL_SCALE is not trusted.
EDGE_SIGMA_PX = 0.5
# A fit whose drawn edges find an image edge at fewer than this fraction of their samples
# is not trusted. Measured on smoke-lever: 0.91 (left camera) and 0.67 (stereo: the robot
# arm, not in the model, hides much of the lever from the right camera) at the right pose;
# 0.18-0.46 when a 4.5 cm error across the line of sight locked the lever onto other edges.
MIN_SUPPORT = 0.55
_TUKEY_C = 4.685  # 95 % efficiency at the normal
_SCALE_FLOOR = 0.1  # the Tukey scale's floor, in units of the samples' sigma
_MAD_TO_SIGMA = 1.4826
_FD_STEP = 1e-7  # forward-difference step for camera-mount parameters, m or rad
_TANGENT_STEP_M = 1e-3  # a sample's image tangent: the projection of 1 mm along its edge
# The images are searched (and their pyramids built) only this far around where the model's
# edges project at the start: a 4.5 cm error across the line of sight at 1 m is 26 px.
_ROI_MARGIN_PX = 64.0


class EdgeSampleSet(Protocol):
    """What a sampler returns (see :class:`teletwin.render.EdgeSamples`)."""

    @property
    def objects(self) -> tuple[str, ...]: ...
    @property
    def edge(self) -> npt.NDArray[np.intp]: ...
    @property
    def p_world(self) -> FloatArray: ...
    @property
    def pixel(self) -> FloatArray: ...
    @property
    def normal(self) -> FloatArray: ...
    @property
    def direction_world(self) -> FloatArray: ...
    def __len__(self) -> int: ...


class EdgeSampler(Protocol):
    """Samples of ``objects``' visible edges in ``camera``, ``spacing_px`` apart, hidden by
    ``occluders`` (the other objects' solids) and each other, on the scene at the current
    estimate — or on ``scene`` with ``moved`` (object → rigid motion, world frame) applied
    to its objects, when only poses are estimated (the scene is not expanded again) —
    :func:`teletwin.render.visible_edge_samples` is one (the render layer's)."""

    def __call__(
        self,
        scene: Scene,
        camera: Camera,
        *,
        objects: Collection[str],
        spacing_px: float,
        occluders: Sequence[Geom],
        moved: Mapping[str, SE3] | None = None,
    ) -> EdgeSampleSet: ...


@dataclass(frozen=True)
class EdgeOptions:
    """Coarse to fine schedule and the search.

    Attributes:
        search_px: search half-range per level, in that level's pixels, coarsest first;
            its length is the number of pyramid levels.
        spacing_px: sample spacing along edges in the level's pixels.
        chunk: samples per stretch of an edge that share one polarity.
        min_gradient: smallest gradient accepted as an edge, grey levels per level pixel.
        passes: most match-and-solve passes per level.
        resample_px: a level's edge samples are drawn again (visibility, occlusion) when
            the model has moved more than this in the image since they were drawn, px of
            that level; between, the same samples are re-projected.
        lm_iterations: LM iterations on one pass's matches: the matches move with the
            estimate, so one step per match is as good as a converged solve on each.
        move_tol: the finest level's passes on re-projected samples stop when no
            parameter moves more than this in a pass (m or rad); then one pass on edges
            drawn at the estimate has to move it by less than its sigma, or the passes go on.
        coarse_move_tol: the same for a coarser level, which has only to bring the
            estimate into the next level's basin.
        blur_sigma_px: Gaussian blur of the full-resolution image before the search.
        coarse_rotation_prior: the rotations' prior sigma at coarse levels, as a fraction
            of the design data's.
        limb_offset_px: prior sigma of each camera's limb offset — how far outward of the
            model's cylinder limbs the image's edges lie (shading darkens a limb, which moves
            the gradient's peak), estimated with the poses when two or more cameras see the
            model and nothing else is estimated with them; 0: not estimated.
    """

    search_px: tuple[int, ...] = (5, 3)
    spacing_px: float = 4.0
    chunk: int = 6
    min_gradient: float = 4.0
    passes: int = 15
    resample_px: float = 3.0
    lm_iterations: int = 2
    move_tol: float = 2e-4
    coarse_move_tol: float = 3e-3
    blur_sigma_px: float = 0.5
    coarse_rotation_prior: float = 0.25
    limb_offset_px: float = 1.0

    def __post_init__(self) -> None:
        if not self.search_px or min(self.search_px) < 1:
            raise CalibrationError(f"search_px must be ≥ 1 px per level, got {self.search_px}")
        if not self.spacing_px > 0 or self.chunk < 1 or self.passes < 1:
            raise CalibrationError(
                f"spacing_px > 0, chunk ≥ 1 and passes ≥ 1 required, got {self.spacing_px}, "
                f"{self.chunk}, {self.passes}"
            )


# One camera alone sees the model along its line of sight only through the model's size in
# the image: the basin is narrow, and the fast schedule's shortcuts (edges drawn again only
# after a few px, two LM steps per match, a coarse level stopped at 3 mm) brought the
# left camera's fit into it on 56-60 % of 100 bench seeds, this schedule (the one before
# the speed-up) on 77 %: each pass draws the edges at its estimate and converges its LM;
# stops at 0.05 mm (coarse 0.1 mm). The time goal is the stereo calibration's.
ONE_CAMERA_OPTIONS = EdgeOptions(
    resample_px=0.0, lm_iterations=20, move_tol=5e-5, coarse_move_tol=1e-4
)


# ----------------------------------------------------------------------------- image side
def image_pyramid(
    image: Image, levels: int, *, blur_sigma_px: float = 0.5
) -> list[npt.NDArray[np.float32]]:
    """Grey float images, full resolution (blurred) first, each next one half the size."""
    import cv2  # on first use: importing teletwin.calibrate does not load OpenCV

    if image.ndim == 3:
        grey = cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2GRAY)
    else:
        grey = image
    g = grey.astype(np.float32)
    if blur_sigma_px > 0:
        g = cv2.GaussianBlur(g, (0, 0), blur_sigma_px)
    out = [g]
    for _ in range(levels - 1):
        out.append(cv2.pyrDown(out[-1]))
    return [np.asarray(x, dtype=np.float32) for x in out]  # type: ignore[misc]


def _stack_levels(
    images: Mapping[str, Image],
    boxes: Mapping[str, tuple[int, int, int, int]],
    levels: int,
    *,
    blur_sigma_px: float,
    pad_px: int,
) -> list[tuple[npt.NDArray[np.float32], FloatArray]]:
    """Per level, the cameras' image pyramids of their boxes ``(x0, y0, x1, y1)`` (full
    resolution px, x0 and y0 multiples of 2^(levels−1)) one above the other, and (C, 2) what
    to add to a camera's level pixel to find it in the stack.

    Each part has ``pad_px`` rows of its own border repeated above and below, so a search
    near a border reads what it would read in that image alone: one search per pass
    instead of one per camera, and no pyramid of the image where no edge is searched.
    """
    import cv2  # on first use: importing teletwin.calibrate does not load OpenCV

    pyramids = {
        c: image_pyramid(img[y0:y1, x0:x1], levels, blur_sigma_px=blur_sigma_px)
        for c, img in images.items()
        for x0, y0, x1, y1 in [boxes[c]]
    }
    out = []
    for level in range(levels):
        scale = 2.0**level
        parts, origin, row = [], [], 0
        for cam, pyr in pyramids.items():
            img = pyr[level]
            parts.append(cv2.copyMakeBorder(img, pad_px, pad_px, 0, 0, cv2.BORDER_REPLICATE))
            x0, y0 = boxes[cam][:2]
            origin.append((-x0 / scale, row + pad_px - y0 / scale))
            row += img.shape[0] + 2 * pad_px
        width = max(p.shape[1] for p in parts)
        parts = [
            cv2.copyMakeBorder(p, 0, 0, 0, width - p.shape[1], cv2.BORDER_REPLICATE)
            if p.shape[1] < width
            else p
            for p in parts
        ]
        out.append((np.ascontiguousarray(np.vstack(parts), dtype=np.float32), np.array(origin)))
    return out


def _boxes(
    s: _Samples, images: Mapping[str, Image], levels: int
) -> dict[str, tuple[int, int, int, int]]:
    """Each camera's part of the image the search can reach: its samples' bounding box at
    the start and _ROI_MARGIN_PX around it (the whole image for a camera without samples)."""
    align = 2 ** (levels - 1)
    out = {}
    for c, (cam, img) in enumerate(images.items()):
        h, w = img.shape[:2]
        rows = np.flatnonzero(s.cam_index == c)
        if rows.size == 0:
            out[cam] = (0, 0, w, h)
            continue
        lo = np.floor(s.pixel[rows].min(axis=0) - _ROI_MARGIN_PX)
        hi = np.ceil(s.pixel[rows].max(axis=0) + _ROI_MARGIN_PX)
        x0, y0 = (max(0, int(v) // align * align) for v in lo)
        out[cam] = (x0, y0, min(w, int(hi[0]) + 1), min(h, int(hi[1]) + 1))
    return out


def search_along_normals(
    grey: npt.NDArray[np.float32],
    pixel: FloatArray,
    normal: FloatArray,
    group: npt.NDArray[np.intp],
    *,
    search_px: int,
    min_gradient: float,
) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
    """Signed offset (N,) along each normal to the edge found, and whether one was found.

    The grey profile is read along the normal at whole-pixel offsets ``−search_px …
    +search_px`` (bilinear, the border repeated, averaged over three lines 1 px apart
    along the edge; one compiled loop); its
    central difference is the gradient along the normal. Each ``group`` (a stretch of
    one edge) takes the polarity of the sum of its samples' strongest gradients; a sample
    then takes the strongest gradient of that polarity, refined by a parabola. No edge
    when it is weaker than ``min_gradient`` or at the end of the range (the edge is
    further away). Pixels in this image's coordinates; ``group`` non-negative ids.
    """
    from teletwin.calibrate._edges_compiled import search  # compiled on first use

    n = pixel.shape[0]
    if n == 0:
        return np.zeros(0), np.zeros(0, dtype=bool)
    if group.max() >= 4 * n:  # sparse ids: made dense for the vote
        group = np.unique(group, return_inverse=True)[1]
    offset, ok = np.empty(n), np.empty(n, dtype=np.bool_)
    search(np.ascontiguousarray(grey, dtype=np.float32),
           np.ascontiguousarray(pixel, dtype=np.float64),
           np.ascontiguousarray(normal, dtype=np.float64),
           np.ascontiguousarray(group, dtype=np.intp), int(group.max()) + 1, int(search_px),
           float(min_gradient), offset, ok)  # fmt: skip
    return offset, ok


def tukey_weights(r: FloatArray, *, floor: float) -> tuple[FloatArray, float]:
    """Tukey biweight weights of residuals r and the robust scale (MAD, ≥ floor) used."""
    if r.size == 0:
        return np.ones(0), floor
    scale = max(floor, _MAD_TO_SIGMA * float(np.median(np.abs(r))))
    u = r / (_TUKEY_C * scale)
    w = np.where(np.abs(u) < 1.0, (1.0 - u * u) ** 2, 0.0)
    return w, scale


# ----------------------------------------------------------------------------- model side
@dataclass(frozen=True)
class _Matched:
    """A level's samples (:class:`_Samples`) matched to the images at one pass."""

    rows: npt.NDArray[np.intp]  # (K,) the samples that found an edge
    found: FloatArray  # (K, 2) full-resolution px
    normal: FloatArray  # (K, 2) the image normal the edge was searched along
    cluster: npt.NDArray[np.intp]  # (K,) one id per (camera, edge)
    sigma_px: float
    searched: int  # samples searched (found or not)


def _frame_of(scene: Scene, obj: str) -> str:
    o = scene.objects[obj]
    return o.parent if o.kind == "button" and o.parent else obj


def _pose_frames(scene: Scene, estimate: Sequence[str], with_points: bool) -> tuple[set[str], bool]:
    """The objects whose pose is estimated, and whether a camera mount is."""
    frames: set[str] = set()
    mounts = False
    for name in estimate:
        obj, _, local = name.partition(".")
        mount = scene.mount_of(name)
        if obj in scene.objects and local in _POSE and scene.objects[obj].kind != "button":
            frames.add(obj)
        elif mount is not None and mount[0].startswith("camera."):
            mounts = True
        elif not with_points:
            raise CalibrationError(
                f"edges: {name!r} is not a pose parameter of an object or a camera mount; "
                f"model edges estimate object poses (<object>.{', '.join(_POSE)}) and camera "
                f"mounts (camera.<name>.…) — estimate {name!r} from clicked points or "
                "markers given with it"
            )
    return frames, mounts


@dataclass(frozen=True)
class _Rig:
    """The cameras and the frame objects of one calibration as arrays, made once.

    Attributes:
        cameras: camera names, the images' order; ``Rc`` (C, 3, 3) and ``tc`` (C, 3) their
            nominal ``T_camera_world``; ``intr`` (C, 4) fx fy cx cy; ``dist`` (C, 5).
        frames: frame object names; ``poses`` (F, 6) their nominal x y z roll pitch yaw;
            ``columns`` (F, 6) where each pose slot is in x (−1: not estimated).
        n: parameters in x.
    """

    cameras: tuple[str, ...]
    Rc: FloatArray
    tc: FloatArray
    intr: FloatArray
    dist: FloatArray
    frames: tuple[str, ...]
    poses: FloatArray
    columns: npt.NDArray[np.intp]
    n: int

    @staticmethod
    def of(
        scene: Scene, names: Sequence[str], cameras: Sequence[str], frames: Collection[str]
    ) -> _Rig:
        index = {n: i for i, n in enumerate(names)}
        frame_names = tuple(sorted(frames))
        intrinsics = {c: scene.cameras[c].intrinsics for c in cameras}
        fv = [scene.frame_values(f) for f in frame_names]
        return _Rig(
            tuple(cameras),
            *camera_arrays(cameras, intrinsics, camera_transforms(scene, cameras)),
            frame_names,
            np.array([[v.get(k, 0.0) for k in _POSE] for v in fv]).reshape(-1, 6),
            np.array(
                [[index.get(f"{f}.{k}", -1) for k in _POSE] for f in frame_names], dtype=np.intp
            ).reshape(-1, 6),
            len(names),
        )  # fmt: skip

    def at(
        self, x: FloatArray, cams: Mapping[str, tuple[FloatArray, FloatArray]] | None
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The frames' poses (F, 6) at x and the cameras' (R, t) with ``cams`` put in."""
        poses = self.poses.copy()
        slots = self.columns >= 0
        poses[slots] = x[self.columns[slots]]
        Rc, tc = self.Rc, self.tc
        if cams:
            Rc, tc = Rc.copy(), tc.copy()
            for c, (R, t) in cams.items():
                if c in self.cameras:
                    k = self.cameras.index(c)
                    Rc[k], tc[k] = R, t
        return poses, Rc, tc


class _Projector:
    """Points ``local`` (M, 3) fixed in frame objects' frames (``frame`` (M,) into the rig's
    frames), seen by cameras (``cam`` (M,)): (M, 2) pixels and (M, 2, n) ∂pixel/∂x in one
    compiled loop — :class:`teletwin.calibrate.model.PosedPoints`' maths (Oyama eqs. 6-8;
    a frame's pose its nominal one with x's estimated slots put in; non-pose columns zero)
    without its per-frame and per-camera numpy calls, which at a few hundred points cost
    more than the arithmetic.
    """

    def __init__(
        self,
        rig: _Rig,
        local: FloatArray,
        frame: npt.NDArray[np.intp],
        cam: npt.NDArray[np.intp],
    ) -> None:
        self.rig = rig
        self.n = rig.n
        self.local = np.ascontiguousarray(local, dtype=np.float64).reshape(-1, 3)
        self.frame = np.ascontiguousarray(frame, dtype=np.intp)
        self.cam = np.ascontiguousarray(cam, dtype=np.intp)

    def rows(self, idx: npt.NDArray[np.intp]) -> _Projector:
        """The points ``idx`` only."""
        return _Projector(self.rig, self.local[idx], self.frame[idx], self.cam[idx])

    def evaluate(
        self,
        x: FloatArray,
        *,
        jacobian: bool = True,
        local: FloatArray | None = None,
        cams: Mapping[str, tuple[FloatArray, FloatArray]] | None = None,
    ) -> tuple[FloatArray, FloatArray | None]:
        """(M, 2) pixels and, if asked, (M, 2, n) ∂pixel/∂x at x; ``local`` replaces the
        points (M, 3), ``cams`` some cameras' ``T_camera_world`` as (R, t)."""
        from teletwin.calibrate._edges_compiled import project  # compiled on first use

        points = self.local if local is None else np.ascontiguousarray(local, dtype=np.float64)
        poses, Rc, tc = self.rig.at(x, cams)
        m = points.shape[0]
        uv = np.empty((m, 2))
        J = np.zeros((m, 2, self.n)) if jacobian else np.zeros((0, 2, self.n))
        project(points, self.frame, self.cam, poses, self.rig.columns, Rc, tc, self.rig.intr,
                self.rig.dist, self.n, jacobian, uv, J)  # fmt: skip
        return uv, J if jacobian else None

    def along(
        self,
        x: FloatArray,
        normal: FloatArray,
        found: FloatArray,
        sigma_px: float,
        cams: Mapping[str, tuple[FloatArray, FloatArray]] | None = None,
    ) -> tuple[FloatArray, FloatArray]:
        """Point-to-line residuals ``nᵀ (π(x) − found) / σ`` (M,) and their (M, n) ∂/∂x."""
        from teletwin.calibrate._edges_compiled import along_normals  # compiled on first use

        poses, Rc, tc = self.rig.at(x, cams)
        m = self.local.shape[0]
        r, J = np.empty(m), np.zeros((m, self.n))
        along_normals(self.local, self.frame, self.cam, poses, self.rig.columns, Rc, tc,
                      self.rig.intr, self.rig.dist, self.n, normal, found, 1.0 / sigma_px, r,
                      J)  # fmt: skip
        return r, J


@dataclass(frozen=True)
class _Samples:
    """One pyramid level's edge samples of all cameras, fixed on the model.

    Found visible, projected and sampled once per level (at the level's starting
    estimate); each pass re-projects them at the current estimate instead.
    """

    local: FloatArray  # (M, 3) in the frame object's frame
    tip: FloatArray  # (M, 3) 1 mm further along the sample's edge, same frame
    normal: FloatArray  # (M, 2) sampled image normal (its sign: away from the object)
    cluster: npt.NDArray[np.intp]  # (M,) one id per (camera, edge)
    group: npt.NDArray[np.intp]  # (M,) one id per stretch of an edge sharing a polarity
    cam_index: npt.NDArray[np.intp]  # (M,) the sample's camera, in the images' order
    posed: _Projector  # the M samples
    pixel: FloatArray  # (M, 2) where they projected when sampled, full-resolution px
    limb: FloatArray  # (M,) on a cylinder's limb: +1 (-1) its normal points out (in); else 0


def _frame_pose(values: Mapping[str, float]) -> tuple[FloatArray, FloatArray]:
    """An object's pose (R, t) in the world from its values (``Rz(yaw) Ry(pitch) Rx(roll)``)."""
    R, _ = rpy_matrix_and_derivatives(
        values.get("roll", 0.0), values.get("pitch", 0.0), values.get("yaw", 0.0)
    )
    return R, np.array([values["position.x"], values["position.y"], values["position.z"]])


def _rpy_quaternion(values: Mapping[str, float]) -> tuple[float, float, float, float]:
    """wxyz of ``Rz(yaw) Ry(pitch) Rx(roll)`` (the half-angle products of the three)."""
    r, p, y = (0.5 * values.get(k, 0.0) for k in ("roll", "pitch", "yaw"))
    cr, sr, cp, sp = math.cos(r), math.sin(r), math.cos(p), math.sin(p)
    cy, sy = math.cos(y), math.sin(y)
    return (
        cy * cp * cr + sy * sp * sr,
        cy * cp * sr - sy * sp * cr,
        cy * sp * cr + sy * cp * sr,
        sy * cp * cr - cy * sp * sr,
    )


def _quaternion_product(
    a: tuple[float, float, float, float], b: tuple[float, float, float, float]
) -> tuple[float, float, float, float]:
    """Hamilton product a b of wxyz quaternions."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def _frame_values(scene: Scene, names: Sequence[str], x: FloatArray, frame: str) -> dict:
    """The pose values (``position.x`` … ``yaw``) of ``frame`` with x's estimated ones."""
    values = dict(scene.frame_values(frame))
    prefix = f"{frame}."
    for j, n in enumerate(names):
        if n.startswith(prefix) and n[len(prefix) :] in _POSE:
            values[n[len(prefix) :]] = float(x[j])
    return values


_Cylinder = tuple[int, FloatArray, FloatArray, float, float]  # frame, R, t, radius, half


def _cylinders(scene: Scene, rig: _Rig, objects: Collection[str]) -> list[_Cylinder]:
    """The objects' cylinders in their frame objects' frames (nominal scene): the rig's frame
    index, R and t of the cylinder's frame there, radius and half length."""
    out: list[_Cylinder] = []
    for o in sorted(objects):
        frame = _frame_of(scene, o)
        if frame not in rig.frames:
            continue
        R0, t0 = _frame_pose(scene.frame_values(frame))
        for g in scene.expand(o).geoms:
            if g.shape == "cylinder":
                R = R0.T @ g.T_world_geom.rotation().as_matrix()
                t = R0.T @ (g.T_world_geom.translation() - t0)
                out.append((rig.frames.index(frame), R, t, g.size[0], 0.5 * g.size[2]))
    return out


def _limb_sides(
    cylinders: Sequence[_Cylinder], posed: _Projector, normal: FloatArray, x: FloatArray
) -> FloatArray:
    """(M,) for samples on a cylinder's side (a limb): +1 when the sample's normal points
    away from the cylinder's axis in the image, −1 towards it; 0 for other samples."""
    out = np.zeros(posed.local.shape[0])
    if not cylinders:
        return out
    axis_points = posed.local.copy()
    for f, R, t, radius, half in cylinders:
        rows = np.flatnonzero(posed.frame == f)
        q = (posed.local[rows] - t) @ R
        on = (np.abs(np.hypot(q[:, 0], q[:, 1]) - radius) < 1e-6) & (np.abs(q[:, 2]) <= half + 1e-9)
        out[rows[on]] = 1.0
        axis_points[rows[on]] = t + np.outer(q[on, 2], R[:, 2])
    limb = np.flatnonzero(out)
    if limb.size:
        uv, _ = posed.evaluate(x, jacobian=False)
        uv_axis, _ = posed.evaluate(x, jacobian=False, local=axis_points)
        side = np.einsum("ij,ij->i", uv[limb] - uv_axis[limb], normal[limb])
        out[limb] = np.where(side >= 0, 1.0, -1.0)
    return out


def _runs(a: npt.NDArray[np.intp]) -> npt.NDArray[np.intp]:
    """(N,) for a sequence whose equal values are consecutive, each element's run: 0 for
    the first run, 1 for the next … (``np.unique``'s inverse when ``a`` is sorted)."""
    out = np.zeros(a.shape[0], dtype=np.intp)
    np.cumsum(a[1:] != a[:-1], out=out[1:])
    return out


def _sample(
    scene: Scene,
    rig: _Rig,
    x: FloatArray,
    names: Sequence[str],
    cameras: Sequence[str],
    level: int,
    objects: Collection[str],
    frames_of: Mapping[str, str],
    sampler: EdgeSampler,
    options: EdgeOptions,
    occluders: Sequence[Geom],
    rigid: bool,
    cylinders: Sequence[_Cylinder] = (),
) -> _Samples:
    """The level's samples drawn at x. ``rigid``: x holds object poses and camera mounts
    only, so the sampler gets ``scene`` and the objects' motions from it (its expansion is
    reused) instead of a new scene at x. ``cylinders``: whose limbs to mark (_limb_sides)."""
    scale = 2.0**level
    frames, local, direction, normal, cluster, group, pixel, cam_index = ([] for _ in range(8))
    next_id = 0
    # Each frame object's pose (R, t) at x.
    values_x = {f: _frame_values(scene, names, x, f) for f in set(frames_of.values())}
    at_x = {f: _frame_pose(v) for f, v in values_x.items()}
    if rigid:
        moved = {}
        for f, (R, t) in at_x.items():
            values_0 = scene.frame_values(f)
            R0, t0 = _frame_pose(values_0)
            # T(x) T(nominal)⁻¹: what moves the nominal scene's frame object to x.
            w, v = _rpy_quaternion(values_x[f]), _rpy_quaternion(values_0)
            q = _quaternion_product(w, (v[0], -v[1], -v[2], -v[3]))
            moved[f] = SE3(np.array([*q, *(t - R @ R0.T @ t0)]))
        moves = {o: moved[frames_of[o]] for o in objects}
        mounts = {n: float(v) for n, v in zip(names, x, strict=True) if n.startswith("camera.")}
        draw, seen_by = scene, scene.with_values(mounts) if mounts else scene
    else:
        moves = None
        draw = seen_by = scene.with_values(dict(zip(names, x.tolist(), strict=True)))
    for c, cam_name in enumerate(cameras):
        samples = sampler(
            draw, seen_by.camera(cam_name), objects=objects,
            spacing_px=options.spacing_px * scale, occluders=occluders, moved=moves,
        )  # fmt: skip
        n = len(samples)
        if n == 0:
            continue
        of_frame = {o: rig.frames.index(frames_of[o]) for o in set(samples.objects)}
        sample_frames = np.array([of_frame[o] for o in samples.objects], dtype=np.intp)
        # The samples in their frame object's frame at the current estimate (Oyama eq. 6
        # inverted), one rotation per frame.
        p_local = np.empty((n, 3))
        d_local = np.empty((n, 3))
        for f in set(of_frame.values()):
            R, t = at_x[rig.frames[f]]
            rows = sample_frames == f
            p_local[rows] = (samples.p_world[rows] - t) @ R
            d_local[rows] = samples.direction_world[rows] @ R
        frames.append(sample_frames)
        cam_index.append(np.full(n, c, dtype=np.intp))
        local.append(p_local)
        direction.append(d_local)
        normal.append(samples.normal)
        pixel.append(samples.pixel)
        inv = _runs(samples.edge)  # the sampler's edges are consecutive
        cluster.append(next_id + inv)
        group.append((next_id + inv) * 10_000 + np.arange(n) // options.chunk)
        next_id += int(inv.max()) + 1
    if not frames:
        none = np.zeros(0, dtype=np.intp)
        return _Samples(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 2)), none, none,
                        none, _Projector(rig, np.zeros((0, 3)), none, none),
                        np.zeros((0, 2)), np.zeros(0))  # fmt: skip
    p_all, c_all, f_all = np.vstack(local), np.concatenate(cam_index), np.concatenate(frames)
    posed = _Projector(rig, p_all, f_all, c_all)
    normals = np.vstack(normal)
    return _Samples(
        p_all, p_all + _TANGENT_STEP_M * np.vstack(direction), normals,
        np.concatenate(cluster), _runs(np.concatenate(group)),
        c_all, posed, np.vstack(pixel), _limb_sides(cylinders, posed, normals, x),
    )  # fmt: skip


def _match(
    s: _Samples,
    x: FloatArray,
    cams_x: Mapping[str, tuple[FloatArray, FloatArray]] | None,
    stack: tuple[npt.NDArray[np.float32], FloatArray],
    level: int,
    options: EdgeOptions,
    pixel: FloatArray | None = None,
) -> _Matched:
    """Search the images along the level's samples as they project at ``x`` (``pixel``:
    their (M, 2) pixels there, already evaluated): normals from the projection of a point
    1 mm along each edge, then :func:`search_along_normals` (one compiled loop)."""
    from teletwin.calibrate._edges_compiled import match  # compiled on first use

    scale = 2.0**level
    m = s.local.shape[0]
    if pixel is None:
        pixel, _ = s.posed.evaluate(x, jacobian=False, cams=cams_x)
    tip, _ = s.posed.evaluate(x, jacobian=False, local=s.tip, cams=cams_x)
    grey, origin = stack
    found, normal, ok = np.empty((m, 2)), np.empty((m, 2)), np.empty(m, dtype=np.bool_)
    match(grey, pixel, tip, s.normal, np.ascontiguousarray(origin, dtype=np.float64),
          s.cam_index, scale, s.group, int(s.group.max(initial=-1)) + 1,
          int(options.search_px[len(options.search_px) - 1 - level]),
          float(options.min_gradient), found, normal, ok)  # fmt: skip
    idx = np.flatnonzero(ok)
    return _Matched(
        idx, found[idx], normal[idx], s.cluster[idx], EDGE_SIGMA_PX * scale, m
    )  # fmt: skip


class _CameraMounts:
    """The estimated camera mounts (``camera.<name>.*`` columns of x) as each camera's
    ``T_camera_world`` (R, t) at x."""

    def __init__(self, scene: Scene, names: Sequence[str]) -> None:
        self.scene = scene
        self._of: dict[str, list[tuple[str, int]]] = {}
        for j, name in enumerate(names):
            mount = scene.mount_of(name)
            if mount is not None and mount[0].startswith("camera."):
                self._of.setdefault(mount[0].removeprefix("camera."), []).append((mount[1], j))
        self.columns = sorted(j for cols in self._of.values() for _, j in cols)

    def at(self, x: FloatArray) -> dict[str, tuple[FloatArray, FloatArray]] | None:
        if not self._of:
            return None
        out = {}
        for cam, columns in self._of.items():
            values = dict(self.scene.frame_values(f"camera.{cam}"))
            values.update((local, float(x[j])) for local, j in columns)
            T = mount_values_to_T(values).inverse()
            out[cam] = (T.rotation().as_matrix(), T.translation())
        return out


class _EdgeTerm:
    """Whitened point-to-line residuals ``nᵀ (π(x) − u_found) / σ`` of matched samples and
    their Jacobian: analytic for object poses (the projection Jacobian along the normal),
    forward differences for camera-mount parameters (``camera.<name>.*``). Both come from
    one evaluation, kept for the x it was made at (LM asks for the Jacobian where it
    has just evaluated the residuals).
    """

    def __init__(
        self,
        posed: _Projector,
        m: _Matched,
        mounts: _CameraMounts,
        *,
        at: tuple[FloatArray, FloatArray, FloatArray] | None = None,
        limb: FloatArray | None = None,
    ) -> None:
        """``at``: (x, residuals, Jacobian) already evaluated there. ``limb``: the samples'
        limb sides (:class:`_Samples`); x then may end with one limb offset per camera
        (px outward), after the n parameters."""
        self.m = m
        self.mounts = mounts
        self._matched = posed.rows(m.rows)
        self._normal = np.ascontiguousarray(m.normal, dtype=np.float64)
        self._found = np.ascontiguousarray(m.found, dtype=np.float64)
        self._last = None if at is None else (at[0].copy(), at[1], at[2])
        self.limb = np.zeros(len(m.rows)) if limb is None else limb[m.rows]

    def _along(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        r, J = self._matched.along(x, self._normal, self._found, self.m.sigma_px, self.mounts.at(x))
        n = self._matched.n
        if x.size == n:
            return r, J
        # the limb offsets: the edge of a limb sample is expected limb × offset further out
        cams = len(self._matched.rig.cameras)
        D = np.zeros((r.size, cams))
        D[np.arange(r.size), self._matched.cam] = self.limb / self.m.sigma_px
        return r + D @ x[n:], np.hstack([J, D])

    def _both(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        if self._last is not None and np.array_equal(x, self._last[0]):
            return self._last[1], self._last[2]
        r, J = self._along(x)
        self._last = (x.copy(), r, J)
        return r, J

    def residuals(self, x: FloatArray) -> FloatArray:
        return self._both(x)[0]

    def jacobian(self, x: FloatArray) -> FloatArray:
        r0, J = self._both(x)
        if not self.mounts.columns:
            return J
        J = J.copy()
        for j in self.mounts.columns:
            xp = x.copy()
            xp[j] += _FD_STEP
            J[:, j] = (self._along(xp)[0] - r0) / _FD_STEP
        return J


def correlation_inflation(r: FloatArray, w: FloatArray, cluster: npt.NDArray[np.intp]) -> float:
    """Variance inflation ``(1 + ρ) / (1 − ρ)`` from the lag-1 correlation ρ of residuals.

    Consecutive samples along one edge (``cluster``) share its blur and rendering; an
    AR(1) sequence with correlation ρ carries ``(1 − ρ) / (1 + ρ)`` of the information of
    as many independent samples. ρ is measured on the weighted final residuals, ≥ 0.
    """
    same = (cluster[1:] == cluster[:-1]) & (w[1:] > 0) & (w[:-1] > 0)
    if int(same.sum()) < 3:
        return 1.0
    a, b = r[1:][same], r[:-1][same]
    rho = float(np.sum(a * b) / max(np.sqrt(np.sum(a * a) * np.sum(b * b)), 1e-300))
    rho = min(max(rho, 0.0), 0.95)
    return (1.0 + rho) / (1.0 - rho)


def _sigma_of(
    term: _EdgeTerm,
    x: FloatArray,
    offsets: FloatArray,
    w: FloatArray,
    names: Sequence[str],
    sigma_prior: FloatArray,
    offset_prior_px: float,
) -> FloatArray:
    """The edges' sigma of the estimate at x (as reported, see the module text)."""
    r, J = term.residuals(np.concatenate([x, offsets])), term.jacobian(np.concatenate([x, offsets]))
    J_in, names_all, prior_all = _with_offsets(
        J * np.sqrt(w / correlation_inflation(r, w, term.m.cluster))[:, None], names,
        sigma_prior, offsets.size, offset_prior_px,
    )  # fmt: skip
    dof = float(w.sum()) - len(names_all)
    s = float(np.sqrt(np.sum(w * r**2) / dof)) if dof > 0 else np.inf
    return analyse(J_in, names_all, prior_all, residual_scale=s).sigma[: len(names)]


def _with_offsets(
    J: FloatArray, names: Sequence[str], sigma_prior: FloatArray, c: int, prior_px: float
) -> tuple[FloatArray, list[str], FloatArray]:
    """The whitened Jacobian with the limb offsets' prior rows (they are nuisance: their
    prior joins the reported covariance, which is the pose's, marginal over them)."""
    if c == 0:
        return J, list(names), sigma_prior
    n = len(names)
    rows = np.zeros((c, n + c))
    rows[:, n:] = np.eye(c) / prior_px
    names_all = [*names, *(f"limb offset {k}" for k in range(c))]
    return np.vstack([J, rows]), names_all, np.concatenate([sigma_prior, np.full(c, prior_px)])


def _compiled_pass(
    s: _Samples,
    x: FloatArray,
    stack: tuple[npt.NDArray[np.float32], FloatArray],
    level: int,
    options: EdgeOptions,
    x_prior: FloatArray,
    prior: FloatArray,
    mounts: _CameraMounts,
    pixel: FloatArray | None,
) -> tuple[_EdgeTerm, FloatArray, float, LMResult]:
    """One pass as :func:`_match`, :class:`_EdgeTerm`, :func:`tukey_weights` and
    :meth:`_EdgeTerm.marquardt` would make it (object poses only, no clicks), in one
    compiled call: the term, the Tukey weights and scale, and the LM's result."""
    from teletwin.calibrate._edges_compiled import edge_pass  # compiled on first use

    p = s.posed
    rig = p.rig
    if pixel is None:
        pixel, _ = p.evaluate(x[: rig.n], jacobian=False)
    scale = 2.0**level
    grey, origin = stack
    rows, found, normal, r_now, J_now, w, robust, z, cost, r, it, evals, status = edge_pass(
        grey, np.ascontiguousarray(origin, dtype=np.float64), scale, s.group,
        int(s.group.max(initial=-1)) + 1,
        int(options.search_px[len(options.search_px) - 1 - level]), float(options.min_gradient),
        p.local, s.tip, s.normal, p.frame, p.cam, rig.poses, rig.columns, rig.Rc, rig.tc,
        rig.intr, rig.dist, s.limb, rig.n, pixel, EDGE_SIGMA_PX * scale, _SCALE_FLOOR, _TUKEY_C,
        _MAD_TO_SIGMA, x, x_prior, prior, np.full(x.size, 1e-7), options.lm_iterations,
        1e-8, 1e-10,
    )  # fmt: skip
    matched = _Matched(rows, found, normal, s.cluster[rows], EDGE_SIGMA_PX * scale, len(p.local))
    term = _EdgeTerm(p, matched, mounts, at=(x, r_now, J_now), limb=s.limb)
    reason, converged = COMPILED_STOPS[status]
    return term, w, float(robust), LMResult(z, cost, r, it, evals, converged, reason)


def _solve_pass(
    term: _EdgeTerm,
    clicks: MeasurementModel | None,
    x: FloatArray,
    sw: FloatArray,
    x_prior: FloatArray,
    prior: FloatArray,
    max_iterations: int,
) -> LMResult:
    """One pass's LM steps on the edge term (weights ``sw``), the design data's prior and
    the clicked points (:meth:`_EdgeTerm.marquardt` when there are neither clicks nor
    camera mounts)."""

    def fun(z: FloatArray) -> FloatArray:
        parts = [term.residuals(z) * sw, (z - x_prior) / prior]
        if clicks is not None:
            parts.append(clicks.whitened(z))
        return np.concatenate(parts)

    def jac(z: FloatArray) -> FloatArray:
        parts = [term.jacobian(z) * sw[:, None], np.diag(1.0 / prior)]
        if clicks is not None:
            parts.append(clicks.jacobian(z))
        return np.vstack(parts)

    return levenberg_marquardt(
        fun, x, step=np.full(x.size, 1e-7), jacobian=jac, max_iterations=max_iterations,
        max_step=prior,
    )  # fmt: skip


def calibrate_edges(
    scene: Scene,
    images: Mapping[str, Image],
    estimate: Sequence[str],
    *,
    sampler: EdgeSampler,
    points: Sequence[Correspondence] = (),
    options: EdgeOptions | None = None,
    x_init: npt.ArrayLike | None = None,
) -> CalibrationResult:
    """Estimate object pose parameters from camera images by matching the model's edges.

    Args:
        scene: the design data (nominal parameters; cameras with intrinsics and mounts).
        images: camera name → (H, W, 3) RGB or (H, W) grey uint8 image of that camera.
        estimate: parameter names; edges move object poses (``lever.position.x`` …) and
            camera mounts (``camera.left.yaw`` …: then every object's edges are used);
            other parameters need ``points`` that determine them.
        sampler: visible edge samples of the scene at an estimate
            (:func:`teletwin.render.visible_edge_samples`).
        points: clicked or marker correspondences that join the same problem with their
            own sigma.
        options: the schedule; by default :class:`EdgeOptions`' own, or
            :data:`ONE_CAMERA_OPTIONS` when one camera alone sees the model.
        x_init: start instead of the nominal values.

    Raises:
        CalibrationError: unknown camera or parameter, an image of the wrong size, a
            parameter edges cannot move without points, or no edge found in any image.
    """
    opts = options or EdgeOptions()
    if not images:
        raise CalibrationError("edges: no images given (--images left=L.png,right=R.png)")
    if not estimate:
        raise CalibrationError("nothing to estimate: give parameter names (--estimate a,b)")
    for name in estimate:
        try:
            scene.check_parameter(name, where="estimate")
        except SceneError as exc:
            raise CalibrationError(str(exc)) from None
    for cam, img in images.items():
        if cam not in scene.cameras:
            raise CalibrationError(
                f"images: unknown camera {cam!r}; valid: {sorted(scene.cameras)}"
            )
        intr = scene.cameras[cam].intrinsics
        if img.shape[:2] != (intr.height, intr.width) or img.dtype != np.uint8:
            raise CalibrationError(
                f"images[{cam!r}]: {img.shape} {img.dtype}, expected {intr.height}x"
                f"{intr.width} uint8 (the camera's intrinsics in the scene)"
            )
    names = tuple(estimate)
    frames, mounts = _pose_frames(scene, names, bool(points))
    # Object poses and camera mounts only: the edges are drawn on the nominal scene moved
    # rigidly, not on a new scene (expanded again) at each estimate.
    rigid = all(
        (n.partition(".")[0] in frames and n.partition(".")[2] in _POSE)
        or (scene.mount_of(n) or ("",))[0].startswith("camera.")
        for n in names
    )
    # A camera mount is measured against the whole model; an object's pose against itself.
    objects = {o for o in scene.objects if mounts or _frame_of(scene, o) in frames}
    frames_of = {o: _frame_of(scene, o) for o in objects}
    # What does not move hides edges all the same: its solids are expanded once.
    occluders = [g for g in scene.geoms() if g.object not in objects]
    clicks = MeasurementModel(scene, points, names, alone=False) if points else None
    levels = len(opts.search_px)
    x0 = np.array([scene.value(n) for n in names])
    sigma_prior = np.array([scene.parameters[n].sigma for n in names])
    x = x0.copy() if x_init is None else np.array(x_init, dtype=np.float64)
    # At coarse levels a rotation about the vertical (the lever's yaw) trades against a
    # sideways shift and, weakly observed, ran off by 15° or more on a few wrong matches:
    # there the rotations' prior is tightened (coarse_rotation_prior × prior sigma).
    coarse_prior = np.array(
        [1.0 if n.rpartition(".")[0].endswith("position") else opts.coarse_rotation_prior
         for n in names]
    )  # fmt: skip
    evals, passes = 0, 0
    converged_level = False
    inner_ok = True
    term: _EdgeTerm | None = None
    w = np.zeros(0)
    robust_scale = 0.0
    camera_mounts = _CameraMounts(scene, names)
    cameras = list(images)
    rig = _Rig.of(scene, names, cameras, set(frames_of.values()))
    stacks: list[tuple[npt.NDArray[np.float32], FloatArray]] = []
    # Each camera's limb offset (px outward, EdgeOptions.limb_offset_px), after x's
    # parameters in the compiled passes; none unless two cameras see the model.
    offsets = np.zeros(0)
    limbs = opts.limb_offset_px > 0 and clicks is None and not camera_mounts.columns
    cylinders = _cylinders(scene, rig, objects) if limbs and len(images) >= 2 else []
    for level in range(levels - 1, -1, -1):
        converged_level = False
        samples = _sample(scene, rig, x, names, cameras, level, objects, frames_of, sampler, opts,
                          occluders, rigid, cylinders)  # fmt: skip
        if not stacks:
            if options is None and np.unique(samples.cam_index).size == 1:
                opts = ONE_CAMERA_OPTIONS
            if np.unique(samples.cam_index).size >= 2 and np.any(samples.limb):
                offsets = np.zeros(len(cameras))
            else:
                cylinders = []
            stacks = _stack_levels(
                images, _boxes(samples, images, levels), levels,
                blur_sigma_px=opts.blur_sigma_px, pad_px=max(opts.search_px) + 3,
            )  # fmt: skip
        drawn_at = x.copy()
        redraw = checking = False
        for _ in range(opts.passes):
            passes += 1
            cams_x = camera_mounts.at(x)
            if redraw or (opts.resample_px <= 0 and not np.array_equal(x, drawn_at)):
                samples = _sample(scene, rig, x, names, cameras, level, objects, frames_of,
                                  sampler, opts, occluders, rigid, cylinders)  # fmt: skip
                drawn_at, redraw = x.copy(), False
            pixel_x, _ = samples.posed.evaluate(x, jacobian=False, cams=cams_x)
            if not np.array_equal(x, drawn_at) and (
                np.max(np.abs(pixel_x - samples.pixel), initial=0.0) > opts.resample_px * 2.0**level
            ):
                # The visible edges are found and sampled again only when the model has
                # moved in the image since they were (visibility changes slowly).
                samples = _sample(scene, rig, x, names, cameras, level, objects, frames_of,
                                  sampler, opts, occluders, rigid, cylinders)  # fmt: skip
                drawn_at, pixel_x = x.copy(), None
            # The design data's prior joins the search (a MAP estimate): at a coarse level a
            # few wrong matches cannot throw the pose metres or radians off. It does not
            # enter the reported covariance, which is the images' alone.
            prior = sigma_prior * (coarse_prior if level > 0 else 1.0)
            if clicks is None and not camera_mounts.columns:
                c = offsets.size
                term, w, robust_scale, res = _compiled_pass(
                    samples, np.concatenate([x, offsets]), stacks[level], level, opts,
                    np.concatenate([x0, np.zeros(c)]),
                    np.concatenate([prior, np.full(c, opts.limb_offset_px)]), camera_mounts,
                    pixel_x,
                )  # fmt: skip
                offsets = res.x[x.size :]
                res = replace(res, x=res.x[: x.size])
            else:
                matched = _match(samples, x, cams_x, stacks[level], level, opts, pixel_x)
                term = _EdgeTerm(samples.posed, matched, camera_mounts)
                w, robust_scale = tukey_weights(term.residuals(x), floor=_SCALE_FLOOR)
                res = _solve_pass(term, clicks, x, np.sqrt(w), x0, prior, opts.lm_iterations)
            if term.m.found.shape[0] == 0 and clicks is None:
                raise CalibrationError(
                    f"edges: no edge of {sorted(objects)} found in the images at pyramid "
                    f"level {level}; is the model near its place in the images?"
                )
            evals += res.evaluations
            # A pass's few LM steps need not converge on its matches; the passes do.
            inner_ok = res.converged or res.reason == "iteration limit"
            moved = float(np.max(np.abs(res.x - x)))
            if checking:
                # The check pass on edges drawn at the estimate: it may move the estimate
                # by less than its own sigma (the noise of drawing other samples), no more.
                checking = False
                sigma = _sigma_of(term, x, offsets, w, names, sigma_prior, opts.limb_offset_px)
                if np.all(np.abs(res.x - x) < sigma):
                    x = res.x
                    converged_level = True
                    break
                x = res.x
                continue
            fresh = bool(np.array_equal(drawn_at, x))
            x = res.x
            if moved < (opts.move_tol if level == 0 else opts.coarse_move_tol):
                if level == 0 and not fresh:
                    # The finest level stops only on edges drawn at the estimate:
                    # re-projected samples keep the visibility and a cylinder's limbs of
                    # up to resample_px ago, and a fixed point of those need not be one
                    # of the model's edges there (bench seed 61, left camera alone: 4.7 mm
                    # and 4.0° off, and trusted).
                    redraw = checking = True
                    continue
                converged_level = True
                break
    assert term is not None
    # Final statistics at the finest level's last match, weights from the final residuals.
    x_all = np.concatenate([x, offsets])
    r_fin = term.residuals(x_all)
    w, robust_scale = tukey_weights(r_fin, floor=_SCALE_FLOOR)
    J = term.jacobian(x_all)
    r_all, J_all, w_all, cl = r_fin, J, w, term.m.cluster
    if clicks is not None:
        rc, Jc = clicks.whitened_and_jacobian(x)
        r_all = np.concatenate([r_all, rc])
        J_all = np.vstack([J_all, Jc])
        w_all = np.concatenate([w_all, np.ones(rc.size)])
        cl = np.concatenate([cl, cl.max(initial=-1) + 1 + np.arange(rc.size) // 2])
    dof = float(w_all.sum()) - len(names) - offsets.size
    s = float(np.sqrt(np.sum(w_all * r_all**2) / dof)) if dof > 0 else np.inf
    # s² (JᵀWJ)⁻¹ with s from the final residuals, inflated for their correlation along
    # each edge (the edge samples only: clicked points are independent).
    k = correlation_inflation(r_fin, w, term.m.cluster)
    J_in = np.vstack([J * np.sqrt(w / k)[:, None], J_all[len(r_fin) :]])
    J_in, names_all, prior_all = _with_offsets(
        J_in, names, sigma_prior, offsets.size, opts.limb_offset_px
    )
    cov = analyse(J_in, names_all, prior_all, residual_scale=s)
    n = len(names)
    cov_sigma, cov_matrix = cov.sigma[:n], cov.matrix[:n, :n]
    inlier = w > 0
    px_after = np.abs(r_fin) * term.m.sigma_px
    px_before = np.abs(term.residuals(np.concatenate([x0, 0 * offsets]))) * term.m.sigma_px
    params = tuple(
        _judge(
            ParameterEstimate(
                name=n, unit=scene.parameters[n].unit, nominal=float(x0[j]),
                estimate=float(x[j]), sigma=float(cov_sigma[j]),
                prior_sigma=float(sigma_prior[j]),
            )
        )
        for j, n in enumerate(names)
    )  # fmt: skip
    point_rows: tuple[PointResidual, ...] = ()
    if clicks is not None:
        before, after = clicks.residuals_px(x0), clicks.residuals_px(x)
        point_rows = tuple(
            PointResidual(
                i, p.camera, p.feature, p.pixel,
                (float(before[i, 0]), float(before[i, 1])),
                (float(after[i, 0]), float(after[i, 1])),
                float(np.linalg.norm(after[i]) / p.sigma_px), False,
            )
            for i, p in enumerate(points)
        )  # fmt: skip
    n_in = int(inlier.sum())
    support = n_in / max(term.m.searched, 1)
    solver = (
        f"edges: {levels} pyramid levels, {passes} match-and-solve passes, {len(r_fin)} edge "
        f"samples in {len(images)} camera(s) ({n_in} inliers, Tukey scale "
        f"{robust_scale * term.m.sigma_px:.2f} px); {100 * support:.0f} % of the model's "
        f"{term.m.searched} visible edge samples found their edge"
    )
    if offsets.size:
        solver += "; limb offsets " + ", ".join(
            f"{c} {v:+.2f} px" for c, v in zip(cameras, offsets.tolist(), strict=True)
        )
    if support < MIN_SUPPORT:
        # Locked onto other edges: most of the model finds nothing where it is drawn.
        converged_level = False
        solver += f" (fewer than {100 * MIN_SUPPORT:.0f} %: the model is not where it is drawn)"
    cost = float(np.sum(w_all * r_all**2))
    return CalibrationResult(
        parameters=params,
        rms_px_before=float(np.sqrt(np.mean(px_before[inlier] ** 2))) if n_in else np.inf,
        rms_px_after=float(np.sqrt(np.mean(px_after[inlier] ** 2))) if n_in else np.inf,
        points=point_rows,
        outliers=(),
        unobservable=cov.unobservable,
        converged=bool(converged_level and inner_ok),
        residual_scale=s,
        covariance=cov_matrix,
        starts=(StartOutcome(tuple(x0.tolist()), cost, bool(converged_level), passes),),
        evaluations=evals,
        solver=solver,
    )
