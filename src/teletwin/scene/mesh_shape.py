"""The solid of a ``mesh`` object: a closed triangle surface in the object frame.

A :class:`MeshShape` holds vertices (object frame, metres) and triangles wound
counter-clockwise seen from outside. It is what the simulator compiles to a MuJoCo mesh,
what the renderers draw and what the wireframe overlay takes its sharp edges from. The
measures here (volume, Euler characteristic, closedness) are the checks a solid must pass:
a closed, consistently oriented surface of genus g has V − E + F = 2 − 2g and a positive
enclosed volume by the divergence theorem, V = Σ (a · (b × c)) / 6 over its triangles.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property
from types import MappingProxyType
from typing import Any

import numpy as np
import numpy.typing as npt

from teletwin.errors import SceneError
from teletwin.pickling import FrozenPickle

__all__ = ["SHARP_EDGE_DEG", "MeshShape"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int32]

SHARP_EDGE_DEG = 20.0
"""An edge whose two faces' normals differ by more than this is drawn in the wireframe: the
rims and creases of a solid, not the facets of its tessellated curved surfaces."""


_PAIRS_PER_CHUNK = 1 << 18


@dataclass(frozen=True, eq=False)
class MeshShape(FrozenPickle):
    """A triangle surface.

    Attributes:
        vertices_m: (V, 3) float64, metres, object frame.
        faces: (F, 3) int32 vertex indices, counter-clockwise seen from outside.
        recipe: how it was made — ``{"shape": "mug", "radius": 0.04, …}`` for a procedural
            shape (what the scene writer saves); empty for a mesh given as data.
    """

    vertices_m: FloatArray
    faces: npt.NDArray[np.integer[Any]]
    recipe: Mapping[str, str | float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        v = np.array(self.vertices_m, dtype=np.float64)
        f = np.array(self.faces)
        if v.ndim != 2 or v.shape[1] != 3 or len(v) < 3:
            raise SceneError(f"mesh vertices must be (V ≥ 3, 3) metres, got shape {v.shape}")
        if not np.all(np.isfinite(v)):
            raise SceneError("mesh vertices must be finite")
        if f.ndim != 2 or f.shape[1] != 3 or len(f) < 1 or f.dtype.kind not in "iu":
            raise SceneError(
                f"mesh faces must be (F ≥ 1, 3) whole vertex indices, got {f.dtype} {f.shape}"
            )
        if f.min() < 0 or f.max() >= len(v):
            raise SceneError(
                f"mesh faces index vertices {int(f.min())}…{int(f.max())}; valid: 0…{len(v) - 1}"
            )
        f = f.astype(np.int32)
        for a in (v, f):
            a.flags.writeable = False
        object.__setattr__(self, "vertices_m", v)
        object.__setattr__(self, "faces", f)
        object.__setattr__(self, "recipe", MappingProxyType(dict(self.recipe)))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, MeshShape):
            return NotImplemented
        return (
            self.vertices_m.shape == other.vertices_m.shape
            and self.faces.shape == other.faces.shape
            and bool(np.array_equal(self.vertices_m, other.vertices_m))
            and bool(np.array_equal(self.faces, other.faces))
            and dict(self.recipe) == dict(other.recipe)
        )

    def __hash__(self) -> int:
        return hash((self.vertices_m.tobytes(), self.faces.tobytes()))

    # ----------------------------------------------------------------- measures
    @cached_property
    def face_normals(self) -> FloatArray:
        """(F, 3) unit normals from the winding (zero for a degenerate triangle)."""
        tri = self.vertices_m[self.faces]
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        norm = np.linalg.norm(n, axis=1, keepdims=True)
        return np.divide(n, norm, out=np.zeros_like(n), where=norm > 0)

    @cached_property
    def volume_m3(self) -> float:
        """Enclosed volume, m³ (divergence theorem; positive when wound outward)."""
        tri = self.vertices_m[self.faces]
        return float(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6)

    @cached_property
    def area_m2(self) -> float:
        tri = self.vertices_m[self.faces]
        return float(
            0.5
            * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum()
        )

    @cached_property
    def centroid_m(self) -> FloatArray:
        """(3,) centre of the enclosed volume (object frame) of a closed surface; the area
        centre of an open one (a reconstructed patch encloses nothing)."""
        tri = self.vertices_m[self.faces]
        dv = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])) / 6.0
        if self.is_closed and abs(dv.sum()) > 1e-15:
            return (dv[:, None] * tri.sum(axis=1) / 4.0).sum(axis=0) / dv.sum()
        area = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        if area.sum() <= 0:
            return self.vertices_m.mean(axis=0)
        return (area[:, None] * tri.mean(axis=1)).sum(axis=0) / area.sum()

    @cached_property
    def _edges(self) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64], npt.NDArray[np.int64]]:
        """Undirected edges (E, 2) sorted, each directed half-edge's edge index (3F,) and
        face index (3F,)."""
        f = self.faces.astype(np.int64)
        half = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
        face_of = np.tile(np.arange(len(f)), 3)
        key = np.sort(half, axis=1)
        edges, inverse = np.unique(key, axis=0, return_inverse=True)
        return edges, inverse.reshape(-1), face_of

    @property
    def n_edges(self) -> int:
        return len(self._edges[0])

    @property
    def euler_characteristic(self) -> int:
        """V − E + F over the vertices faces use (2 for a sphere, 0 for a torus)."""
        used = len(np.unique(self.faces))
        return used - self.n_edges + len(self.faces)

    @cached_property
    def is_closed(self) -> bool:
        """Every edge bounds exactly two faces that traverse it in opposite directions (a
        closed, consistently oriented 2-manifold: watertight)."""
        f = self.faces.astype(np.int64)
        half = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
        edges, inverse = self._edges[0], self._edges[1]
        counts = np.bincount(inverse, minlength=len(edges))
        if not np.all(counts == 2):
            return False
        directed = {tuple(h) for h in half.tolist()}
        return len(directed) == len(half)

    def sharp_edges(self, angle_deg: float = SHARP_EDGE_DEG) -> tuple[IntArray, FloatArray]:
        """Edges whose faces meet at more than ``angle_deg``, and boundary edges.

        Returns:
            (K, 2) vertex indices and (K, 2, 3) the adjacent faces' outward normals (a
            boundary edge repeats its one face's normal) — what the wireframe's visibility
            test takes.
        """
        edges, pair = self.edge_faces
        count = np.bincount(self._edges[1], minlength=len(edges))
        na, nb = self.face_normals[pair[:, 0]], self.face_normals[pair[:, 1]]
        cos = np.einsum("ij,ij->i", na, nb)
        sharp = (cos < np.cos(np.deg2rad(angle_deg))) | (count != 2)
        return edges[sharp].astype(np.int32), np.stack([na[sharp], nb[sharp]], axis=1)

    @cached_property
    def edge_faces(self) -> tuple[IntArray, IntArray]:
        """(E, 2) vertex indices of every edge and (E, 2) its two faces (one repeated on a
        boundary) — for silhouettes."""
        edges, inverse, face_of = self._edges
        order = np.argsort(inverse, kind="stable")
        inv_sorted, faces_sorted = inverse[order], face_of[order]
        first = np.searchsorted(inv_sorted, np.arange(len(edges)))
        count = np.bincount(inverse, minlength=len(edges))
        fa = faces_sorted[first]
        fb = np.where(count >= 2, faces_sorted[np.minimum(first + 1, len(inv_sorted) - 1)], fa)
        return edges.astype(np.int32), np.stack([fa, fb], axis=1).astype(np.int32)

    def distance_m(self, points_m: npt.ArrayLike) -> FloatArray:
        """(N,) exact distance of each point (N, 3), object frame, to the surface, metres.

        Per point and triangle: the distance to the triangle's plane where the foot lies
        inside it (barycentric coordinates all ≥ 0), else to the nearest of its three
        edges; the least over the triangles. Dot products are matrix products, so a
        thousand points against a thousand triangles cost milliseconds.
        """
        q = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
        tri = self.vertices_m[self.faces]
        a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
        e0, e1 = b - a, c - a
        d00, d01, d11 = (np.einsum("ij,ij->i", x, y) for x, y in ((e0, e0), (e0, e1), (e1, e1)))
        denom = d00 * d11 - d01 * d01
        ok = np.abs(denom) > 1e-30
        denom = np.where(ok, denom, 1.0)
        n = self.face_normals
        out = np.empty(len(q))
        step = max(1, _PAIRS_PER_CHUNK // len(tri))
        for s in range(0, len(q), step):
            p = q[s : s + step]
            pp = np.einsum("ij,ij->i", p, p)[:, None]
            d20 = p @ e0.T - np.einsum("ij,ij->i", a, e0)
            d21 = p @ e1.T - np.einsum("ij,ij->i", a, e1)
            v = (d11 * d20 - d01 * d21) / denom
            w = (d00 * d21 - d01 * d20) / denom
            inside = ok & (v >= 0) & (w >= 0) & (v + w <= 1)
            h = p @ n.T - np.einsum("ij,ij->i", a, n)
            best = np.where(inside, h * h, np.inf)  # squared distances from here on
            for start, edge in ((a, e0), (b, c - b), (c, a - c)):
                ee = np.maximum(np.einsum("ij,ij->i", edge, edge), 1e-300)
                qs = p @ edge.T - np.einsum("ij,ij->i", start, edge)  # (q − s) · e
                t = np.clip(qs / ee, 0.0, 1.0)
                dist2 = pp - 2 * p @ start.T + np.einsum("ij,ij->i", start, start)  # |q − s|²
                best = np.minimum(best, dist2 - 2 * t * qs + t * t * ee)
            out[s : s + step] = np.sqrt(np.maximum(best.min(axis=1), 0.0))
        return out

    @property
    def extent_m(self) -> tuple[float, float, float]:
        """Full extents of the axis-aligned bounding box (object frame), metres."""
        e = self.vertices_m.max(axis=0) - self.vertices_m.min(axis=0)
        return (float(e[0]), float(e[1]), float(e[2]))
