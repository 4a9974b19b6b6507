"""Wireframe overlay of the scene on an image (Oyama Fig. 9, 12): anti-aliased, one colour
per object, hidden edges of convex primitives removed, silhouettes of cylinders and of
``mesh`` solids (their edges between a face turned to the camera and one turned away) drawn.

Segments are subdivided before projection so lens distortion bends them as it bends the
real image.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence

import cv2
import numpy as np
import numpy.typing as npt

from teletwin.camera import Camera
from teletwin.errors import RenderError
from teletwin.render.mesh import ray_mesh_entry
from teletwin.scene import Geom, Scene, edge_faces_camera

__all__ = ["PALETTE", "draw_wireframe", "silhouettes", "visible_segments"]

FloatArray = npt.NDArray[np.float64]
_SELF_TOL_M = 1e-3  # a surface this close to the point is the point's own

PALETTE: tuple[tuple[int, int, int], ...] = (
    (255, 214, 0),
    (0, 230, 118),
    (255, 112, 67),
    (64, 196, 255),
    (234, 128, 252),
    (255, 255, 255),
    (255, 171, 64),
    (178, 255, 89),
)


def silhouettes(
    geoms: Iterable[Geom], c_world: FloatArray
) -> list[tuple[str, FloatArray, FloatArray]]:
    """The two generator lines of each cylinder where its side turns away from the camera,
    and the contour edges of each mesh solid."""
    out: list[tuple[str, FloatArray, FloatArray]] = []
    for g in geoms:
        if g.shape == "mesh":
            out += _mesh_contour(g, c_world)
            continue
        if g.shape != "cylinder":
            continue
        R = g.T_world_geom.rotation().as_matrix()
        centre = g.T_world_geom.translation()
        axis = R[:, 2]
        d = c_world - centre
        d_perp = d - axis * (d @ axis)
        dist = np.linalg.norm(d_perp)
        r = g.size[0]
        if dist <= r:
            continue
        base = np.arctan2(d_perp @ R[:, 1], d_perp @ R[:, 0])
        half = np.arccos(r / dist)
        for a in (base + half, base - half):
            radial = R[:, 0] * np.cos(a) + R[:, 1] * np.sin(a)
            p = centre + r * radial
            out.append((g.object, p - 0.5 * g.size[2] * axis, p + 0.5 * g.size[2] * axis))
    return out


def _mesh_contour(g: Geom, c_world: FloatArray) -> list[tuple[str, FloatArray, FloatArray]]:
    """Edges of a mesh solid whose two faces lie on opposite sides as seen from ``c_world``
    (a boundary edge of an open surface counts when its face is seen)."""
    assert g.mesh is not None
    c_obj = g.T_world_geom.inverse().apply(c_world)
    v, f = g.mesh.vertices_m, g.mesh.faces
    front = np.einsum("ij,ij->i", g.mesh.face_normals, c_obj - v[f[:, 0]]) > 0
    edges, pair = g.mesh.edge_faces
    fa, fb = front[pair[:, 0]], front[pair[:, 1]]
    contour = (fa != fb) | ((pair[:, 0] == pair[:, 1]) & fa)
    p = g.T_world_geom.apply(v)
    return [(g.object, p[a], p[b]) for a, b in edges[contour].tolist()]


def visible_segments(
    scene: Scene, camera: Camera, *, hidden: bool = True
) -> list[tuple[str, FloatArray, FloatArray]]:
    """(object, a_world, b_world) for every edge to draw from this camera."""
    c = camera.position_world
    segs = [
        (e.object, e.a_world, e.b_world)
        for e in scene.edges()
        if not hidden or edge_faces_camera(c, e)
    ]
    segs += silhouettes(scene.geoms(), c)
    meshes = [g for g in scene.geoms() if g.shape == "mesh"]
    if hidden and meshes:
        # A mesh solid is not convex: its own faces (a mug's body) hide some of its edges
        # (the handle behind it). Drop a mesh object's segment whose midpoint a mesh hides.
        names = {g.object for g in meshes}
        rows = np.array([i for i, s in enumerate(segs) if s[0] in names], dtype=np.int64)
        mids = np.array([0.5 * (segs[i][1] + segs[i][2]) for i in rows]).reshape(-1, 3)
        drop = set(rows[_behind_meshes(meshes, c, mids)].tolist())
        segs = [s for i, s in enumerate(segs) if i not in drop]
    return segs


def _behind_meshes(
    meshes: Sequence[Geom], c_world: FloatArray, p_world: FloatArray
) -> npt.NDArray[np.bool_]:
    """(N,) whether a mesh solid lies between ``c_world`` and each point, 1 mm short of it."""
    v = p_world - c_world
    dist = np.linalg.norm(v, axis=1)
    dirs = v / np.maximum(dist, 1e-12)[:, None]
    hidden = np.zeros(len(p_world), dtype=bool)
    for g in meshes:
        R = g.T_world_geom.rotation().as_matrix()
        o = np.broadcast_to((c_world - g.T_world_geom.translation()) @ R, dirs.shape)
        hidden |= ray_mesh_entry(np.ascontiguousarray(o), dirs @ R, g) < dist - _SELF_TOL_M
    return hidden


def draw_wireframe(
    image: npt.NDArray[np.uint8],
    scene: Scene,
    camera: Camera,
    *,
    colors: Mapping[str, Sequence[int]] | Sequence[int] | None = None,
    thickness: int = 1,
    hidden: bool = True,
    subdivisions: int = 8,
) -> npt.NDArray[np.uint8]:
    """A copy of ``image`` (H, W, 3) uint8 with the scene's wireframe drawn on it.

    Args:
        colors: one RGB for all, a mapping object → RGB, or None for the palette by object.
        hidden: remove edges whose adjacent faces all face away (convex primitives).

    Raises:
        RenderError: the image does not match the camera's size.
    """
    intr = camera.intrinsics
    if image.shape[:2] != (intr.height, intr.width) or image.ndim != 3:
        raise RenderError(
            f"image is {image.shape}, camera {camera.name!r} is {intr.width}x{intr.height}x3"
        )
    out = np.ascontiguousarray(image.copy())
    names = list(scene.objects)
    t = np.linspace(0.0, 1.0, subdivisions + 1)[:, None]
    for obj, a, b in visible_segments(scene, camera, hidden=hidden):
        if colors is None:
            colour = PALETTE[names.index(obj) % len(PALETTE)] if obj in names else PALETTE[0]
        elif isinstance(colors, Mapping):
            colour = tuple(colors.get(obj, PALETTE[0]))
        else:
            colour = tuple(colors)
        pts = a + t * (b - a)
        p_cam = camera.to_camera(pts)
        if np.any(p_cam[:, 2] <= camera.near_m):
            continue
        uv = intr.project_camera(p_cam)
        if np.any(np.abs(uv) > 1e5):
            continue
        poly = np.round(uv * 16).astype(np.int32)
        cv2.polylines(out, [poly], False, tuple(int(x) for x in colour), thickness, cv2.LINE_AA, 4)
    return out
