"""Triangle meshes of the scene's solids (world frame), for the virtual image and the console."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from teletwin.scene import Geom, Scene

__all__ = ["Mesh", "geom_mesh", "ray_mesh_entry", "scene_meshes"]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Mesh:
    """vertices (V, 3) metres, world frame; faces (F, 3) vertex indices, counter-clockwise
    seen from outside; rgba of the solid. ``convex``: a convex solid (a primitive), whose
    faces the virtual image may orient from its centre; False for a scene ``mesh`` solid,
    whose winding alone says which side is outside."""

    name: str
    object: str
    vertices: FloatArray
    faces: npt.NDArray[np.int32]
    rgba: tuple[float, float, float, float]
    convex: bool = True


def _box(size: tuple[float, float, float]) -> tuple[FloatArray, npt.NDArray[np.int32]]:
    h = 0.5 * np.asarray(size)
    v = (
        np.array(
            [[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64
        )
        * h
    )
    # vertex index = 4*ix + 2*iy + iz with i = 0 for −, 1 for +
    quads = [
        (0, 1, 3, 2),  # −x
        (4, 6, 7, 5),  # +x
        (0, 4, 5, 1),  # −y
        (2, 3, 7, 6),  # +y
        (0, 2, 6, 4),  # −z
        (1, 5, 7, 3),  # +z
    ]
    f = [(a, b, c) for a, b, c, d in quads] + [(a, c, d) for a, b, c, d in quads]
    return v, np.array(f, dtype=np.int32)


def _cylinder(
    radius: float, length: float, n: int = 24
) -> tuple[FloatArray, npt.NDArray[np.int32]]:
    a = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    ring = np.stack([radius * np.cos(a), radius * np.sin(a)], axis=1)
    bottom = np.column_stack([ring, np.full(n, -0.5 * length)])
    top = np.column_stack([ring, np.full(n, 0.5 * length)])
    v = np.vstack([bottom, top, [[0, 0, -0.5 * length], [0, 0, 0.5 * length]]])
    cb, ct = 2 * n, 2 * n + 1
    f = []
    for i in range(n):
        j = (i + 1) % n
        f += [(i, j, n + j), (i, n + j, n + i), (cb, j, i), (ct, n + i, n + j)]
    return v, np.array(f, dtype=np.int32)


def _sphere(
    radius: float, n_lat: int = 12, n_lon: int = 24
) -> tuple[FloatArray, npt.NDArray[np.int32]]:
    verts = [[0.0, 0.0, radius]]
    for i in range(1, n_lat):
        th = np.pi * i / n_lat
        for j in range(n_lon):
            ph = 2 * np.pi * j / n_lon
            verts.append(
                [
                    radius * np.sin(th) * np.cos(ph),
                    radius * np.sin(th) * np.sin(ph),
                    radius * np.cos(th),
                ]
            )
    verts.append([0.0, 0.0, -radius])
    last = len(verts) - 1
    f = []
    for j in range(n_lon):
        f.append((0, 1 + j, 1 + (j + 1) % n_lon))
    for i in range(n_lat - 2):
        r0, r1 = 1 + i * n_lon, 1 + (i + 1) * n_lon
        for j in range(n_lon):
            k = (j + 1) % n_lon
            f += [(r0 + j, r1 + j, r1 + k), (r0 + j, r1 + k, r0 + k)]
    r0 = 1 + (n_lat - 2) * n_lon
    for j in range(n_lon):
        f.append((last, r0 + (j + 1) % n_lon, r0 + j))
    return np.array(verts), np.array(f, dtype=np.int32)


def geom_mesh(geom: Geom) -> Mesh:
    if geom.shape == "mesh":
        assert geom.mesh is not None  # the scene gives every mesh geom its triangles
        v_world = geom.T_world_geom.apply(geom.mesh.vertices_m)
        faces = geom.mesh.faces.astype(np.int32)
        return Mesh(geom.name, geom.object, v_world, faces, geom.rgba, convex=False)
    if geom.shape == "box":
        v, f = _box(geom.size)
    elif geom.shape == "cylinder":
        v, f = _cylinder(geom.size[0], geom.size[2])
    else:
        v, f = _sphere(geom.size[0])
    return Mesh(geom.name, geom.object, geom.T_world_geom.apply(v), f, geom.rgba)


def ray_mesh_entry(o: FloatArray, d: FloatArray, geom: Geom) -> FloatArray:
    """Nearest ray parameter t > 0 where rays o + t d (N, 3, the geom's frame) cross a mesh
    geom's triangles (Möller–Trumbore, either side), inf for a miss."""
    assert geom.mesh is not None
    tri = geom.mesh.vertices_m[geom.mesh.faces]
    a, e1, e2 = tri[:, 0], tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    best = np.full(len(d), np.inf)
    step = max(1, (1 << 18) // len(tri))
    for s in range(0, len(d), step):
        oo, dd = o[s : s + step, None, :], d[s : s + step, None, :]
        pvec = np.cross(dd, e2)
        det = np.einsum("nfk,fk->nf", pvec, e1)
        ok = np.abs(det) > 1e-18
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        tvec = oo - a
        u = np.einsum("nfk,nfk->nf", tvec, pvec) * inv
        qvec = np.cross(tvec, e1)
        v = np.einsum("nfk,nfk->nf", dd, qvec) * inv
        t = np.einsum("fk,nfk->nf", e2, qvec) * inv
        hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
        best[s : s + step] = np.where(hit, t, np.inf).min(axis=1)
    return best


def scene_meshes(scene: Scene) -> list[Mesh]:
    return [geom_mesh(g) for g in scene.geoms()]
