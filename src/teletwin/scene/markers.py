"""Fiducial markers (ArUco / AprilTag) carried by scene objects and the robot base.

A marker is a square of side ``size_m`` (the outer edge of its black border, OpenCV's
``markerLength``) lying on a face of an object's box part (a box, a lever's base, a fan's
housing) at ``offset`` from the face centre, or — on the robot — at a pose in the base frame.
Its four corners are scene features ``<object>.marker_<id>.corner_<k>`` in OpenCV's corner
order (top-left, top-right, bottom-right, bottom-left of the marker image), so they depend
on the object's named parameters like any other feature and calibrate like clicked points.

Face frame (:func:`teletwin.scene.primitives.face_rotation`): z is the outward normal; seen
from outside, x points right and y up, and the marker image's rows run down −y. The printed
marker stands :data:`MARKER_STANDOFF_M` proud of the face (a thin plate), where its corners are.
On the robot, a marker rides on the pedestal or on a link; a link's markers are where
the scene's joint angles (:attr:`teletwin.scene.Scene.robot_q_rad`, the site's measured
ones) put them — the robot's own visible links at known joint angles as a target.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from teletwin.errors import SceneError
from teletwin.geometry import SE3, SO3
from teletwin.scene.faces import FACES, face_axis, face_rotation
from teletwin.scene.fields import check_keys, integer, mapping, number, shown, text, vector

__all__ = [
    "FAMILIES",
    "MARKER_STANDOFF_M",
    "ROBOT_LINKS",
    "Marker",
    "corner_feature_name",
    "marker_corners_local",
    "parse_markers",
]

FloatArray = npt.NDArray[np.float64]

MARKER_STANDOFF_M = 0.0005
"""Thickness of a marker plate: its printed face is this far outside the object's face, m."""

# family → (OpenCV predefined dictionary name, data bits per side, number of ids).
FAMILIES: dict[str, tuple[str, int, int]] = {
    **{
        f"DICT_{b}X{b}_{n}": (f"DICT_{b}X{b}_{n}", b, n)
        for b in (4, 5, 6, 7)
        for n in (50, 100, 250, 1000)
    },
    "DICT_ARUCO_ORIGINAL": ("DICT_ARUCO_ORIGINAL", 5, 1024),
    "apriltag_16h5": ("DICT_APRILTAG_16h5", 4, 30),
    "apriltag_25h9": ("DICT_APRILTAG_25h9", 5, 35),
    "apriltag_36h10": ("DICT_APRILTAG_36h10", 6, 2320),
    "apriltag_36h11": ("DICT_APRILTAG_36h11", 6, 587),
}

_OBJECT_KEYS = ("id", "family", "size_m", "face", "offset")
_ROBOT_KEYS = ("id", "family", "size_m", "link", "position", "rpy_deg")
ROBOT_LINKS = ("pedestal", "turret", "upper_arm", "forearm", "hand")
"""Robot parts a marker can ride on: the fixed pedestal (the base frame), and the links of
:func:`teletwin.scene.forward_kinematics` — its frames 0–3 (the turret turns with q0)."""
# Corner k in the marker plane (x right, y up), in units of size_m: OpenCV's order.
_CORNERS = np.array([[-0.5, 0.5], [0.5, 0.5], [0.5, -0.5], [-0.5, -0.5]])


@dataclass(frozen=True)
class Marker:
    """One fiducial marker.

    Attributes:
        marker_id: the id within its family.
        family: a key of :data:`FAMILIES` (``apriltag_36h11``, ``DICT_4X4_50`` …).
        size_m: side of the black square, m.
        face: the box face it lies on (objects), None on the robot base.
        offset_m: (2,) centre on the face, in the face frame (x right, y up), m.
        T_frame_marker: the marker plane's pose in its robot link's frame (robot markers);
            for object markers it follows from ``face`` and the box size, see :meth:`pose`.
        link: the robot part it rides on (:data:`ROBOT_LINKS`), robot markers only.
    """

    marker_id: int
    family: str
    size_m: float
    face: str | None = None
    offset_m: tuple[float, float] = (0.0, 0.0)
    T_frame_marker: SE3 | None = None
    link: str = "pedestal"

    @property
    def dictionary(self) -> str:
        """OpenCV's predefined dictionary name (``cv2.aruco.<name>``)."""
        return FAMILIES[self.family][0]

    @property
    def bits(self) -> int:
        """Data cells per side (the image has ``bits + 2`` cells with the black border)."""
        return FAMILIES[self.family][1]

    def pose(self, size_xyz: FloatArray | None = None) -> SE3:
        """The printed marker plane's pose (z out of it) in its frame object's frame.

        Args:
            size_xyz: (3,) full extents of the box part it lies on (object markers).
        """
        if self.T_frame_marker is not None:
            return self.T_frame_marker
        assert self.face is not None and size_xyz is not None
        axis, sign = face_axis(self.face)
        R = face_rotation(self.face)
        centre = np.zeros(3)
        centre[axis] = sign * (0.5 * float(size_xyz[axis]) + MARKER_STANDOFF_M)
        centre += R.apply(np.array([self.offset_m[0], self.offset_m[1], 0.0]))
        return SE3.from_rotation_and_translation(R, centre)


