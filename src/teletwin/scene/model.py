"""The scene model: objects with named parameters, cameras, the robot — one source of truth.

A :class:`Scene` is immutable; :meth:`Scene.with_values` returns a new scene with some named
parameters changed (how a world applies its errors and a calibration its estimate). Besides
the objects' ``<object>.<local>``, the camera mounts (``camera.<name>.<local>``) and the
robot base (``robot.base.<local>``) are named parameters (see :mod:`teletwin.scene.mounts`).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace
from functools import cached_property
from types import MappingProxyType

import numpy as np
import numpy.typing as npt

from teletwin.camera import Camera
from teletwin.errors import SceneError
from teletwin.geometry import SE3
from teletwin.pickling import FrozenPickle
from teletwin.scene.markers import Marker
from teletwin.scene.mesh_shape import MeshShape
from teletwin.scene.mounts import (
    CAMERA_LOCALS,
    CAMERA_PREFIX,
    DEFAULT_MOUNT_SIGMA,
    ROBOT_BASE_LOCALS,
    ROBOT_BASE_PREFIX,
    camera_mount_values,
    camera_with_mount,
    robot_base_values,
    robot_with_base,
)
from teletwin.scene.params import (
    DEFAULT_SIGMA,
    LOCAL_PARAMETERS,
    Kind,
    Parameter,
    closest_names,
    is_dimension,
    split_name,
)
from teletwin.scene.primitives import (
    Edge,
    Expanded,
    Feature,
    Geom,
    Joint,
    PlacedMarker,
    expand_object,
    marker_features,
    pose_from_values,
)
from teletwin.scene.robot import RobotSpec, forward_kinematics

__all__ = ["Scene", "SceneObject"]


@dataclass(frozen=True)
class SceneObject(FrozenPickle):
    """One object of the site.

    Attributes:
        name: unique object name, the prefix of its parameters and features.
        kind: primitive kind.
        values: local parameter name → nominal value (m, rad); complete for the kind.
        sigma: local parameter name → prior sigma (same units).
        rgba: colour, 0–1.
        mass_kg, friction, stiffness_n_per_m: physical properties (contact stiffness K).
        parent: parent object (buttons: the box they sit on).
        face: the parent's face (``"+x"`` … ``"-z"``), buttons only.
        joint_rad: articulation state for drawing (lever handle angle, rad).
        joint_range: articulation range (rad for hinges, m for slides).
        fixed: True for objects bolted to the site; False for free bodies (the ball).
        markers: fiducials on the object's box part (box, lever base, fan housing).
        mesh: the solid of a ``mesh`` object, object frame (None for the other kinds).
    """

    name: str
    kind: Kind
    values: Mapping[str, float]
    sigma: Mapping[str, float]
    rgba: tuple[float, float, float, float]
    mass_kg: float = 1.0
    friction: float = 0.8
    stiffness_n_per_m: float = 2.0e4
    parent: str | None = None
    face: str | None = None
    joint_rad: float = 0.0
    joint_range: tuple[float, float] = (0.0, 0.0)
    fixed: bool = True
    markers: tuple[Marker, ...] = ()
    mesh: MeshShape | None = None

    def __post_init__(self) -> None:
        if (self.kind == "mesh") != (self.mesh is not None):
            raise SceneError(
                f"{self.name}: a mesh object needs its MeshShape and only a mesh object has one "
                f"(kind {self.kind!r}, mesh {'given' if self.mesh is not None else 'None'})"
            )
        object.__setattr__(self, "values", MappingProxyType(dict(self.values)))
        object.__setattr__(self, "sigma", MappingProxyType(dict(self.sigma)))
        for local, v in self.values.items():
            if not np.isfinite(v):
                raise SceneError(f"{self.name}.{local} must be finite, got {v}")
            # A world's error or a calibration that makes a dimension ≤ 0 m is refused here,
            # for every command, not left for MuJoCo (or nothing) to notice.
            if is_dimension(local) and not v > 0:
                raise SceneError(f"{self.name}.{local} must be > 0 m, got {v:g} m")

    def parameter_names(self) -> list[str]:
        return [f"{self.name}.{local}" for local in LOCAL_PARAMETERS[self.kind]]


@dataclass(frozen=True)
class Scene(FrozenPickle):
    """A site's design data: objects, cameras (by name) and the robot.

    ``mount_sigma`` maps camera-mount and robot-base parameter names to their prior sigma
    where the scene file gives one; the others take :data:`DEFAULT_MOUNT_SIGMA`.
    ``robot_q_rad`` are the arm's joint angles for drawing (None: its home posture, where a
    site starts), which place the markers on its links.
    """

    name: str
    objects: Mapping[str, SceneObject]
    cameras: Mapping[str, Camera]
    robot: RobotSpec
    source: str = "<memory>"
    mount_sigma: Mapping[str, float] = field(default_factory=dict)
    robot_q_rad: tuple[float, float, float, float] | None = None
    _cache: dict[str, object] = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "objects", MappingProxyType(dict(self.objects)))
        object.__setattr__(self, "cameras", MappingProxyType(dict(self.cameras)))
        object.__setattr__(self, "mount_sigma", MappingProxyType(dict(self.mount_sigma)))

    # ----------------------------------------------------------------- parameters
    @cached_property
    def parameters(self) -> Mapping[str, Parameter]:
        """All named parameters, ``<object>.<local>`` → :class:`Parameter`."""
        out: dict[str, Parameter] = {}
        for obj in self.objects.values():
            for local in LOCAL_PARAMETERS[obj.kind]:
                name = f"{obj.name}.{local}"
                out[name] = Parameter(name, obj.values[local], obj.sigma[local])
        for prefix, values in self._mounts().items():
            for local, v in values.items():
                name = f"{prefix}.{local}"
                sigma = self.mount_sigma.get(name, DEFAULT_MOUNT_SIGMA[local])
                out[name] = Parameter(name, v, sigma)
        return MappingProxyType(out)

    def _mounts(self) -> dict[str, dict[str, float]]:
        """Frame prefix → its mount pose values: each camera, then the robot base."""
        out = {f"{CAMERA_PREFIX}.{n}": camera_mount_values(c) for n, c in self.cameras.items()}
        out[ROBOT_BASE_PREFIX] = robot_base_values(self.robot)
        return out

    @staticmethod
    def mount_of(name: str) -> tuple[str, str] | None:
        """``"camera.left.yaw"`` → ``("camera.left", "yaw")``; ``"robot.base.yaw"`` →
        ``("robot.base", "yaw")``; None for an object's parameter."""
        head, _, rest = name.partition(".")
        if head == CAMERA_PREFIX:
            cam, _, local = rest.partition(".")
            return (f"{CAMERA_PREFIX}.{cam}", local) if local in CAMERA_LOCALS else None
        if head == "robot" and rest.startswith("base."):
            local = rest.removeprefix("base.")
            return (ROBOT_BASE_PREFIX, local) if local in ROBOT_BASE_LOCALS else None
        return None

    def frame_values(self, frame: str) -> Mapping[str, float]:
        """The pose values (``position.x`` … ``yaw``) of an object, a camera mount
        (``camera.<name>``) or the robot base (``robot.base``)."""
        if frame in self.objects:
            return self.objects[frame].values
        mounts = self._mounts()
        if frame not in mounts:
            raise SceneError(
                f"unknown frame {frame!r}; valid: {sorted(self.objects) + list(mounts)}"
            )
        return mounts[frame]

    def check_parameter(self, name: str, *, where: str = "") -> None:
        """Raise :class:`SceneError` naming the nearest valid names if ``name`` is unknown."""
        if name not in self.parameters:
            near = closest_names(name, list(self.parameters))
            at = f"{where}: " if where else ""
            raise SceneError(f"{at}unknown parameter {name!r}; nearest valid names: {near}")

    def value(self, name: str) -> float:
        self.check_parameter(name)
        return self.parameters[name].nominal

    def with_values(self, values: Mapping[str, float], *, where: str = "") -> Scene:
        """A new scene with the named parameters set to ``values`` (absolute, m or rad)."""
        changed: dict[str, dict[str, float]] = {}
        mounts: dict[str, dict[str, float]] = {}
        for name, v in values.items():
            self.check_parameter(name, where=where)
            if not np.isfinite(v):
                raise SceneError(f"{where or 'with_values'}: {name} must be finite, got {v}")
            mount = self.mount_of(name)
            if mount is not None:
                mounts.setdefault(mount[0], {})[mount[1]] = float(v)
                continue
            obj, local = split_name(name)
            changed.setdefault(obj, dict(self.objects[obj].values))[local] = float(v)
        objects = dict(self.objects)
        for obj, vals in changed.items():
            try:
                objects[obj] = replace(objects[obj], values=vals)
            except SceneError as exc:
                raise SceneError(f"{where or 'with_values'}: {exc}") from None
        cameras, robot = dict(self.cameras), self.robot
        for prefix, vals in mounts.items():
            if prefix == ROBOT_BASE_PREFIX:
                robot = robot_with_base(robot, vals)
            else:
                cam = prefix.removeprefix(f"{CAMERA_PREFIX}.")
                cameras[cam] = camera_with_mount(cameras[cam], vals)
        return replace(self, objects=objects, cameras=cameras, robot=robot, _cache={})

    def with_offsets(self, offsets: Mapping[str, float], *, where: str = "") -> Scene:
        """A new scene with ``offsets`` added to the named parameters' current values."""
        for name in offsets:
            self.check_parameter(name, where=where)
        return self.with_values(
            {n: self.value(n) + float(d) for n, d in offsets.items()}, where=where
        )

    def with_object(self, obj: SceneObject) -> Scene:
        """A new scene with ``obj`` added (or replacing the object of its name).

        Raises:
            SceneError: its name is a mount prefix, or its parent is not a box here.
        """
        if obj.name in ("camera", "robot") or not obj.name.isidentifier():
            raise SceneError(f"object name {obj.name!r} must be an identifier, not camera/robot")
        if obj.parent is not None:
            parent = self.objects.get(obj.parent)
            if parent is None or parent.kind != "box":
                boxes = sorted(n for n, o in self.objects.items() if o.kind == "box")
                raise SceneError(f"{obj.name}.parent: {obj.parent!r} is not a box; boxes: {boxes}")
        return replace(self, objects={**self.objects, obj.name: obj}, _cache={})

    def without_object(self, name: str) -> Scene:
        """A new scene without object ``name`` (nor the buttons on it)."""
        if name not in self.objects:
            raise SceneError(f"unknown object {name!r}; valid: {sorted(self.objects)}")
        keep = {n: o for n, o in self.objects.items() if n != name and o.parent != name}
        return replace(self, objects=keep, _cache={})

    def with_mesh_object(
        self,
        name: str,
        vertices_m: npt.ArrayLike,
        faces: npt.ArrayLike,
        *,
        T_world_object: SE3 | None = None,
        rgba: tuple[float, float, float, float] = (0.7, 0.7, 0.7, 1.0),
        mass_kg: float = 0.3,
        friction: float = 0.8,
        stiffness_n_per_m: float = 3000.0,
        fixed: bool = False,
        sigma: Mapping[str, float] | None = None,
    ) -> Scene:
        """A new scene with a ``mesh`` object (e.g. a reconstructed surface) added, or
        replacing the mesh object of that name (a newer reconstruction).

        Args:
            vertices_m: (V, 3) metres in the object frame — the world frame when
                ``T_world_object`` is None (the object's pose is then the identity).
            faces: (F, 3) vertex indices, counter-clockwise seen from outside.
            T_world_object: the object's pose; only its position and yaw/pitch/roll are kept.
            sigma: prior sigma of its pose parameters (defaults otherwise).

        Raises:
            SceneError: bad vertices or faces, or a name already taken by another kind.
        """
        for what, v in (("mass_kg", mass_kg), ("friction", friction),
                        ("stiffness_n_per_m", stiffness_n_per_m)):  # fmt: skip
            if not (np.isfinite(v) and v > 0):
                raise SceneError(f"{name}.{what}: must be a positive finite number, got {v}")
        T = T_world_object if T_world_object is not None else SE3.identity()
        p = T.translation()
        roll, pitch, yaw = T.rotation().as_rpy_radians()
        values = {
            "position.x": float(p[0]), "position.y": float(p[1]), "position.z": float(p[2]),
            "roll": float(roll), "pitch": float(pitch), "yaw": float(yaw),
        }  # fmt: skip
        prior = {k: DEFAULT_SIGMA[k] for k in LOCAL_PARAMETERS["mesh"]}
        for k, v in (sigma or {}).items():
            if k not in prior or not (np.isfinite(v) and v > 0):
                raise SceneError(
                    f"{name}.sigma.{k}: must be a positive number for one of {list(prior)}"
                )
            prior[k] = float(v)
        if name in self.objects and self.objects[name].kind != "mesh":
            raise SceneError(f"{name}: already a {self.objects[name].kind} in this scene")
        obj = SceneObject(
            name=name, kind="mesh", values=values, sigma=prior, rgba=rgba, mass_kg=mass_kg,
            friction=friction, stiffness_n_per_m=stiffness_n_per_m, fixed=fixed,
            mesh=MeshShape(vertices_m, faces),  # type: ignore[arg-type]
        )  # fmt: skip
        return self.with_object(obj)

    def with_joint(self, obj: str, joint_rad: float) -> Scene:
        objects = dict(self.objects)
        objects[obj] = replace(objects[obj], joint_rad=float(joint_rad))
        return replace(self, objects=objects, _cache={})

    # ----------------------------------------------------------------- geometry
    def T_world_object(self, name: str) -> SE3:
        obj = self.objects[name]
        if obj.kind == "button":
            return self.expand(name).joints[0].T_world_joint
        return pose_from_values(obj.values)

    def expand(self, name: str) -> Expanded:
        """Geoms, features, edges and joints of one object (cached per scene value)."""
        key = f"expand:{name}"
        hit = self._cache.get(key)
        if isinstance(hit, Expanded):
            return hit
        obj = self.objects[name]
        parent_T = None
        if obj.parent is not None:
            parent_T = pose_from_values(self.objects[obj.parent].values)
        out = expand_object(
            obj.name,
            obj.kind,
            obj.values,
            rgba=obj.rgba,
            T_world_parent=parent_T,
            face=obj.face,
            joint_rad=obj.joint_rad,
            joint_range=obj.joint_range,
            markers=obj.markers,
            mesh=obj.mesh,
        )
        self._cache[key] = out
        return out

    def with_robot_q(self, q_rad: npt.ArrayLike) -> Scene:
        """A new scene with the arm drawn at joint angles ``q_rad`` (4,), e.g. the site's
        measured ones."""
        q = np.asarray(q_rad, dtype=np.float64).reshape(4)
        if not np.all(np.isfinite(q)):
            raise SceneError(f"robot joint angles must be finite, got {q.tolist()}")
        return replace(self, robot_q_rad=tuple(q.tolist()), _cache={})

    def robot_markers(self) -> tuple[list[Feature], list[PlacedMarker]]:
        """Corner features (``robot.marker_<id>.corner_<k>``) and planes of the robot's
        markers, in the world frame, at :attr:`robot_q_rad`."""
        if not self.robot.markers:
            return [], []
        frames = {"pedestal": self.robot.T_world_base}
        if any(m.link != "pedestal" for m in self.robot.markers):
            q = self.robot.home_q() if self.robot_q_rad is None else np.array(self.robot_q_rad)
            links = forward_kinematics(self.robot, q).as_matrix()  # (5, 4, 4)
            for i, name in enumerate(("turret", "upper_arm", "forearm", "hand")):
                frames[name] = SE3.from_matrix(links[i])
        return marker_features("robot", self.robot.markers, frames)

    def markers(self) -> list[PlacedMarker]:
        """Every fiducial of the scene, placed in the world."""
        return [m for e in self._all() for m in e.markers] + self.robot_markers()[1]

    def _all(self) -> Iterable[Expanded]:
        return (self.expand(n) for n in self.objects)

    def geoms(self) -> list[Geom]:
        return [g for e in self._all() for g in e.geoms]

    def edges(self) -> list[Edge]:
        return [g for e in self._all() for g in e.edges]

    def joints(self) -> list[Joint]:
        return [g for e in self._all() for g in e.joints]

    def features(self) -> dict[str, Feature]:
        out = {f.name: f for e in self._all() for f in e.features}
        out.update((f.name, f) for f in self.robot_markers()[0])
        return out

    def feature(self, name: str) -> Feature:
        obj = name.partition(".")[0]
        if obj in self.objects or obj == "robot":
            found = self.expand(obj).features if obj in self.objects else self.robot_markers()[0]
            for f in found:
                if f.name == name:
                    return f
        near = closest_names(name, list(self.features()))
        raise SceneError(f"unknown feature {name!r}; nearest valid names: {near}")

    def camera(self, name: str) -> Camera:
        if name not in self.cameras:
            raise SceneError(f"unknown camera {name!r}; valid: {sorted(self.cameras)}")
        return self.cameras[name]
