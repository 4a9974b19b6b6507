"""Read and validate scene files (YAML); errors name the file and the field.

Schema (lengths in metres, angles in radians unless the key ends in ``_deg``)::

    name: smoke-lever
    robot: {base_position: [x, y, z], base_yaw: 0.0, ...}
    cameras:
      left:
        intrinsics: {fx: 525, fy: 525, cx: 319.5, cy: 239.5, width: 640, height: 480}
        distortion: [k1, k2, p1, p2, k3]          # optional, OpenCV order
        position: [x, y, z]
        look_at: [x, y, z]                         # or rpy: [r, p, y] of the OpenCV frame
    objects:
      lever:
        kind: lever                                # box|cylinder|sphere|lever|button|fan|mesh
        position: [x, y, z]
        rpy: [roll, pitch, yaw]                    # or rpy_deg
        size: [x, y, z]                            # box, lever base, fan housing
        radius: 0.012                              # cylinder, sphere, lever handle, button, fan
        length: 0.25                               # cylinder, lever handle, button
        color: [r, g, b] or [r, g, b, a]           # 0–1; pure blue is the chroma key
        mass_kg: 0.5
        friction: 0.8
        stiffness_n_per_m: 2.0e4
        sigma: {position.x: 0.05, yaw: 0.1}        # prior sigma; defaults otherwise
        parent: box                                # button only
        face: "-x"                                 # button only
        joint_range: [0.0, 1.22]                   # lever (rad) / button travel (m)
        fixed: true                                # false for free bodies (the ball)
        markers:                                   # box, lever (base), fan (housing)
          - {id: 3, family: DICT_4X4_50, size_m: 0.05, face: "+x", offset: [0.0, -0.04]}
      mug:
        kind: mesh                                 # a solid given by its triangles:
        shape: mug                                 # mug|bottle|bracket (teletwin.scene.meshes)
        dimensions: {radius: 0.04, height: 0.10}   # the shape's named sizes; defaults otherwise
        # or vertices: [[x, y, z], ...] (object frame) and faces: [[i, j, k], ...] (outward)

A camera or the robot may give ``sigma:`` for its mount parameters (``camera.left.yaw``,
``robot.base.position.x``; see :mod:`teletwin.scene.mounts`), and the robot ``markers:``
posed in its base frame (``position``, ``rpy_deg``). Marker ids are unique per family.
"""

from __future__ import annotations

from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any, cast

import numpy as np

from teletwin.camera import Camera, Intrinsics, look_at
from teletwin.errors import CameraError, GeometryError, SceneError
from teletwin.geometry import SE3, SO3
from teletwin.scene.faces import FACES
from teletwin.scene.fields import boolean, check_keys, integer, mapping, number, shown, text, vector
from teletwin.scene.markers import Marker, parse_markers
from teletwin.scene.mesh_shape import MeshShape
from teletwin.scene.meshes import SHAPES, procedural_mesh
from teletwin.scene.model import Scene, SceneObject
from teletwin.scene.mounts import (
    CAMERA_LOCALS,
    CAMERA_PREFIX,
    RESERVED_NAMES,
    ROBOT_BASE_LOCALS,
    ROBOT_BASE_PREFIX,
)
from teletwin.scene.params import DEFAULT_SIGMA, LOCAL_PARAMETERS, Kind, closest_names
from teletwin.scene.robot import parse_robot
from teletwin.scene.yaml_file import read_yaml

__all__ = [
    "builtin_scene_names",
    "load_scene",
    "parse_object",
    "parse_scene",
    "read_yaml",
    "resolve_scene_path",
]

