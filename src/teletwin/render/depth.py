"""The twin's depth image: triangle meshes z-buffered from a calibrated camera.

What a depth sensor at ``camera`` would measure if the world were the twin: per pixel the
camera-frame z of the nearest surface and which mesh it belongs to. Vectorised numpy, no GL:
each triangle's pixels are found in its bounding box with edge functions in the image plane
(pinhole projection maps the triangle to a triangle, so the test is exact), and the depth at a
pixel is the exact intersection of the pixel's ray with the triangle's plane,
``z = (n · p₀) / (n · r)`` with ``r = ((u − cx)/fx, (v − cy)/fy, 1)``. Triangles are batched by
bounding-box size so that a table top and a thousand small faces of a mug cost about what
their pixels cost.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from teletwin.camera import Camera
from teletwin.errors import RenderError
from teletwin.render.mesh import Mesh

__all__ = ["DepthRender", "render_depth"]

FloatArray = npt.NDArray[np.float64]

_CHUNK_ELEMENTS = 1 << 21
"""Candidate (triangle, pixel) pairs evaluated at once (memory ≈ 100 MB at most)."""


@dataclass(frozen=True, eq=False)
class DepthRender:
    """A rendered depth image.

    Attributes:
        depth_m: (H, W) float64 camera-frame z of the nearest surface, metres; 0 = nothing.
        mesh_index: (H, W) int32 index into ``objects`` of the surface seen; −1 = nothing.
        objects: the ``Mesh.object`` name of each mesh passed in, in order.
    """

    depth_m: FloatArray
    mesh_index: npt.NDArray[np.int32]
    objects: tuple[str, ...]

    def __post_init__(self) -> None:
        for name in ("depth_m", "mesh_index"):
            a = np.array(getattr(self, name))
            a.flags.writeable = False
            object.__setattr__(self, name, a)

    def object_mask(self, name: str) -> npt.NDArray[np.bool_]:
        """(H, W) pixels where a mesh of object ``name`` is the nearest surface.

        Raises:
            RenderError: no mesh of that object was rendered.
        """
        ids = [i for i, o in enumerate(self.objects) if o == name]
        if not ids:
            raise RenderError(
                f"DepthRender: no mesh of object {name!r}; rendered: {sorted(set(self.objects))}"
            )
        return np.isin(self.mesh_index, ids)


def _edge(
    p: FloatArray,
    q: FloatArray,
    pu: npt.NDArray[np.int64],
    pv: npt.NDArray[np.int64],
    sign: FloatArray,
) -> FloatArray:
    """Edge function of p → q at pixels (pu, pv), ≥ 0 on the triangle's inner side."""
    return sign * (
        (q[:, 0:1] - p[:, 0:1]) * (pv - p[:, 1:2]) - (q[:, 1:2] - p[:, 1:2]) * (pu - p[:, 0:1])
    )


