"""Geometry of the primitives: solids, feature points, edges and joints in the world frame.

Each object kind expands to solid :class:`Geom` parts (what the simulator compiles and the
virtual image draws), named :class:`Feature` points (what an operator clicks and the
calibration measures) and :class:`Edge` segments (the wireframe). Features and edges carry
the outward normals of the faces they bound, so visibility for convex primitives is a dot
product: a feature or edge is seen when any adjacent face faces the camera.

Conventions (object frame): a box is centred at its origin with full extents ``size``; a
cylinder's axis is local z, centred; the lever's base is a box, its hinge is on the base's
+x face with axis local y, and its handle points along local +z at angle 0 and tips towards
+x as the angle grows; a button is a short cylinder on a face of its parent box, axis along
the face normal; a fan is a housing box with its rotor axis along local x; a mesh is its
:class:`~teletwin.scene.mesh_shape.MeshShape` in the object frame (feature: its centroid;
edges: its sharp edges).
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import numpy.typing as npt

from teletwin.geometry import SE3, SO3
from teletwin.scene.faces import face_rotation
from teletwin.scene.markers import Marker, corner_feature_name, marker_corners_local
from teletwin.scene.mesh_shape import MeshShape

__all__ = [
    "Edge",
    "Feature",
    "Geom",
    "Joint",
    "PlacedMarker",
    "box_corner_name",
    "expand_object",
    "face_rotation",
    "marker_features",
    "pose_from_values",
]

FloatArray = npt.NDArray[np.float64]
Shape = Literal["box", "cylinder", "sphere", "mesh"]

_NO_NORMALS = np.zeros((0, 3))
_RIM_ANGLES_DEG = (0, 90, 180, 270)
_RIM_SEGMENTS = 24


@dataclass(frozen=True)
class Geom:
    """A solid part. ``size``: box full extents; cylinder (radius, radius, length); sphere r;
    mesh the full extents of its vertices' bounding box (object frame). ``mesh``: the
    triangles of a mesh part in its geom frame (None for the other shapes)."""

    name: str
    object: str
    part: str
    shape: Shape
    T_world_geom: SE3
    size: tuple[float, float, float]
    rgba: tuple[float, float, float, float]
    mesh: MeshShape | None = None


@dataclass(frozen=True)
class Feature:
    """A named point ``<object>.<feature>`` in the world frame, metres."""

    name: str
    object: str
    p_world: FloatArray
    normals_world: FloatArray = field(default_factory=lambda: _NO_NORMALS)


@dataclass(frozen=True)
class Edge:
    """A wireframe segment from ``a_world`` to ``b_world`` (metres)."""

    object: str
    a_world: FloatArray
    b_world: FloatArray
    normals_world: FloatArray = field(default_factory=lambda: _NO_NORMALS)


@dataclass(frozen=True)
class Joint:
    """A movable part: its joint frame's z axis is the hinge axis or the slide direction."""

    object: str
    part: str
    kind: Literal["hinge", "slide"]
    T_world_joint: SE3
    range: tuple[float, float]


@dataclass(frozen=True)
class PlacedMarker:
    """A fiducial marker of ``object`` and the pose of its printed plane in the world.

    ``body`` names the solid it is fixed to (the object; ``pedestal`` or a link for the
    robot) and ``T_body_marker`` is its pose there, what the simulator attaches.
    """

    object: str
    marker: Marker
    T_world_marker: SE3
    body: str = ""
    T_body_marker: SE3 | None = None


@dataclass(frozen=True)
class Expanded:
    geoms: list[Geom]
    features: list[Feature]
    edges: list[Edge]
    joints: list[Joint]
    markers: list[PlacedMarker] = field(default_factory=list)


def box_corner_name(signs: tuple[int, int, int]) -> str:
    """``(+1, +1, -1)`` → ``"corner_pxpymz"``."""
    return "corner_" + "".join(
        ("p" if s > 0 else "m") + a for s, a in zip(signs, "xyz", strict=True)
    )


def _box_parts(
    obj: str, prefix: str, T_world_box: SE3, size: FloatArray
) -> tuple[list[Feature], list[Edge]]:
    half = 0.5 * size
    R = T_world_box.rotation().as_matrix()
    features: list[Feature] = []
    corners: dict[tuple[int, int, int], FloatArray] = {}
    for sx, sy, sz in itertools.product((1, -1), repeat=3):
        signs = (sx, sy, sz)
        p = T_world_box.apply(np.array(signs) * half)
        corners[signs] = p
        normals = np.stack([R[:, i] * signs[i] for i in range(3)])
        features.append(Feature(f"{obj}.{prefix}{box_corner_name(signs)}", obj, p, normals))
    edges: list[Edge] = []
    for axis in range(3):
        others = [i for i in range(3) if i != axis]
        for s1, s2 in itertools.product((1, -1), repeat=2):
            a = [0, 0, 0]
            a[others[0]], a[others[1]] = s1, s2
            lo, hi = list(a), list(a)
            lo[axis], hi[axis] = -1, 1
            normals = np.stack([R[:, others[0]] * s1, R[:, others[1]] * s2])
            edges.append(Edge(obj, corners[tuple(lo)], corners[tuple(hi)], normals))  # type: ignore[index]
    return features, edges