_OBJECT_KEYS = {
    "kind", "position", "rpy", "rpy_deg", "size", "radius", "length", "color", "mass_kg",
    "friction", "stiffness_n_per_m", "sigma", "parent", "face", "joint_range", "fixed",
    "markers", "shape", "dimensions", "vertices", "faces",
}  # fmt: skip
_CAMERA_KEYS = {"intrinsics", "distortion", "position", "look_at", "rpy", "sigma"}
_MARKER_KINDS = ("box", "lever", "fan")
_INTRINSICS_KEYS = ("fx", "fy", "cx", "cy", "width", "height")
_TOP_KEYS = {"name", "robot", "cameras", "objects", "description"}
_KEY_COLOUR = (0.0, 0.0, 1.0)


def builtin_scene_names() -> list[str]:
    root = resources.files("teletwin.scene") / "builtin"
    return sorted(p.name.removesuffix(".yaml") for p in root.iterdir() if p.name.endswith(".yaml"))


def resolve_scene_path(name_or_path: str | Path) -> Path:
    """A built-in scene name or a path → the YAML file path.

    Raises:
        SceneError: neither a built-in name nor an existing file.
    """
    name = str(name_or_path)
    if name in builtin_scene_names():
        return Path(str(resources.files("teletwin.scene") / "builtin" / f"{name}.yaml"))
    path = Path(name)
    if path.is_file():
        return path
    raise SceneError(
        f"scene {shown(name)} is neither a built-in scene {builtin_scene_names()} nor a file"
    )


def load_scene(name_or_path: str | Path) -> Scene:
    """Load a built-in scene by name, or a scene YAML file by path."""
    path = resolve_scene_path(name_or_path)
    return parse_scene(read_yaml(path), source=str(path))


def _parse_camera(name: str, raw: Any, where: str) -> Camera:
    raw = mapping(raw, where, "camera fields")
    check_keys(raw, _CAMERA_KEYS, where)
    intr = raw.get("intrinsics")
    if not isinstance(intr, Mapping):
        raise SceneError(f"{where}.intrinsics: required mapping with fx, fy, cx, cy, width, height")
    check_keys(intr, _INTRINSICS_KEYS, f"{where}.intrinsics")
    missing = [k for k in _INTRINSICS_KEYS if k not in intr]
    if missing:
        raise SceneError(f"{where}.intrinsics: missing {missing}")
    dist = vector(raw.get("distortion", [0.0] * 5), 5, f"{where}.distortion")
    try:
        intrinsics = Intrinsics(
            *(number(intr[k], f"{where}.intrinsics.{k}") for k in ("fx", "fy", "cx", "cy")),
            width=integer(intr["width"], f"{where}.intrinsics.width", positive=True),
            height=integer(intr["height"], f"{where}.intrinsics.height", positive=True),
            distortion=dist,
        )
        position = vector(raw.get("position"), 3, f"{where}.position")
        if "look_at" in raw:
            T = look_at(position, vector(raw["look_at"], 3, f"{where}.look_at"))
        elif "rpy" in raw:
            rpy = vector(raw["rpy"], 3, f"{where}.rpy")
            T = SE3.from_rotation_and_translation(SO3.from_rpy_radians(*rpy), position)
        else:
            raise SceneError(f"{where}: give look_at: [x, y, z] or rpy: [r, p, y]")
    except (CameraError, GeometryError) as exc:
        raise SceneError(f"{where}: {exc}") from exc
    return Camera(name, intrinsics, T)


