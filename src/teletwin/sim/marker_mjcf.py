"""Fiducial markers in the MuJoCo site: each a thin textured plate on its object's face.

The texture is OpenCV's own marker image (``cv2.aruco.generateImageMarker``) with a white
quiet zone of one cell, handed to MuJoCo as an in-memory PNG asset (no files). The plate is
a mesh with explicit texture coordinates, so the marker image lands exactly on the scene's
corners: MuJoCo's texture row 0 is the top of the marker image, at the plate's +y edge.

The plate's material is matt (no specular highlight) and grey enough that white stays below
saturation under the site's lights: a clipped white would pull the black square's edges
inwards by a fraction of a pixel, which is a bias of the corners the calibration measures.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import cv2
import numpy as np

from teletwin.errors import SimError
from teletwin.scene import MARKER_STANDOFF_M, Marker, PlacedMarker

__all__ = ["MARKER_RGB", "add_markers", "marker_png", "marker_texture"]

MARKER_RGB = 0.9
"""Material grey of the plates: white renders at about 160 of 255 on a face lit by the
headlight alone (the side faces markers go on)."""
# Robot part (teletwin.scene.markers.ROBOT_LINKS) → body of teletwin.sim.robot_mjcf.
_ROBOT_BODY = {
    "pedestal": "base",
    "turret": "turret",
    "upper_arm": "upper_arm",
    "forearm": "forearm",
    "hand": "hand",
}
_PX_PER_CELL = 16
_MARGIN_CELLS = 1


def marker_texture(marker: Marker) -> np.ndarray:
    """(N, N) uint8 marker image with its white quiet zone, OpenCV's bits."""
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, marker.dictionary))
    cells = marker.bits + 2
    img = cv2.aruco.generateImageMarker(
        dictionary, marker.marker_id, cells * _PX_PER_CELL, borderBits=1
    )
    pad = _MARGIN_CELLS * _PX_PER_CELL
    return cv2.copyMakeBorder(img, pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=255)


def marker_png(marker: Marker) -> bytes:
    ok, buf = cv2.imencode(".png", cv2.cvtColor(marker_texture(marker), cv2.COLOR_GRAY2BGR))
    if not ok:  # pragma: no cover - encoding a small grey image does not fail
        raise SimError(f"could not encode the texture of marker {marker.marker_id}")
    return buf.tobytes()


def plate_half_m(marker: Marker) -> float:
    """Half side of the plate (marker plus quiet zone), m."""
    cells = marker.bits + 2
    return 0.5 * marker.size_m * (cells + 2 * _MARGIN_CELLS) / cells


def _f(*values: float) -> str:
    return " ".join(f"{v:.9g}" for v in values)


def _plate_mesh(name: str, half: float) -> ET.Element:
    t = MARKER_STANDOFF_M
    corners = [(-half, half), (half, half), (half, -half), (-half, -half)]
    vertex = [(x, y, 0.0) for x, y in corners] + [(x, y, -t) for x, y in corners]
    uv = [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)] * 2
    faces = [
        (0, 3, 2), (0, 2, 1),  # printed face, normal +z (counter-clockwise seen from +z)
        (4, 5, 6), (4, 6, 7),  # back
        (0, 1, 5), (0, 5, 4), (1, 2, 6), (1, 6, 5),
        (2, 3, 7), (2, 7, 6), (3, 0, 4), (3, 4, 7),
    ]  # fmt: skip
    return ET.Element(
        "mesh",
        name=name,
        vertex=_f(*(c for v in vertex for c in v)),
        texcoord=_f(*(c for p in uv for c in p)),
        face=" ".join(str(i) for f in faces for i in f),
    )


def add_markers(
    root: ET.Element, markers: list[PlacedMarker], *, robot_prefix: str
) -> dict[str, bytes]:
    """Add a textured plate for each marker to its body; return the PNG assets by file name.

    Args:
        root: the ``<mujoco>`` element (an ``<asset>`` section is added); its bodies are
            named after the objects, the robot's ``<robot_prefix><link>``.
        markers: the scene's placed markers.
        robot_prefix: the robot bodies' name prefix (``robot/``).
    """
    if not markers:
        return {}
    bodies = {b.get("name"): b for b in root.iter("body")}
    asset = ET.SubElement(root, "asset")
    assets: dict[str, bytes] = {}
    meshes: set[str] = set()
    grey = _f(MARKER_RGB, MARKER_RGB, MARKER_RGB, 1.0)
    for pm in markers:
        m = pm.marker
        tag = f"marker_{m.family}_{m.marker_id}"
        file = f"{tag}.png"
        assets[file] = marker_png(m)
        ET.SubElement(asset, "texture", name=tag, type="2d", file=file)
        ET.SubElement(
            asset, "material", name=tag, texture=tag, rgba=grey, specular="0", shininess="0",
            reflectance="0",
        )  # fmt: skip
        half = plate_half_m(m)
        mesh = f"marker_plate_{half:.6f}".replace(".", "_")
        if mesh not in meshes:
            asset.append(_plate_mesh(mesh, half))
            meshes.add(mesh)
        name = pm.body if pm.object != "robot" else f"{robot_prefix}{_ROBOT_BODY[pm.body]}"
        body = bodies.get(name)
        if body is None or pm.T_body_marker is None:
            raise SimError(f"marker {m.marker_id} of {pm.object}: no body {name!r} to carry it")
        v = pm.T_body_marker.wxyz_xyz
        ET.SubElement(
            body, "geom", name=tag, type="mesh", mesh=mesh, material=tag, contype="0",
            conaffinity="0", mass="0", pos=_f(*v[4:]), quat=_f(*v[:4]),
        )  # fmt: skip
    return assets
