"""The measurement model f(p, x) of model-based image measurement (Oyama §3.1).

``y = f(p, x) + ω`` (Oyama eq. 1): y are the clicked pixels, x the selected unknown scene
parameters, p everything else in the scene. f is the drawing procedure itself — parameters
→ feature points in the world → camera frame ``x_c = C x_b + x_g`` (Oyama eq. 6) → pixels
``x_i = K_x x_cx / x_cz`` (Oyama eqs. 7–8) plus lens distortion — so any parameter of any
object can be estimated, over any number of cameras, in one problem.

Only the objects that are observed are evaluated, and an object's features in its own frame
are recomputed only when one of its shape parameters changes, so a pose-only evaluation is
a handful of small matrix products.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from teletwin.calibrate.correspondences import Correspondence
from teletwin.errors import CalibrationError, SceneError
from teletwin.geometry import SE3
from teletwin.scene import Scene, closest_names, expand_object

__all__ = ["MeasurementModel"]

FloatArray = npt.NDArray[np.float64]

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
    ) -> None:
        if not estimate:
            raise CalibrationError("nothing to estimate: give parameter names (--estimate a,b)")
        if len(set(estimate)) != len(estimate):
            raise CalibrationError(f"estimate lists a parameter twice: {list(estimate)}")
        for name in estimate:
            try:
                scene.check_parameter(name, where="estimate")
            except SceneError as exc:
                raise CalibrationError(str(exc)) from None
        if 2 * len(points) < len(estimate):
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
        self._cams = {
            name: (cam.T_camera_world.rotation().as_matrix(), cam.T_camera_world.translation())
            for name, cam in scene.cameras.items()
        }
        self._index = {n: i for i, n in enumerate(self.names)}
        self._intr = {name: cam.intrinsics for name, cam in scene.cameras.items()}
        self._terms = self._build_terms()
        self._local_cache: dict[tuple[str, tuple[float, ...]], FloatArray] = {}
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
            o = self.scene.objects[obj]
            frame = o.parent if o.kind == "button" and o.parent else obj
            names = sorted({self.points[i].feature for i in rows})
            fidx = np.array([names.index(self.points[i].feature) for i in rows], dtype=np.intp)
            cams: dict[str, list[int]] = {}
            for k, i in enumerate(rows):
                cams.setdefault(self.points[i].camera, []).append(k)
            shape_keys = tuple(k for k in o.values if (o.kind == "button" or k not in _POSE))
            fv = self.scene.objects[frame].values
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
        o = self.scene.objects[term.obj]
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
        )
        by_name = {f.name: f.p_world for f in expanded.features}
        local = np.stack([by_name[n] for n in term.feature_names])
        if len(self._local_cache) > 256:
            self._local_cache.clear()
        self._local_cache[key] = local
        return local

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
        out = np.empty((len(self.points), 2))
        for term in self._terms:
            world = self._world(term, xv)[term.feature_index]
            for cam, rows in term.camera_rows.items():
                R, t = self._cams[cam]
                out[term.point_index[rows]] = self._intr[cam].project_camera(world[rows] @ R.T + t)
        return out

    def residuals_px(self, x: npt.ArrayLike) -> FloatArray:
        """(M, 2) y − f(p, x), pixels."""
        return self.y - self.predict(x)

    def whitened(self, x: npt.ArrayLike) -> FloatArray:
        """(2M,) W^½ (y − f): each coordinate divided by its sigma (W = Cov(ω)⁻¹, Oyama eq. 2)."""
        return (self.residuals_px(x) / self.sigma_px[:, None]).reshape(-1)

    def _behind(self, x: FloatArray) -> list[int]:
        z = self.camera_points(x)[:, 2]
        return [int(i) for i in np.flatnonzero(~(z > 1e-3))]

    def values(self, x: npt.ArrayLike) -> Mapping[str, float]:
        return dict(zip(self.names, np.asarray(x, dtype=np.float64).tolist(), strict=True))

    def unit(self, name: str) -> str:
        return self.scene.parameters[name].unit
