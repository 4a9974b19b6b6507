"""The virtual image: the scene drawn from a camera, flat-shaded, on the chroma-key colour.

A small painter's-algorithm rasteriser (OpenCV polygon fill) — enough for the convex
primitives of a scene model and independent of any GL context, so the master can draw its
twin anywhere. Back faces are culled — with outward normals taken from the solid's centre
for the convex primitives, from the winding for a ``mesh`` solid (a mug's inside faces
point inwards) — and the rest drawn far to near. Pure blue (0, 0, 255) is the chroma key
(Oyama §3.3); no shaded surface is ever drawn in that exact colour.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np
import numpy.typing as npt

from teletwin.camera import Camera
from teletwin.render.mesh import Mesh, scene_meshes
from teletwin.scene import Scene

__all__ = ["KEY_RGB", "render_virtual"]

KEY_RGB = (0, 0, 255)
_LIGHT_AMBIENT = 0.35


def _shade(rgba: tuple[float, float, float, float], lambert: float) -> tuple[int, int, int]:
    k = _LIGHT_AMBIENT + (1.0 - _LIGHT_AMBIENT) * max(0.0, lambert)
    rgb = tuple(round(255 * min(1.0, c * k)) for c in rgba[:3])
    if rgb == KEY_RGB:  # keep the key colour for the key only
        rgb = (0, 0, 254)
    return rgb  # type: ignore[return-value]


def render_virtual(
    scene: Scene,
    camera: Camera,
    *,
    background: Sequence[int] = KEY_RGB,
    meshes: list[Mesh] | None = None,
) -> npt.NDArray[np.uint8]:
    """(H, W, 3) uint8 RGB: the scene seen by ``camera``, background = chroma key."""
    intr = camera.intrinsics
    image = np.empty((intr.height, intr.width, 3), dtype=np.uint8)
    image[:] = np.asarray(background, dtype=np.uint8)
    c_world = camera.position_world
    view_dir = camera.optical_axis_world
    polys: list[tuple[float, float, npt.NDArray[np.int32], tuple[int, int, int]]] = []
    for mesh in meshes if meshes is not None else scene_meshes(scene):
        v = mesh.vertices
        centre = v.mean(axis=0)
        tri = v[mesh.faces]  # (F, 3, 3)
        centroid = tri.mean(axis=1)
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        norm = np.linalg.norm(n, axis=1)
        ok = norm > 1e-15
        n[ok] /= norm[ok, None]
        if mesh.convex:
            outward = np.sign(np.einsum("ij,ij->i", n, centroid - centre))
            n *= np.where(outward == 0, 1.0, outward)[:, None]
        to_cam = c_world - centroid
        dist = np.linalg.norm(to_cam, axis=1)
        front = ok & (np.einsum("ij,ij->i", n, to_cam) > 0)
        p_cam = camera.to_camera(v)
        if np.any(p_cam[:, 2] <= camera.near_m):
            # Drop triangles that cross the near plane rather than project them wrongly.
            bad = p_cam[mesh.faces][:, :, 2].min(axis=1) <= camera.near_m
            front &= ~bad
        if not np.any(front):
            continue
        uv = intr.project_camera(np.where(p_cam[:, 2:3] > camera.near_m, p_cam, 1.0))
        pix = np.round(uv * 16).astype(np.int32)  # 4 fractional bits for cv2 (shift=4)
        # A headlight along the optical axis: coplanar triangles shade alike.
        lambert = -(n @ view_dir)
        mesh_dist = float(np.linalg.norm(c_world - centre))
        for k in np.flatnonzero(front):
            polys.append(
                (mesh_dist, float(dist[k]), pix[mesh.faces[k]], _shade(mesh.rgba, lambert[k]))
            )
    # Painter's order: solids far to near, then each solid's faces far to near.
    polys.sort(key=lambda t: (-t[0], -t[1]))
    for _, _, pts, colour in polys:
        cv2.fillConvexPoly(image, pts, colour, lineType=cv2.LINE_8, shift=4)
    return image