def _cylinder_parts(
    obj: str, prefix: str, T_world_cyl: SE3, radius: float, length: float
) -> tuple[list[Feature], list[Edge]]:
    R = T_world_cyl.rotation().as_matrix()
    axis = R[:, 2]
    features: list[Feature] = []
    edges: list[Edge] = []
    for end, sign in (("top", 1.0), ("bottom", -1.0)):
        centre = T_world_cyl.apply(np.array([0.0, 0.0, sign * 0.5 * length]))
        cap_n = sign * axis
        features.append(Feature(f"{obj}.{prefix}{end}_center", obj, centre, cap_n[None]))
        for deg in _RIM_ANGLES_DEG:
            a = np.deg2rad(deg)
            radial = R[:, 0] * np.cos(a) + R[:, 1] * np.sin(a)
            p = centre + radius * radial
            features.append(
                Feature(f"{obj}.{prefix}{end}_rim_{deg}", obj, p, np.stack([cap_n, radial]))
            )
        angles = np.linspace(0.0, 2 * np.pi, _RIM_SEGMENTS + 1)
        for a0, a1 in itertools.pairwise(angles):
            r0 = R[:, 0] * np.cos(a0) + R[:, 1] * np.sin(a0)
            r1 = R[:, 0] * np.cos(a1) + R[:, 1] * np.sin(a1)
            mid = R[:, 0] * np.cos(0.5 * (a0 + a1)) + R[:, 1] * np.sin(0.5 * (a0 + a1))
            edges.append(
                Edge(obj, centre + radius * r0, centre + radius * r1, np.stack([cap_n, mid]))
            )
    return features, edges


def marker_features(
    obj: str,
    markers: Sequence[Marker],
    T_world_frame: SE3 | Mapping[str, SE3],
    size_xyz: FloatArray | None = None,
) -> tuple[list[Feature], list[PlacedMarker]]:
    """The corner features and placed planes of ``obj``'s markers (world frame).

    Args:
        T_world_frame: the pose of the box part (objects), or robot link name → its pose
            (robot markers, see :data:`teletwin.scene.markers.ROBOT_LINKS`).
        size_xyz: (3,) the box part's full extents (objects; None on the robot).
    """
    features: list[Feature] = []
    placed: list[PlacedMarker] = []
    for m in markers:
        frame = T_world_frame if isinstance(T_world_frame, SE3) else T_world_frame[m.link]
        T_frame_marker = m.pose(size_xyz)
        T = frame @ T_frame_marker
        normal = T.rotation().as_matrix()[:, 2][None]
        corners = frame.apply(marker_corners_local(m, size_xyz))
        for k, p in enumerate(corners):
            features.append(Feature(corner_feature_name(obj, m.marker_id, k), obj, p, normal))
        body = obj if isinstance(T_world_frame, SE3) else m.link
        placed.append(PlacedMarker(obj, m, T, body, T_frame_marker))
    return features, placed


def pose_from_values(values: Mapping[str, float]) -> SE3:
    rot = SO3.from_rpy_radians(
        values.get("roll", 0.0), values.get("pitch", 0.0), values.get("yaw", 0.0)
    )
    p = np.array([values["position.x"], values["position.y"], values["position.z"]])
    return SE3.from_rotation_and_translation(rot, p)


def _size(values: Mapping[str, float]) -> FloatArray:
    return np.array([values["size.x"], values["size.y"], values["size.z"]])