def _parse_mesh(raw: Mapping[Any, Any], kind: str, where: str) -> MeshShape | None:
    """The ``shape:``/``dimensions:`` or ``vertices:``/``faces:`` of a mesh object."""
    keys = [k for k in ("shape", "dimensions", "vertices", "faces") if k in raw]
    if kind != "mesh":
        if keys:
            raise SceneError(f"{where}.{keys[0]}: only a mesh object (kind: mesh) takes {keys}")
        return None
    if "shape" in raw and ("vertices" in raw or "faces" in raw):
        raise SceneError(f"{where}: give shape: (and dimensions:) or vertices: and faces:")
    if "shape" in raw:
        shape = raw["shape"]
        if not isinstance(shape, str) or shape not in SHAPES:
            raise SceneError(f"{where}.shape: {shown(shape)} is not one of {sorted(SHAPES)}")
        dims_raw = mapping(raw.get("dimensions") or {}, f"{where}.dimensions", "sizes (m)")
        dims: dict[str, float] = {}
        for k, v in dims_raw.items():
            if not isinstance(k, str):
                raise SceneError(f"{where}.dimensions: key {shown(k)} must be a dimension name")
            dims[k] = number(v, f"{where}.dimensions.{k}", positive=True)
        try:
            return procedural_mesh(shape, dims)
        except SceneError as exc:
            raise SceneError(f"{where}.dimensions: {exc}") from None
    if "dimensions" in raw:
        raise SceneError(f"{where}.dimensions: only with shape: {sorted(SHAPES)}")
    if "vertices" not in raw or "faces" not in raw:
        raise SceneError(
            f"{where}: a mesh needs shape: {sorted(SHAPES)} or both vertices: and faces:"
        )
    verts, faces = raw["vertices"], raw["faces"]
    if not isinstance(verts, list) or not isinstance(faces, list):
        raise SceneError(f"{where}: vertices: and faces: must be lists of [x, y, z] / [i, j, k]")
    v = np.array([vector(p, 3, f"{where}.vertices[{i}]") for i, p in enumerate(verts)])
    f = [
        [integer(x, f"{where}.faces[{i}]") for x in (t if isinstance(t, list) else [t])]
        for i, t in enumerate(faces)
    ]
    if any(len(t) != 3 for t in f):
        raise SceneError(f"{where}.faces: each face is three vertex indices [i, j, k]")
    try:
        return MeshShape(v.reshape(-1, 3), np.array(f, dtype=np.int64).reshape(-1, 3))
    except SceneError as exc:
        raise SceneError(f"{where}: {exc}") from None


