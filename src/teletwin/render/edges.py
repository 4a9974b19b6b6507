"""The model's visible edges from a camera, as points sampled along them (for edge search).

Edges are the wireframe's (as :func:`teletwin.render.visible_segments`: edges with a face
towards the camera and cylinder silhouettes), of the chosen objects only. Each edge is
sampled every ``spacing_px`` pixels of its projection, away from its ends (where two edges
meet, a normal search would find either), and a sample is kept only if nothing of the scene
lies between it and the camera: an exact ray cast against every solid of the scene (boxes
by the slab test, cylinders and spheres by their quadrics), so one object hiding another's
edge is handled, not only a convex solid hiding its own back edges.

Each sample carries its image normal, pointing away from the projected centre of its
object, so that an edge's two sides keep the same meaning as the pose changes.
"""

from __future__ import annotations

from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from teletwin.camera import Camera
from teletwin.errors import RenderError
from teletwin.geometry import SE3
from teletwin.render.mesh import ray_mesh_entry
from teletwin.render.wireframe import silhouettes
from teletwin.scene import Edge, Geom, Scene

__all__ = ["EdgeSamples", "occluded", "visible_edge_samples"]

FloatArray = npt.NDArray[np.float64]

# A sample is hidden when a solid is hit this much before it along its ray: 1 mm, or 0.1 %
# of the range (rays graze the solid the sample lies on).
_HIDDEN_TOL_M = 1e-3
_HIDDEN_TOL_REL = 1e-3


@dataclass(frozen=True)
class EdgeSamples:
    """Points sampled on the visible edges of some objects, seen by one camera.

    Attributes:
        camera: the camera's name.
        objects: (N,) object each sample belongs to.
        edge: (N,) index of the sample's edge (samples of one edge are consecutive).
        p_world: (N, 3) metres, world frame, on the model's edge.
        pixel: (N, 2) its projection, px.
        normal: (N, 2) unit image normal of the projected edge, px (away from the object).
        direction_world: (N, 3) unit direction of the sample's edge, world frame.
    """

    camera: str
    objects: tuple[str, ...]
    edge: npt.NDArray[np.intp]
    p_world: FloatArray
    pixel: FloatArray
    normal: FloatArray
    direction_world: FloatArray

    def __len__(self) -> int:
        return len(self.objects)


_KIND = {"box": 0, "cylinder": 1, "sphere": 2}  # _edges_compiled's BOX, CYLINDER, SPHERE


@dataclass(frozen=True)
class _Solids:
    """Solids as arrays for the compiled ray cast: kind, geom frame (R world ← geom, t),
    size, bounding radius; mesh solids apart (with their R, t), for the numpy ray cast."""

    kind: npt.NDArray[np.intp]
    R: FloatArray
    t: FloatArray
    size: FloatArray
    radius: FloatArray
    meshes: tuple[tuple[Geom, FloatArray, FloatArray], ...]


def _solids(
    geoms: Sequence[Geom], moved: Mapping[str, tuple[FloatArray, FloatArray]] | None = None
) -> _Solids:
    """The solids ``geoms``, each moved by ``moved[its object]`` (R, t) when given; a shape
    without a ray test hides nothing."""
    from teletwin.render._edges_compiled import solid_frames  # compiled on first use

    moves = dict(moved or {})
    order = {o: m for m, o in enumerate(moves)}
    R_move = np.array([R for R, _ in moves.values()]).reshape(-1, 3, 3)
    t_move = np.array([t for _, t in moves.values()]).reshape(-1, 3)
    tested = [(g, _KIND.get(g.shape, -1)) for g in geoms if g.shape in _KIND or g.shape == "mesh"]
    pose = np.array([g.T_world_geom.wxyz_xyz for g, _ in tested]).reshape(-1, 7)
    move = np.array([order.get(g.object, -1) for g, _ in tested], dtype=np.intp)
    kind = np.array([k for _, k in tested], dtype=np.intp)
    size = np.array([g.size for g, _ in tested], dtype=np.float64).reshape(-1, 3)
    R, t = solid_frames(pose, move, R_move, t_move)
    prim = kind >= 0
    # A bound of each solid about its centre (the cylinder's generously).
    norm = np.linalg.norm(size, axis=1)
    radius = np.where(kind == _KIND["box"], 0.5 * norm, norm)
    meshes = tuple((g, R[i], t[i]) for i, (g, k) in enumerate(tested) if k < 0)
    return _Solids(kind[prim], R[prim], t[prim], size[prim], radius[prim], meshes)