def corner_feature_name(obj: str, marker_id: int, k: int) -> str:
    """``("lever", 7, 0)`` → ``"lever.marker_7.corner_0"``."""
    return f"{obj}.marker_{marker_id}.corner_{k}"


def marker_corners_local(marker: Marker, size_xyz: FloatArray | None = None) -> FloatArray:
    """(4, 3) the corners in the frame object's frame, OpenCV order, metres."""
    plane = np.zeros((4, 3))
    plane[:, :2] = _CORNERS * marker.size_m
    return marker.pose(size_xyz).apply(plane)


def _family(raw: Any, where: str) -> str:
    name = text(raw, where)
    if name not in FAMILIES:
        raise SceneError(f"{where}: unknown marker family {shown(name)}; valid: {list(FAMILIES)}")
    return name


def _common(raw: Mapping[Any, Any], where: str) -> tuple[int, str, float]:
    missing = [k for k in ("id", "family", "size_m") if k not in raw]
    if missing:
        raise SceneError(f"{where}: missing {missing}")
    family = _family(raw["family"], f"{where}.family")
    marker_id = integer(raw["id"], f"{where}.id")
    n_ids = FAMILIES[family][2]
    if not 0 <= marker_id < n_ids:
        raise SceneError(f"{where}.id: {marker_id} is not in {family}, whose ids are 0–{n_ids - 1}")
    size = number(raw["size_m"], f"{where}.size_m", positive=True)
    return marker_id, family, size


def parse_markers(
    raw: Any,
    where: str,
    *,
    on_robot: bool = False,
    face_size_xyz: FloatArray | None = None,
) -> tuple[Marker, ...]:
    """Validate a ``markers:`` list.

    Args:
        on_robot: robot markers take ``link`` and ``position`` + ``rpy_deg`` in that link's
            frame instead of ``face`` + ``offset``.
        face_size_xyz: (3,) the box part's extents, to refuse a marker that overhangs its face.

    Raises:
        SceneError: naming ``where`` (file and field) and what would be valid.
    """
    if raw is None:
        return ()
    if isinstance(raw, str | bytes) or not isinstance(raw, Sequence):
        raise SceneError(f"{where}: expected a list of markers, got {shown(raw)}")
    out: list[Marker] = []
    for i, item in enumerate(raw):
        at = f"{where}[{i}]"
        m = mapping(item, at, "marker fields")
        check_keys(m, _ROBOT_KEYS if on_robot else _OBJECT_KEYS, at)
        marker_id, family, size = _common(m, at)
        if on_robot:
            p = vector(m.get("position", [0.0, 0.0, 0.0]), 3, f"{at}.position")
            rpy = np.deg2rad(vector(m.get("rpy_deg", [0.0, 0.0, 0.0]), 3, f"{at}.rpy_deg"))
            T = SE3.from_rotation_and_translation(SO3.from_rpy_radians(*rpy), p)
            link = m.get("link", "pedestal")
            if not isinstance(link, str) or link not in ROBOT_LINKS:
                raise SceneError(
                    f"{at}.link: expected one of {list(ROBOT_LINKS)}, got {shown(link)}"
                )
            out.append(Marker(marker_id, family, size, T_frame_marker=T, link=link))
            continue
        face = m.get("face")
        if not isinstance(face, str) or face not in FACES:
            raise SceneError(f"{at}.face: expected one of {list(FACES)}, got {shown(face)}")
        off = vector(m.get("offset", [0.0, 0.0]), 2, f"{at}.offset")
        marker = Marker(marker_id, family, size, face, (float(off[0]), float(off[1])))
        if face_size_xyz is not None:
            _check_fits(marker, face_size_xyz, at)
        out.append(marker)
    return tuple(out)


def _check_fits(marker: Marker, size_xyz: FloatArray, where: str) -> None:
    axis, _ = face_axis(marker.face or "+x")
    corners = marker_corners_local(marker, size_xyz)
    others = [a for a in range(3) if a != axis]
    half = 0.5 * size_xyz[others] + 1e-9
    if np.any(np.abs(corners[:, others]) > half):
        raise SceneError(
            f"{where}: a {marker.size_m:g} m marker at offset {list(marker.offset_m)} overhangs "
            f"the {marker.face} face ({size_xyz[others[0]]:g} × {size_xyz[others[1]]:g} m); "
            "make it smaller or move it towards the centre"
        )