def render_depth(meshes: Sequence[Mesh], camera: Camera) -> DepthRender:
    """Z-buffer ``meshes`` (world frame) into ``camera``'s depth image.

    Triangles with a vertex at or behind the camera's near plane are skipped (the twin's
    solids are in front of its cameras; clipping is not worth its code here).

    Raises:
        RenderError: the camera has lens distortion (render into an undistorted model of it),
            or a mesh's faces index past its vertices.
    """
    intr = camera.intrinsics
    if intr.has_distortion:
        raise RenderError(
            f"render_depth: camera {camera.name!r} has distortion {intr.distortion.tolist()}; "
            "depth is rendered for the undistorted pinhole only"
        )
    h, w = intr.height, intr.width
    zbuf = np.full(h * w, np.inf)
    objects = tuple(m.object for m in meshes)
    tris: list[FloatArray] = []
    owner: list[npt.NDArray[np.int32]] = []
    for k, m in enumerate(meshes):
        faces = np.asarray(m.faces)
        if faces.size and (faces.min() < 0 or faces.max() >= len(m.vertices)):
            raise RenderError(
                f"render_depth: mesh {m.name!r} has faces indexing past its "
                f"{len(m.vertices)} vertices"
            )
        if faces.size == 0:
            continue
        tris.append(camera.to_camera(np.asarray(m.vertices))[faces])
        owner.append(np.full(len(faces), k, dtype=np.int32))
    if not tris:
        return DepthRender(np.zeros((h, w)), np.full((h, w), -1, np.int32), objects)
    tri = np.concatenate(tris)  # (T, 3, 3) camera frame
    own = np.concatenate(owner)
    keep = tri[:, :, 2].min(axis=1) > camera.near_m
    tri, own = tri[keep], own[keep]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n_p0 = np.einsum("ij,ij->i", n, tri[:, 0])
    uv = tri[:, :, :2] / tri[:, :, 2:3] * np.array([intr.fx, intr.fy]) + np.array(
        [intr.cx, intr.cy]
    )
    u0 = np.clip(np.ceil(uv[:, :, 0].min(axis=1)), 0, w).astype(np.int64)
    u1 = np.clip(np.floor(uv[:, :, 0].max(axis=1)), -1, w - 1).astype(np.int64)
    v0 = np.clip(np.ceil(uv[:, :, 1].min(axis=1)), 0, h).astype(np.int64)
    v1 = np.clip(np.floor(uv[:, :, 1].max(axis=1)), -1, h - 1).astype(np.int64)
    # Twice the signed image-plane area; 0 = seen edge-on (no pixels).
    e1, e2 = uv[:, 1] - uv[:, 0], uv[:, 2] - uv[:, 0]
    area2 = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    live = (u1 >= u0) & (v1 >= v0) & (np.abs(area2) > 1e-12) & (np.abs(n_p0) > 1e-15)
    idx = np.flatnonzero(live)
    bw, bh = u1[idx] - u0[idx] + 1, v1[idx] - v0[idx] + 1
    idx = idx[np.argsort(bw * bh, kind="stable")]
    cand_pix: list[npt.NDArray[np.int64]] = []
    cand_z: list[FloatArray] = []
    cand_own: list[npt.NDArray[np.int32]] = []
    start = 0
    while start < idx.size:
        # Double the batch while its padded boxes stay within the element budget.
        stop = start + 1
        while stop < idx.size:
            grown = min(idx.size, start + 2 * (stop - start))
            j = idx[start:grown]
            pw = int((u1[j] - u0[j]).max()) + 1
            ph = int((v1[j] - v0[j]).max()) + 1
            if (grown - start) * pw * ph > _CHUNK_ELEMENTS:
                break
            stop = grown
        j = idx[start:stop]
        pw = int((u1[j] - u0[j]).max()) + 1
        ph = int((v1[j] - v0[j]).max()) + 1
        start = stop
        oy, ox = np.mgrid[0:ph, 0:pw]
        pu = u0[j, None] + ox.reshape(1, -1)  # (B, P)
        pv = v0[j, None] + oy.reshape(1, -1)
        inbox = (pu <= u1[j, None]) & (pv <= v1[j, None])
        a, b, c = uv[j, 0], uv[j, 1], uv[j, 2]
        s = np.sign(area2[j])[:, None]

        inside = (
            inbox
            & (_edge(a, b, pu, pv, s) >= 0)
            & (_edge(b, c, pu, pv, s) >= 0)
            & (_edge(c, a, pu, pv, s) >= 0)
        )
        bi, pi = np.nonzero(inside)
        if bi.size == 0:
            continue
        t = j[bi]
        x = (pu[bi, pi] - intr.cx) / intr.fx
        y = (pv[bi, pi] - intr.cy) / intr.fy
        z = n_p0[t] / (n[t, 0] * x + n[t, 1] * y + n[t, 2])
        cand_pix.append(pv[bi, pi] * w + pu[bi, pi])
        cand_z.append(z)
        cand_own.append(own[t])
    if not cand_pix:
        return DepthRender(np.zeros((h, w)), np.full((h, w), -1, np.int32), objects)
    pix = np.concatenate(cand_pix)
    zc = np.concatenate(cand_z)
    oc = np.concatenate(cand_own)
    ok = zc > camera.near_m
    pix, zc, oc = pix[ok], zc[ok], oc[ok]
    np.minimum.at(zbuf, pix, zc)
    index = np.full(h * w, -1, dtype=np.int32)
    win = zc == zbuf[pix]
    index[pix[win]] = oc[win]
    depth = np.where(np.isfinite(zbuf), zbuf, 0.0)
    return DepthRender(depth.reshape(h, w), index.reshape(h, w), objects)