def _hidden(solids: _Solids, c_world: FloatArray, p_world: FloatArray) -> npt.NDArray[np.bool_]:
    from teletwin.render._edges_compiled import hidden_by_solids  # compiled on first use

    v = np.asarray(p_world, dtype=np.float64) - c_world
    dist = np.linalg.norm(v, axis=1)
    dirs = v / np.maximum(dist, 1e-12)[:, None]
    limit = dist - np.maximum(_HIDDEN_TOL_M, _HIDDEN_TOL_REL * dist)
    hidden = np.zeros(len(dist), dtype=bool)
    if solids.kind.size:
        hidden_by_solids(np.array(c_world, dtype=np.float64), dirs, dist, limit, solids.kind,
                         solids.R, solids.t, solids.size, solids.radius, hidden)  # fmt: skip
    for g, R, t in solids.meshes:
        rows = np.flatnonzero(~hidden)
        if rows.size:
            o = np.broadcast_to((c_world - t) @ R, (rows.size, 3))
            hidden[rows] |= ray_mesh_entry(np.ascontiguousarray(o), dirs[rows] @ R, g) < limit[rows]
    return hidden


def occluded(geoms: Sequence[Geom], camera: Camera, p_world: FloatArray) -> npt.NDArray[np.bool_]:
    """(N,) whether one of the solids ``geoms`` lies between ``camera`` and each point (N, 3).

    An exact ray cast (compiled): boxes by the slab test, cylinders and spheres by their
    quadrics, meshes by their triangles; a bounding-sphere test first.
    """
    return _hidden(_solids(geoms), camera.position_world, p_world)


def _facing(edges: Sequence[Edge], c: FloatArray) -> list[tuple[str, FloatArray, FloatArray]]:
    """(object, a, b) of the edges with a face towards the camera at c
    (:func:`teletwin.scene.edge_faces_camera`, all edges at once)."""
    if not edges:
        return []
    a = np.array([e.a_world for e in edges])
    b = np.array([e.b_world for e in edges])
    counts = [e.normals_world.shape[0] for e in edges]
    sees = np.array([k == 0 for k in counts])
    if sum(counts):
        normals = np.concatenate([e.normals_world for e in edges if e.normals_world.shape[0]])
        owner = np.repeat(np.arange(len(edges)), counts)
        towards = np.einsum("ij,ij->i", normals, c - 0.5 * (a + b)[owner]) > 0.0
        sees |= np.bincount(owner[towards], minlength=len(edges)) > 0
    return [(e.object, e.a_world, e.b_world) for e, s in zip(edges, sees, strict=True) if s]


def _no_samples(camera: str) -> EdgeSamples:
    return EdgeSamples(
        camera, (), np.zeros(0, dtype=np.intp), np.zeros((0, 3)), np.zeros((0, 2)),
        np.zeros((0, 2)), np.zeros((0, 3)),
    )  # fmt: skip


def _origin_world(scene: Scene, obj: str) -> FloatArray:
    """Where ``scene.T_world_object(obj)`` puts the object's origin (a button's pose is its
    joint's: expanded; any other object's is its position, not worth a rotation)."""
    o = scene.objects[obj]
    if o.kind == "button":
        return scene.T_world_object(obj).translation()
    return np.array([o.values["position.x"], o.values["position.y"], o.values["position.z"]])


