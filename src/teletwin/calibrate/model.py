"""The measurement model f(p, x) of model-based image measurement (Oyama §3.1).

``y = f(p, x) + ω`` (Oyama eq. 1): y are the clicked pixels, x the selected unknown scene
parameters, p everything else in the scene. f is the drawing procedure itself — parameters
→ feature points in the world → camera frame ``x_c = C x_b + x_g`` (Oyama eq. 6) → pixels
``x_i = K_x x_cx / x_cz`` (Oyama eqs. 7–8) plus lens distortion — so any parameter of any
object can be estimated, over any number of cameras, in one problem.

Only the objects that are observed are evaluated, and an object's features in its own frame
are recomputed only when one of its shape parameters changes, so a pose-only evaluation is
a handful of small matrix products.

The Jacobian of the whitened residuals is analytic for pose parameters (chain rule through
Oyama eqs. 6–8 and the lens distortion) and a forward difference, one column per parameter,
for shape parameters — the drawing procedure stays the definition of f, and a pose-only
solve (the common case) costs one vectorised evaluation per Jacobian instead of n + 1.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from teletwin.calibrate.correspondences import Correspondence
from teletwin.camera import Intrinsics
from teletwin.errors import CalibrationError, SceneError
from teletwin.geometry import SE3
from teletwin.scene import Scene, closest_names, expand_object, mount_values_to_T

__all__ = [
    "MeasurementModel",
    "PoseProblem",
    "PosedPoints",
    "camera_arrays",
    "camera_transforms",
    "projection_jacobian",
    "rpy_matrix_and_derivatives",
]

FloatArray = npt.NDArray[np.float64]

_FD_STEP = 1e-7  # forward-difference step for non-pose parameters, m or rad
_POSE = ("position.x", "position.y", "position.z", "roll", "pitch", "yaw")


def _rpy_matrix(roll: float, pitch: float, yaw: float) -> FloatArray:
    """``Rz(yaw) Ry(pitch) Rx(roll)`` — the scene's convention, as a plain 3×3."""
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def rpy_matrix_and_derivatives(
    roll: float, pitch: float, yaw: float
) -> tuple[FloatArray, FloatArray]:
    """``R = Rz(yaw) Ry(pitch) Rx(roll)`` and (3, 3, 3) ∂R/∂(roll, pitch, yaw)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    m = np.array(
        [
            [
                [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                [-sp, cp * sr, cp * cr],
            ],
            [  # ∂/∂roll
                [0.0, cy * sp * cr + sy * sr, -cy * sp * sr + sy * cr],
                [0.0, sy * sp * cr - cy * sr, -sy * sp * sr - cy * cr],
                [0.0, cp * cr, -cp * sr],
            ],
            [  # ∂/∂pitch
                [-cy * sp, cy * cp * sr, cy * cp * cr],
                [-sy * sp, sy * cp * sr, sy * cp * cr],
                [-cp, -sp * sr, -sp * cr],
            ],
            [  # ∂/∂yaw
                [-sy * cp, -sy * sp * sr - cy * cr, -sy * sp * cr + cy * sr],
                [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                [0.0, 0.0, 0.0],
            ],
        ]
    )
    return m[0], m[1:]


def projection_jacobian(intr: Intrinsics, p_camera: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Pixels (N, 2) of camera-frame points (N, 3) and (N, 2, 3) ∂pixel/∂p_camera.

    ``u = fx·x_d + cx`` with ``(x_d, y_d) = distort(x/z, y/z)`` (Oyama eqs. 7–8 and OpenCV's
    k1 k2 p1 p2 k3 model, as :meth:`Intrinsics.project_camera`).
    """
    z = p_camera[:, 2]
    iz = 1.0 / z
    x, y = p_camera[:, 0] * iz, p_camera[:, 1] * iz
    n = p_camera.shape[0]
    # ∂(x, y)/∂p_camera
    dn = np.zeros((n, 2, 3))
    dn[:, 0, 0] = iz
    dn[:, 1, 1] = iz
    dn[:, 0, 2] = -x * iz
    dn[:, 1, 2] = -y * iz
    if intr.has_distortion:
        k1, k2, p1, p2, k3 = intr.distortion
        r2 = x * x + y * y
        radial = 1 + k1 * r2 + k2 * r2 * r2 + k3 * r2 * r2 * r2
        dradial = k1 + 2 * k2 * r2 + 3 * k3 * r2 * r2  # ∂radial/∂r2
        xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        D = np.empty((n, 2, 2))
        D[:, 0, 0] = radial + 2 * x * x * dradial + 2 * p1 * y + 6 * p2 * x
        D[:, 0, 1] = 2 * x * y * dradial + 2 * p1 * x + 2 * p2 * y
        D[:, 1, 0] = 2 * x * y * dradial + 2 * p1 * x + 2 * p2 * y
        D[:, 1, 1] = radial + 2 * y * y * dradial + 6 * p1 * y + 2 * p2 * x
        dn = D @ dn
        x, y = xd, yd
    f = np.array([intr.fx, intr.fy])
    uv = np.stack([x, y], axis=1) * f + np.array([intr.cx, intr.cy])
    return uv, dn * f[None, :, None]