def expand_object(
    name: str,
    kind: str,
    values: Mapping[str, float],
    *,
    rgba: tuple[float, float, float, float],
    T_world_parent: SE3 | None = None,
    face: str | None = None,
    joint_rad: float = 0.0,
    joint_range: tuple[float, float] = (0.0, 0.0),
    markers: Sequence[Marker] = (),
    mesh: MeshShape | None = None,
) -> Expanded:
    """Expand one object into geoms, features, edges and joints (world frame).

    Args:
        values: local parameter name → value (m, rad), complete for the kind.
        T_world_parent: the parent box pose (buttons only).
        face: the parent's face the button sits on (``"+x"`` … ``"-z"``).
        joint_rad: the lever's handle angle (radians) for drawing.
        markers: fiducials on the box part (box, lever base, fan housing); their corners
            are features ``<name>.marker_<id>.corner_<k>``.
        mesh: the solid of a ``mesh`` object (object frame).
    """
    geoms: list[Geom] = []
    features: list[Feature] = []
    edges: list[Edge] = []
    joints: list[Joint] = []
    if kind == "button":
        assert T_world_parent is not None and face is not None
        T = T_world_parent @ SE3.from_rotation_and_translation(
            face_rotation(face),
            np.array([values["position.x"], values["position.y"], values["position.z"]]),
        )
    else:
        T = pose_from_values(values)

    if kind == "box":
        size = _size(values)
        geoms.append(Geom(name, name, "body", "box", T, tuple(size), rgba))  # type: ignore[arg-type]
        f, e = _box_parts(name, "", T, size)
        features += f
        edges += e
    elif kind == "cylinder":
        r, length = values["radius"], values["length"]
        geoms.append(Geom(name, name, "body", "cylinder", T, (r, r, length), rgba))
        f, e = _cylinder_parts(name, "", T, r, length)
        features += f
        edges += e
    elif kind == "sphere":
        r = values["radius"]
        geoms.append(Geom(name, name, "body", "sphere", T, (r, r, r), rgba))
        features.append(Feature(f"{name}.center", name, T.translation().copy()))
    elif kind == "lever":
        size = _size(values)
        length, r = values["length"], values["radius"]
        geoms.append(Geom(f"{name}.base", name, "base", "box", T, tuple(size), rgba))  # type: ignore[arg-type]
        f, e = _box_parts(name, "base_", T, size)
        features += f
        edges += e
        # Hinge just in front of the base's +x face, axis local y.
        T_obj_hinge = SE3.from_rotation_and_translation(
            SO3.from_x_radians(-np.pi / 2), np.array([0.5 * size[0] + r, 0.0, 0.0])
        )
        joints.append(Joint(name, "handle", "hinge", T @ T_obj_hinge, joint_range))
        direction = SO3.from_y_radians(joint_rad).apply(np.array([0.0, 0.0, 1.0]))
        root_obj = T_obj_hinge.translation()
        tip_obj = root_obj + length * direction
        T_obj_handle = SE3.from_rotation_and_translation(
            SO3.from_y_radians(joint_rad), 0.5 * (root_obj + tip_obj)
        )
        T_world_handle = T @ T_obj_handle
        geoms.append(
            Geom(f"{name}.handle", name, "handle", "cylinder", T_world_handle, (r, r, length), rgba)
        )
        root, tip = T.apply(root_obj), T.apply(tip_obj)
        features.append(Feature(f"{name}.handle_root", name, root))
        features.append(Feature(f"{name}.handle_tip", name, tip))
        edges.append(Edge(name, root, tip))
    elif kind == "button":
        r, length = values["radius"], values["length"]
        T_cyl = T @ SE3.from_translation(np.array([0.0, 0.0, 0.5 * length]))
        geoms.append(Geom(name, name, "cap", "cylinder", T_cyl, (r, r, length), rgba))
        f, e = _cylinder_parts(name, "", T_cyl, r, length)
        features += [ft for ft in f if "bottom" not in ft.name and "top_center" not in ft.name]
        features.append(
            Feature(f"{name}.center", name, T_cyl.apply(np.array([0, 0, 0.5 * length])))
        )
        edges += e
        joints.append(Joint(name, "cap", "slide", T, joint_range))
    elif kind == "fan":
        size = _size(values)
        r = values["radius"]
        geoms.append(Geom(f"{name}.housing", name, "housing", "box", T, tuple(size), rgba))  # type: ignore[arg-type]
        f, e = _box_parts(name, "housing_", T, size)
        features += f
        edges += e
        # Rotor disc in front of the housing's -x face (facing into the room), axis local x.
        T_obj_rotor = SE3.from_rotation_and_translation(
            SO3.from_y_radians(np.pi / 2), np.array([-0.5 * size[0] - 0.01, 0.0, 0.0])
        )
        T_rotor = T @ T_obj_rotor
        dark = (0.25 * rgba[0], 0.25 * rgba[1], 0.25 * rgba[2], rgba[3])
        geoms.append(Geom(f"{name}.rotor", name, "rotor", "cylinder", T_rotor, (r, r, 0.01), dark))
        f, e = _cylinder_parts(name, "rotor_", T_rotor, r, 0.01)
        features += [ft for ft in f if "_bottom_" not in ft.name and "bottom_center" not in ft.name]
        edges += e
        joints.append(Joint(name, "rotor", "hinge", T_rotor, (-np.inf, np.inf)))
    elif kind == "mesh":
        assert mesh is not None  # SceneObject refuses a mesh object without one
        geoms.append(Geom(name, name, "body", "mesh", T, mesh.extent_m, rgba, mesh))
        features.append(Feature(f"{name}.centroid", name, T.apply(mesh.centroid_m)))
        idx, normals = mesh.sharp_edges()
        p = T.apply(mesh.vertices_m)
        n_world = normals @ T.rotation().as_matrix().T
        edges += [
            Edge(name, p[a], p[b], n) for (a, b), n in zip(idx.tolist(), n_world, strict=True)
        ]
    else:  # pragma: no cover - kinds are validated by the loader
        raise AssertionError(kind)
    placed: list[PlacedMarker] = []
    if markers:
        assert kind in ("box", "lever", "fan"), kind  # the loader refuses markers elsewhere
        f, placed = marker_features(name, markers, T, _size(values))
        features += f
    return Expanded(geoms, features, edges, joints, placed)