def visible_edge_samples(
    scene: Scene,
    camera: Camera,
    *,
    objects: Collection[str] | None = None,
    spacing_px: float = 4.0,
    end_margin_px: float = 4.0,
    image_margin_px: float = 4.0,
    occluders: Sequence[Geom] | None = None,
    moved: Mapping[str, SE3] | None = None,
) -> EdgeSamples:
    """Samples along the visible edges of ``objects`` (default all) seen by ``camera``.

    Args:
        occluders: the solids that can hide a sample besides those of ``objects``
            (default: every other solid of the scene). A caller that moves only some
            objects passes the others' solids once instead of re-expanding the scene.
        moved: object → rigid motion ``T`` (world frame) that puts it where it is seen:
            its geometry is ``T`` applied to ``scene``'s (the occluders are not moved). A
            caller estimating poses passes one scene and the motions instead of a new
            scene per estimate, whose objects would all be expanded again.
        spacing_px: distance between samples along the projected edge.
        end_margin_px: no sample closer than this to an edge's projected ends.
        image_margin_px: no sample closer than this to the image border.

    Raises:
        RenderError: a non-positive spacing, or an object name the scene does not have.
    """
    if not spacing_px > 0:
        raise RenderError(f"spacing_px must be > 0, got {spacing_px}")
    if objects is not None:
        unknown = sorted(set(objects) - set(scene.objects))
        if unknown:
            raise RenderError(f"unknown object(s) {unknown}; valid: {sorted(scene.objects)}")
    wanted = list(scene.objects) if objects is None else list(dict.fromkeys(objects))
    intr = camera.intrinsics
    # T_camera_world = T_world_camera⁻¹ from its matrix: R_cw = R_wcᵀ, t_cw = −R_wcᵀ t_wc.
    R_wc = camera.T_world_camera.rotation().as_matrix()
    Rc = np.ascontiguousarray(R_wc.T)
    tc = -(Rc @ camera.T_world_camera.translation())

    def to_cam(p: FloatArray) -> FloatArray:
        return p @ Rc.T + tc

    c_world = camera.position_world
    moves = {
        o: (moved[o].rotation().as_matrix(), moved[o].translation())
        for o in wanted
        if moved and o in moved
    }
    # An object's edges facing the camera and its silhouettes, judged where ``scene`` has
    # it (the camera moved by T⁻¹ instead), then moved by T.
    c_in = {o: (c_world - moves[o][1]) @ moves[o][0] if o in moves else c_world for o in wanted}
    facing = [s for o in wanted for s in _facing(scene.expand(o).edges, c_in[o])]
    segments = facing + [s for o in wanted for s in silhouettes(scene.expand(o).geoms, c_in[o])]
    if not segments:
        return _no_samples(camera.name)
    from teletwin.render._edges_compiled import sample_segments  # compiled on first use

    index = {o: i for i, o in enumerate(wanted)}
    seg_obj = [o for o, _, _ in segments]
    a = np.array([sa for _, sa, _ in segments])
    b = np.array([sb for _, _, sb in segments])
    for o, (R, t) in moves.items():
        rows = [i for i, so in enumerate(seg_obj) if so == o]
        a[rows], b[rows] = a[rows] @ R.T + t, b[rows] @ R.T + t
    # Each object's origin in the camera: the normals point away from its projection.
    origins = np.array([_origin_world(scene, o) for o in wanted])
    for o, (R, t) in moves.items():
        origins[index[o]] = R @ origins[index[o]] + t
    origins_c = to_cam(origins)
    ahead = origins_c[:, 2] > camera.near_m
    centre = np.zeros((len(wanted), 2))
    centre[ahead] = intr.project_camera(origins_c[ahead])
    kept, k, p, pixel, normal = sample_segments(
        a, b, np.array([index[o] for o in seg_obj], dtype=np.intp), centre, ahead,
        np.ascontiguousarray(Rc), np.array(tc, dtype=np.float64),
        np.array([intr.fx, intr.fy, intr.cx, intr.cy]),
        np.array(intr.distortion, dtype=np.float64), float(camera.near_m),
        float(spacing_px), float(end_margin_px),
    )  # fmt: skip
    if kept.size == 0:
        return _no_samples(camera.name)
    names_kept = [seg_obj[i] for i in kept]
    ab = b[kept] - a[kept]
    direction = ab / np.linalg.norm(ab, axis=1, keepdims=True)
    own = [g for o in wanted for g in scene.expand(o).geoms]
    solids = _solids(scene.geoms() if occluders is None else [*occluders, *own], moves)
    keep = intr.inside(pixel, margin_px=image_margin_px) & ~_hidden(solids, c_world, p)
    idx = np.flatnonzero(keep)
    return EdgeSamples(
        camera=camera.name,
        objects=tuple(map(names_kept.__getitem__, k[idx].tolist())),
        edge=k[idx],
        p_world=p[idx],
        pixel=pixel[idx],
        normal=normal[idx],
        direction_world=direction[k[idx]],
    )