def parse_object(name: str, raw: Any, where: str) -> SceneObject:
    """One object's fields (the ``objects:`` schema above) → a :class:`SceneObject`.

    Raises:
        SceneError: naming ``where`` and the field.
    """
    raw = mapping(raw, where, "object fields")
    check_keys(raw, _OBJECT_KEYS, where)
    kind = raw.get("kind")
    if not isinstance(kind, str) or kind not in LOCAL_PARAMETERS:
        raise SceneError(f"{where}.kind: {shown(kind)} is not one of {sorted(LOCAL_PARAMETERS)}")
    locals_ = LOCAL_PARAMETERS[kind]
    values: dict[str, float] = {}
    pos = vector(raw.get("position", [0.0, 0.0, 0.0]), 3, f"{where}.position")
    values.update(zip(("position.x", "position.y", "position.z"), pos.tolist(), strict=True))
    if "roll" in locals_:
        if "rpy_deg" in raw and "rpy" in raw:
            raise SceneError(f"{where}: give rpy (rad) or rpy_deg, not both")
        if "rpy_deg" in raw:
            rpy = np.deg2rad(vector(raw["rpy_deg"], 3, f"{where}.rpy_deg"))
        else:
            rpy = vector(raw.get("rpy", [0.0, 0.0, 0.0]), 3, f"{where}.rpy")
        values.update(zip(("roll", "pitch", "yaw"), rpy.tolist(), strict=True))
    elif "rpy" in raw or "rpy_deg" in raw:
        raise SceneError(f"{where}: a {kind} has no orientation parameters (rpy)")
    if "size.x" in locals_:
        size = vector(raw.get("size"), 3, f"{where}.size")
        if np.any(size <= 0):
            raise SceneError(f"{where}.size: sizes must be > 0 m, got {size.tolist()}")
        values.update(zip(("size.x", "size.y", "size.z"), size.tolist(), strict=True))
    elif "size" in raw:
        raise SceneError(f"{where}.size: a {kind} has no size")
    for key in ("radius", "length"):
        if key in locals_:
            if key not in raw:
                raise SceneError(f"{where}.{key}: required for a {kind}")
            values[key] = number(raw[key], f"{where}.{key}", positive=True)
        elif key in raw:
            raise SceneError(f"{where}.{key}: a {kind} has no {key}")
    sigma = {k: DEFAULT_SIGMA[k] for k in locals_}
    raw_sigma = raw.get("sigma") or {}
    if not isinstance(raw_sigma, Mapping):
        raise SceneError(f"{where}.sigma: must map parameter names to sigma")
    for k, v in raw_sigma.items():
        if not isinstance(k, str) or k not in locals_:
            label = k[:40] if isinstance(k, str) else shown(k)
            raise SceneError(
                f"{where}.sigma.{label}: not a parameter of a {kind}; valid: {list(locals_)}"
            )
        sigma[k] = number(v, f"{where}.sigma.{k}", positive=True)
    colour = vector(raw.get("color", [0.6, 0.6, 0.6]), (3, 4), f"{where}.color")
    if np.any(colour < 0) or np.any(colour > 1):
        raise SceneError(f"{where}.color: expected 3 or 4 numbers in 0–1, got {colour.tolist()}")
    if np.allclose(colour[:3], _KEY_COLOUR):
        raise SceneError(f"{where}.color: pure blue (0, 0, 1) is the chroma key; pick another")
    rgba = (*colour.tolist(), 1.0) if colour.shape == (3,) else tuple(colour.tolist())
    parent, face = raw.get("parent"), raw.get("face")
    if kind == "button":
        if not isinstance(parent, str):
            raise SceneError(f"{where}.parent: a button needs the name of its box")
        if not isinstance(face, str) or face not in FACES:
            raise SceneError(f"{where}.face: expected one of {list(FACES)}, got {shown(face)}")
    elif parent is not None or face is not None:
        raise SceneError(f"{where}: only buttons take parent/face")
    default_range = {"lever": [0.0, np.deg2rad(70.0)], "button": [0.0, 0.006]}.get(kind, [0, 0])
    jr = vector(raw.get("joint_range", default_range), 2, f"{where}.joint_range")
    if kind in ("lever", "button") and not jr[0] < jr[1]:
        raise SceneError(f"{where}.joint_range: expected [lower, upper] with lower < upper")
    markers: tuple[Marker, ...] = ()
    if "markers" in raw:
        if kind not in _MARKER_KINDS:
            raise SceneError(
                f"{where}.markers: a {kind} has no flat face for markers; "
                f"markers go on a {' / '.join(_MARKER_KINDS)}"
            )
        size_xyz = np.array([values["size.x"], values["size.y"], values["size.z"]])
        markers = parse_markers(raw["markers"], f"{where}.markers", face_size_xyz=size_xyz)
    return SceneObject(
        name=name,
        kind=cast(Kind, kind),
        values=values,
        sigma=sigma,
        rgba=cast(tuple[float, float, float, float], rgba),
        mass_kg=number(raw.get("mass_kg", 1.0), f"{where}.mass_kg", positive=True),
        friction=number(raw.get("friction", 0.8), f"{where}.friction", positive=True),
        stiffness_n_per_m=number(
            raw.get("stiffness_n_per_m", 2.0e4), f"{where}.stiffness_n_per_m", positive=True
        ),
        parent=parent,
        face=face,
        joint_range=(float(jr[0]), float(jr[1])),
        fixed=boolean(raw.get("fixed", True), f"{where}.fixed"),
        markers=markers,
        mesh=_parse_mesh(raw, kind, where),
    )


def _mount_sigma(raw: Any, prefix: str, locals_: tuple[str, ...], where: str) -> dict[str, float]:
    """``sigma:`` of a camera or the robot → ``{"<prefix>.<local>": sigma}``."""
    if raw is None:
        return {}
    if not isinstance(raw, Mapping):
        raise SceneError(f"{where}: must map mount parameters to sigma; valid: {list(locals_)}")
    out: dict[str, float] = {}
    for k, v in raw.items():
        if not isinstance(k, str) or k not in locals_:
            label = k[:40] if isinstance(k, str) else shown(k)
            raise SceneError(f"{where}.{label}: not a mount parameter; valid: {list(locals_)}")
        out[f"{prefix}.{k}"] = number(v, f"{where}.{k}", positive=True)
    return out