def camera_transforms(
    scene: Scene, cameras: Sequence[str]
) -> dict[str, tuple[FloatArray, FloatArray]]:
    """Camera name → (R, t) of ``T_camera_world`` for the distinct names in ``cameras``."""
    out = {}
    for c in dict.fromkeys(cameras):
        # T_camera_world = T_world_camera⁻¹ from its matrix: R_cw = R_wcᵀ, t_cw = −R_wcᵀ t_wc.
        T = scene.cameras[c].T_world_camera
        R = T.rotation().as_matrix()
        out[c] = (R.T, -(R.T @ T.translation()))
    return out


def camera_arrays(
    cameras: Sequence[str],
    intrinsics: Mapping[str, Intrinsics],
    transforms: Mapping[str, tuple[FloatArray, FloatArray]],
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """``cameras``' ``T_camera_world`` and intrinsics as the compiled projection takes them
    (``calibrate._edges_compiled.project``): R (C, 3, 3), t (C, 3), fx fy cx cy (C, 4) and
    k1 k2 p1 p2 k3 (C, 5), in the order of ``cameras``."""
    intr = [intrinsics[c] for c in cameras]
    return (
        np.array([transforms[c][0] for c in cameras], dtype=np.float64).reshape(-1, 3, 3),
        np.array([transforms[c][1] for c in cameras], dtype=np.float64).reshape(-1, 3),
        np.array([[i.fx, i.fy, i.cx, i.cy] for i in intr], dtype=np.float64).reshape(-1, 4),
        np.array([i.distortion for i in intr], dtype=np.float64).reshape(-1, 5),
    )


class PosedPoints:
    """Points fixed in object frames, seen by cameras: pixels and ∂pixel/∂x in one pass.

    Row k is the point ``local[k]`` (metres, in the frame of object ``frames[k]``) seen by
    camera ``cameras[k]``. The frame object's pose is its nominal pose with the estimated
    slots of x (``<frame>.position.x`` … ``.yaw``) put in; other parameters do not move the
    points (the caller differentiates those itself).
    """

    def __init__(
        self,
        scene: Scene,
        names: Sequence[str],
        frames: Sequence[str],
        local: FloatArray,
        cameras: Sequence[str],
        *,
        cams: Mapping[str, tuple[FloatArray, FloatArray]] | None = None,
    ) -> None:
        index = {n: i for i, n in enumerate(names)}
        self.n = len(names)
        self.m = len(frames)
        self._groups: list[tuple[FloatArray, npt.NDArray[np.intp], npt.NDArray[np.intp]]] = []
        self._frames: list[tuple[FloatArray, npt.NDArray[np.intp], npt.NDArray[np.intp]]] = []
        self._rows: list[npt.NDArray[np.intp]] = []
        self._cam_rows: list[list[tuple[str, npt.NDArray[np.intp]]]] = []
        self._local = np.asarray(local, dtype=np.float64)
        self._cams = dict(cams) if cams is not None else camera_transforms(scene, cameras)
        self._intr = {c: scene.cameras[c].intrinsics for c in self._cams}
        frames_arr = np.asarray(frames)
        cams_arr = np.asarray(cameras)
        for frame in sorted(set(frames)):
            rows = np.flatnonzero(frames_arr == frame)
            fv = scene.frame_values(frame)
            nominal = np.array([fv.get(key, 0.0) for key in _POSE])
            slots = np.array(
                [k for k, key in enumerate(_POSE) if f"{frame}.{key}" in index], dtype=np.intp
            )
            where = np.array([index[f"{frame}.{_POSE[k]}"] for k in slots], dtype=np.intp)
            self._frames.append((nominal, slots, where))
            self._rows.append(rows)
            self._cam_rows.append(
                [(c, rows[cams_arr[rows] == c]) for c in sorted(set(cams_arr[rows].tolist()))]
            )

    @property
    def local(self) -> FloatArray:
        """(M, 3) the points in their frame objects' frames."""
        return self._local

    def evaluate(
        self,
        x: FloatArray,
        *,
        jacobian: bool = True,
        local: FloatArray | None = None,
        cams: Mapping[str, tuple[FloatArray, FloatArray]] | None = None,
    ) -> tuple[FloatArray, FloatArray | None]:
        """(M, 2) pixels and, if asked, (M, 2, n) ∂pixel/∂x (zero for non-pose columns).

        ``local`` (M, 3) replaces the points' object-frame coordinates (shape changes);
        ``cams`` replaces cameras' ``T_camera_world`` as (R, t) (camera-mount parameters).
        """
        points = self._local if local is None else local
        cams = self._cams if cams is None else {**self._cams, **cams}
        uv = np.empty((self.m, 2))
        J = np.zeros((self.m, 2, self.n)) if jacobian else None
        for (nominal, slots, where), cam_rows in zip(self._frames, self._cam_rows, strict=True):
            pose = nominal.copy()
            pose[slots] = x[where]
            if J is None:
                R = _rpy_matrix(pose[3], pose[4], pose[5])
                for cam, rows in cam_rows:
                    Rc, tc = cams[cam]
                    # x_c = C x_b + x_g (Oyama eq. 6) with the object pose folded in.
                    p_c = points[rows] @ (Rc @ R).T + (Rc @ pose[:3] + tc)
                    uv[rows] = self._intr[cam].project_camera(p_c)
                continue
            R, dR = rpy_matrix_and_derivatives(pose[3], pose[4], pose[5])
            for cam, rows in cam_rows:
                Rc, tc = cams[cam]
                p_l = points[rows]
                p_c = p_l @ (Rc @ R).T + (Rc @ pose[:3] + tc)
                uv_c, dpix = projection_jacobian(self._intr[cam], p_c)
                uv[rows] = uv_c
                if slots.size == 0:
                    continue
                # ∂p_camera/∂pose: Rc e_k for a position, Rc (∂R/∂θ) p_local for an angle.
                dpc = np.empty((rows.size, 3, 6))
                dpc[:, :, :3] = Rc
                dpc[:, :, 3:] = (
                    (p_l @ (Rc @ dR).transpose(2, 0, 1).reshape(3, 9))
                    .reshape(-1, 3, 3)
                    .transpose(0, 2, 1)
                )
                J[rows[:, None], :, where[None, :]] = (dpix @ dpc[:, :, slots]).transpose(0, 2, 1)
        return uv, J


def _refuse_one_pixel(points: Sequence[Correspondence]) -> None:
    """Refuse a camera whose clicks on 3 or more different features lie within 1 px.

    Distinct features of rigid objects meet in one pixel only at infinite distance: the
    fit would "converge" with the object kilometres away.
    """
    by_camera: dict[str, list[int]] = {}
    for i, p in enumerate(points):
        by_camera.setdefault(p.camera, []).append(i)
    for cam, rows in by_camera.items():
        features = {points[i].feature for i in rows}
        if len(features) < 3:
            continue
        pix = np.array([points[i].pixel for i in rows])
        centre = pix.mean(axis=0)
        if np.max(np.linalg.norm(pix - centre, axis=1)) < 1.0:
            raise CalibrationError(
                f"points of camera {cam!r}: {len(rows)} clicks on {len(features)} different "
                f"features all lie within 1 px of [{centre[0]:.1f}, {centre[1]:.1f}]; click "
                "each feature where it appears in that camera's image"
            )


@dataclass(frozen=True)
class PoseProblem:
    """A pose-only point problem as arrays, for a compiled solver (see
    :meth:`MeasurementModel.pose_problem`): point k is ``local[k]`` (metres, in the frame of
    frame object ``frame[k]``) seen by camera ``cam[k]``, clicked at ``y[k]`` (px) with
    ``sigma_px[k]``.

    Attributes:
        nominal: (F, 6) the frame objects' nominal x y z roll pitch yaw.
        columns: (F, 6) int, where each pose slot is in x (−1: not estimated).
        Rc: (C, 3, 3) and ``tc`` (C, 3): the cameras' ``T_camera_world``.
        intr: (C, 4) fx fy cx cy; ``dist`` (C, 5) k1 k2 p1 p2 k3.
    """

    local: FloatArray
    frame: npt.NDArray[np.intp]
    cam: npt.NDArray[np.intp]
    nominal: FloatArray
    columns: npt.NDArray[np.intp]
    Rc: FloatArray
    tc: FloatArray
    intr: FloatArray
    dist: FloatArray
    y: FloatArray
    sigma_px: FloatArray

    def rows(self, keep: npt.NDArray[np.bool_]) -> PoseProblem:
        """The points where ``keep`` (M,) is true only."""
        return PoseProblem(
            self.local[keep], self.frame[keep], self.cam[keep], self.nominal, self.columns,
            self.Rc, self.tc, self.intr, self.dist, self.y[keep], self.sigma_px[keep],
        )  # fmt: skip


@dataclass
class _Term:
    """The observed features of one object, posed by its frame object."""

    obj: str
    frame: str
    shape_keys: tuple[str, ...]
    feature_names: list[str]
    point_index: npt.NDArray[np.intp]  # which correspondence each row is
    feature_index: npt.NDArray[np.intp]  # row into feature_names
    camera_rows: dict[str, npt.NDArray[np.intp]]  # camera → rows of this term
    pose_nominal: FloatArray  # (6,) x y z roll pitch yaw of the frame object
    pose_slots: npt.NDArray[np.intp]  # which of the 6 are estimated …
    pose_index: npt.NDArray[np.intp]  # … and where they are in x


class MeasurementModel:
    """f(x) for a scene, a list of correspondences and the parameters to estimate.

    Raises:
        CalibrationError: unknown camera, feature or parameter (with the nearest valid
            names); fewer residuals than parameters; a feature behind its camera.
    """

    def __init__(
        self,
        scene: Scene,
        points: Sequence[Correspondence],
        estimate: Sequence[str],
        *,
        alone: bool = True,
    ) -> None:
        """``alone=False``: the points join other residuals (edges), so fewer residuals
        than parameters are not refused."""
        if not estimate:
            raise CalibrationError("nothing to estimate: give parameter names (--estimate a,b)")
        if len(set(estimate)) != len(estimate):
            raise CalibrationError(f"estimate lists a parameter twice: {list(estimate)}")
        for name in estimate:
            try:
                scene.check_parameter(name, where="estimate")
            except SceneError as exc:
                raise CalibrationError(str(exc)) from None
        if alone and 2 * len(points) < len(estimate):
            need = (len(estimate) + 1) // 2 - len(points)
            raise CalibrationError(
                f"{len(points)} points give {2 * len(points)} residuals for {len(estimate)} "
                f"parameters; click at least {need} more point(s)"
            )
        all_features = scene.features()
        for i, p in enumerate(points):
            if p.camera not in scene.cameras:
                raise CalibrationError(
                    f"points[{i}]: unknown camera {p.camera!r}; valid: {sorted(scene.cameras)}"
                )
            if p.feature not in all_features:
                near = closest_names(p.feature, list(all_features))
                raise CalibrationError(
                    f"points[{i}]: unknown feature {p.feature!r}; nearest valid names: {near}"
                )
            intr = scene.cameras[p.camera].intrinsics
            if not intr.inside(np.array(p.pixel)):
                raise CalibrationError(
                    f"points[{i}] ({p.camera} {p.feature}): pixel {list(p.pixel)} is outside "
                    f"the {intr.width}x{intr.height} image"
                )
        _refuse_one_pixel(points)
        self.scene = scene
        self.names: tuple[str, ...] = tuple(estimate)
        self.points: tuple[Correspondence, ...] = tuple(points)
        self.x0 = np.array([scene.value(n) for n in estimate])
        self.sigma_prior = np.array([scene.parameters[n].sigma for n in estimate])
        self.y = np.array([p.pixel for p in points], dtype=np.float64)
        self.sigma_px = np.array([p.sigma_px for p in points], dtype=np.float64)
        self._cams = camera_transforms(scene, [p.camera for p in points])
        # camera → [(mount local, column)] of estimated camera.<name>.* (teletwin.scene.mounts)
        self._mount_columns: dict[str, list[tuple[str, int]]] = {}
        for j, name in enumerate(self.names):
            mount = scene.mount_of(name)
            if mount is not None and mount[0].startswith("camera."):
                cam = mount[0].removeprefix("camera.")
                self._mount_columns.setdefault(cam, []).append((mount[1], j))
        self._index = {n: i for i, n in enumerate(self.names)}
        self._intr = {name: cam.intrinsics for name, cam in scene.cameras.items()}
        self._terms = self._build_terms()
        self._local_cache: dict[tuple[str, tuple[float, ...]], FloatArray] = {}
        frames = [""] * len(points)
        for term in self._terms:
            for k in term.point_index:
                frames[int(k)] = term.frame
        self._shape_varies = any(
            f"{term.obj}.{k}" in self._index for term in self._terms for k in term.shape_keys
        )
        self._posed = PosedPoints(
            scene,
            self.names,
            frames,
            self._local_points(self.x0),
            [p.camera for p in points],
            cams=self._cams,
        )
        pose_names = {f"{term.frame}.{k}" for term in self._terms for k in _POSE}
        seen = {term.obj for term in self._terms} | {term.frame for term in self._terms}
        # Columns the analytic Jacobian does not cover are differenced one by one; those of
        # objects no point lies on are exactly zero (they move no point).
        self._numeric_columns = np.array(
            [
                j
                for j, n in enumerate(self.names)
                if n not in pose_names
                and not (n.partition(".")[0] in scene.objects and n.partition(".")[0] not in seen)
            ],
            dtype=np.intp,
        )
        behind = self._behind(self.x0)
        if behind:
            raise CalibrationError(
                "feature(s) behind their camera at the nominal parameters: "
                + ", ".join(f"points[{i}] ({points[i].camera} {points[i].feature})" for i in behind)
            )

    # ----------------------------------------------------------------- setup
    def _build_terms(self) -> list[_Term]:
        by_obj: dict[str, list[int]] = {}
        for i, p in enumerate(self.points):
            by_obj.setdefault(p.feature.partition(".")[0], []).append(i)
        terms = []
        for obj, rows in by_obj.items():
            o = self.scene.objects.get(obj)
            # The robot's markers ride on its base, posed by robot.base.* (teletwin.scene.mounts).
            if o is None:
                frame = "robot.base"
            else:
                frame = o.parent if o.kind == "button" and o.parent else obj
            names = sorted({self.points[i].feature for i in rows})
            fidx = np.array([names.index(self.points[i].feature) for i in rows], dtype=np.intp)
            cams: dict[str, list[int]] = {}
            for k, i in enumerate(rows):
                cams.setdefault(self.points[i].camera, []).append(k)
            shape_keys = (
                ()
                if o is None
                else tuple(k for k in o.values if (o.kind == "button" or k not in _POSE))
            )
            fv = self.scene.frame_values(frame)
            slots = [k for k, key in enumerate(_POSE) if f"{frame}.{key}" in self._index]
            terms.append(
                _Term(
                    obj,
                    frame,
                    shape_keys,
                    names,
                    np.array(rows, dtype=np.intp),
                    fidx,
                    {c: np.array(v, dtype=np.intp) for c, v in cams.items()},
                    np.array([fv.get(key, 0.0) for key in _POSE]),
                    np.array(slots, dtype=np.intp),
                    np.array([self._index[f"{frame}.{_POSE[k]}"] for k in slots], dtype=np.intp),
                )
            )
        return terms

    def _value(self, x: FloatArray, obj: str, local: str) -> float:
        i = self._index.get(f"{obj}.{local}")
        return float(x[i]) if i is not None else self.scene.objects[obj].values[local]

    def _local_features(self, term: _Term, x: FloatArray) -> FloatArray:
        """(F, 3) features of ``term.obj`` in its frame object's frame."""
        shape = tuple(self._value(x, term.obj, k) for k in term.shape_keys)
        key = (term.obj, shape)
        hit = self._local_cache.get(key)
        if hit is not None:
            return hit
        o = self.scene.objects.get(term.obj)
        if o is None or shape == tuple(o.values[k] for k in term.shape_keys):
            # The design shape: the scene's own (cached) features, taken into the frame.
            R0 = _rpy_matrix(*term.pose_nominal[3:])
            p_world = np.stack([self.scene.feature(n).p_world for n in term.feature_names])
            local = (p_world - term.pose_nominal[:3]) @ R0
            self._local_cache[key] = local
            return local
        values = dict(o.values)
        values.update(zip(term.shape_keys, shape, strict=True))
        if o.kind != "button":
            values.update({k: 0.0 for k in _POSE if k in values})
        expanded = expand_object(
            o.name,
            o.kind,
            values,
            rgba=o.rgba,
            T_world_parent=SE3.identity(),
            face=o.face,
            joint_rad=o.joint_rad,
            joint_range=o.joint_range,
            markers=o.markers,
        )
        by_name = {f.name: f.p_world for f in expanded.features}
        local = np.stack([by_name[n] for n in term.feature_names])
        if len(self._local_cache) > 256:
            self._local_cache.clear()
        self._local_cache[key] = local
        return local

    def _local_points(self, x: FloatArray) -> FloatArray:
        """(M, 3) each correspondence's feature in its frame object's frame."""
        out = np.empty((len(self.points), 3))
        for term in self._terms:
            out[term.point_index] = self._local_features(term, x)[term.feature_index]
        return out

    def _world(self, term: _Term, x: FloatArray) -> FloatArray:
        local = self._local_features(term, x)
        pose = term.pose_nominal.copy()
        pose[term.pose_slots] = x[term.pose_index]
        R = _rpy_matrix(pose[3], pose[4], pose[5])
        return local @ R.T + pose[:3]

    # ----------------------------------------------------------------- evaluation
    def camera_points(self, x: npt.ArrayLike) -> FloatArray:
        """(M, 3) each correspondence's feature in its camera's frame at parameters x."""
        xv = np.asarray(x, dtype=np.float64)
        out = np.empty((len(self.points), 3))
        for term in self._terms:
            world = self._world(term, xv)[term.feature_index]
            for cam, rows in term.camera_rows.items():
                R, t = self._cams[cam]
                out[term.point_index[rows]] = world[rows] @ R.T + t
        return out

    def predict(self, x: npt.ArrayLike) -> FloatArray:
        """(M, 2) predicted pixels f(p, x)."""
        xv = np.asarray(x, dtype=np.float64)
        local = self._local_points(xv) if self._shape_varies else None
        return self._posed.evaluate(xv, jacobian=False, local=local, cams=self._cams_at(xv))[0]

    def _cams_at(self, x: FloatArray) -> dict[str, tuple[FloatArray, FloatArray]] | None:
        """(R, t) of ``T_camera_world`` for the cameras whose mount is estimated, at x."""
        if not self._mount_columns:
            return None
        out = {}
        for cam, columns in self._mount_columns.items():
            values = dict(self.scene.frame_values(f"camera.{cam}"))
            values.update((local, float(x[j])) for local, j in columns)
            T = mount_values_to_T(values).inverse()
            out[cam] = (T.rotation().as_matrix(), T.translation())
        return out

    def whitened_and_jacobian(self, x: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """(2M,) whitened residuals and their (2M, n) Jacobian ∂r/∂x at x.

        Pose columns are analytic; the others are forward differences of the drawing
        procedure with a 1e-7 step (m or rad), as the paper's numerical Jacobian.
        """
        xv = np.asarray(x, dtype=np.float64)
        local = self._local_points(xv) if self._shape_varies else None
        uv, dpix = self._posed.evaluate(xv, jacobian=True, local=local, cams=self._cams_at(xv))
        assert dpix is not None
        inv = 1.0 / self.sigma_px
        r = ((self.y - uv) * inv[:, None]).reshape(-1)
        J = -(dpix * inv[:, None, None]).reshape(-1, len(self.names))
        r_plain = self.whitened(xv) if self._numeric_columns.size else r
        for j in self._numeric_columns:
            xp = xv.copy()
            xp[j] += _FD_STEP
            J[:, j] = (self.whitened(xp) - r_plain) / _FD_STEP
        return r, J

    def jacobian(self, x: npt.ArrayLike) -> FloatArray:
        """(2M, n) ∂(whitened residuals)/∂x (see :meth:`whitened_and_jacobian`)."""
        return self.whitened_and_jacobian(x)[1]

    def residuals_px(self, x: npt.ArrayLike) -> FloatArray:
        """(M, 2) y − f(p, x), pixels."""
        return self.y - self.predict(x)

    def whitened(self, x: npt.ArrayLike) -> FloatArray:
        """(2M,) W^½ (y − f): each coordinate divided by its sigma (W = Cov(ω)⁻¹, Oyama eq. 2)."""
        return (self.residuals_px(x) / self.sigma_px[:, None]).reshape(-1)

    def _behind(self, x: FloatArray) -> list[int]:
        z = self.camera_points(x)[:, 2]
        return [int(i) for i in np.flatnonzero(~(z > 1e-3))]

    def pose_problem(self) -> PoseProblem | None:
        """The problem as arrays when no parameter is a shape or a camera mount (only pose
        slots of frame objects; those of objects no point lies on have zero columns):
        :meth:`whitened` and :meth:`jacobian` are then :class:`PoseProblem`'s residuals and
        their Jacobian. None otherwise."""
        if self._shape_varies or self._mount_columns or self._numeric_columns.size:
            return None
        frames = sorted({term.frame for term in self._terms})
        cams = sorted({p.camera for p in self.points})
        frame = np.empty(len(self.points), dtype=np.intp)
        nominal = np.zeros((len(frames), 6))
        columns = np.full((len(frames), 6), -1, dtype=np.intp)
        for term in self._terms:
            f = frames.index(term.frame)
            frame[term.point_index] = f
            nominal[f] = term.pose_nominal
            columns[f, term.pose_slots] = term.pose_index
        Rc, tc, intr, dist = camera_arrays(cams, self._intr, self._cams)
        return PoseProblem(
            local=np.ascontiguousarray(self._posed.local),
            frame=frame,
            cam=np.array([cams.index(p.camera) for p in self.points], dtype=np.intp),
            nominal=nominal,
            columns=columns,
            Rc=Rc,
            tc=tc,
            intr=intr,
            dist=dist,
            y=np.ascontiguousarray(self.y),
            sigma_px=np.ascontiguousarray(self.sigma_px),
        )

    def values(self, x: npt.ArrayLike) -> Mapping[str, float]:
        return dict(zip(self.names, np.asarray(x, dtype=np.float64).tolist(), strict=True))

    def unit(self, name: str) -> str:
        return self.scene.parameters[name].unit