def _check_unique_markers(
    objects: Mapping[str, SceneObject], robot_markers: tuple[Marker, ...], src: str
) -> None:
    """Refuse two markers with one id in one family: a detection must name one feature."""
    seen: dict[tuple[str, int], str] = {}
    owners = [(o.name, m) for o in objects.values() for m in o.markers]
    owners += [("robot", m) for m in robot_markers]
    for owner, m in owners:
        key = (m.family, m.marker_id)
        if key in seen:
            raise SceneError(
                f"{src}: {owner}.markers: {m.family} id {m.marker_id} is also on {seen[key]}; "
                "each marker id may appear once per family"
            )
        seen[key] = owner


def parse_scene(data: Mapping[str, Any], *, source: str = "<memory>") -> Scene:
    """Validate a parsed scene mapping.

    Raises:
        SceneError: naming ``source`` and the field, and what would be valid.
    """
    check_keys(data, _TOP_KEYS, f"{source}: top level")
    objects_raw = data.get("objects")
    if not isinstance(objects_raw, Mapping) or not objects_raw:
        raise SceneError(f"{source}: objects: required non-empty mapping of name → object")
    objects: dict[str, SceneObject] = {}
    for name, raw in objects_raw.items():
        if not isinstance(name, str) or not name.isidentifier():
            raise SceneError(f"{source}: objects: name {shown(name)} must be an identifier")
        if name in RESERVED_NAMES:
            raise SceneError(
                f"{source}: objects: {name!r} is reserved for the mount parameters "
                f"({CAMERA_PREFIX}.<name>.yaw, {ROBOT_BASE_PREFIX}.yaw); rename the object"
            )
        objects[name] = parse_object(name, raw, f"{source}: objects.{name}")
    for obj in objects.values():
        if obj.parent is not None:
            parent = objects.get(obj.parent)
            if parent is None or parent.kind != "box":
                boxes = [o.name for o in objects.values() if o.kind == "box"]
                raise SceneError(
                    f"{source}: objects.{obj.name}.parent: {shown(obj.parent)} is not a box; "
                    f"boxes: {closest_names(obj.parent, boxes) if boxes else []}"
                )
    cameras_raw = data.get("cameras") or {}
    if not isinstance(cameras_raw, Mapping):
        raise SceneError(f"{source}: cameras: must be a mapping of name → camera")
    cameras: dict[str, Camera] = {}
    mount_sigma: dict[str, float] = {}
    for n, raw in cameras_raw.items():
        if not isinstance(n, str) or not n.isidentifier():
            raise SceneError(f"{source}: cameras: name {shown(n)} must be an identifier")
        cameras[n] = _parse_camera(n, raw, f"{source}: cameras.{n}")
        mount_sigma |= _mount_sigma(
            raw.get("sigma"), f"{CAMERA_PREFIX}.{n}", CAMERA_LOCALS, f"{source}: cameras.{n}.sigma"
        )
    robot_raw = data.get("robot")
    robot = parse_robot(robot_raw, f"{source}: robot")
    if isinstance(robot_raw, Mapping):
        mount_sigma |= _mount_sigma(
            robot_raw.get("sigma"), ROBOT_BASE_PREFIX, ROBOT_BASE_LOCALS, f"{source}: robot.sigma"
        )
    _check_unique_markers(objects, robot.markers, source)
    name = text(data.get("name", Path(source).stem), f"{source}: name")
    if "description" in data:
        text(data["description"], f"{source}: description")
    return Scene(
        name=name,
        objects=objects,
        cameras=cameras,
        robot=robot,
        source=source,
        mount_sigma=mount_sigma,
    )
