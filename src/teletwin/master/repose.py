"""Re-pose a known object that change detection found moved: ICP of its model on the frame.

The points given to ICP are the frame's readings the *rest* of the twin does not explain:
the twin is rendered without the object, and a pixel is kept when its reading is nearer than
that render by more than ``k σ`` (σ as in :mod:`teletwin.master.change`) or the render has
no surface there — the table under the object and its neighbours drop out, the object (where
it is now) stays. Of those, the points within ``reach_m`` of the finding are used. ICP starts
from the twin's pose shifted by the difference of two visible-surface centroids: the kept
points' and the object's own pixels in the twin's render.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from teletwin.camera import Camera, sigma_z_total_m
from teletwin.errors import MasterError
from teletwin.geometry import SE3
from teletwin.master.change import ChangeFinding, ChangeOptions
from teletwin.perception import IcpOptions, IcpResult, icp_point_to_plane, sample_surface
from teletwin.render import Mesh, render_depth

__all__ = ["repose_object"]

FloatArray = npt.NDArray[np.float64]


def repose_object(
    finding: ChangeFinding,
    measured_depth_m: npt.ArrayLike,
    camera: Camera,
    twin_meshes: Sequence[Mesh],
    T_world_object: SE3,
    rng: np.random.Generator,
    *,
    reach_m: float = 0.15,
    n_model_points: int = 20_000,
    options: ChangeOptions | None = None,
    icp_options: IcpOptions | None = None,
) -> IcpResult:
    """The new pose of the object of a ``"moved"`` finding.

    Args:
        finding: a ``"moved"`` finding of :func:`teletwin.master.detect_changes`.
        measured_depth_m: (H, W) the frame it came from, metres, 0 = no reading.
        camera: the calibrated depth camera.
        twin_meshes: the twin's meshes (world frame), the object's among them.
        T_world_object: the object's pose in the twin (its meshes are placed by it).
        rng: for the model's surface samples.
        reach_m: points farther than this from the finding are not the object.
        n_model_points: samples of the model's surface.
        options, icp_options: thresholds of the comparison and of ICP.

    Raises:
        MasterError: the finding is not a move, or the twin has no mesh of its object.
        FitError: ICP failed (too few points on the object).
    """
    if finding.kind != "moved" or finding.object is None:
        raise MasterError(f"repose_object: needs a 'moved' finding, got {finding.kind!r}")
    name = finding.object
    own = [m for m in twin_meshes if m.object == name]
    rest = [m for m in twin_meshes if m.object != name]
    if not own:
        names = sorted({m.object for m in twin_meshes})
        raise MasterError(f"repose_object: the twin has no mesh of {name!r}; it has {names}")
    opt = options or ChangeOptions()
    d = np.asarray(measured_depth_m, dtype=np.float64)
    without = render_depth(rest, camera).depth_m
    sigma = np.sqrt(sigma_z_total_m(np.where(without > 0, without, d)) ** 2 + opt.sigma_model_m**2)
    keep = (d > 0) & ((without == 0) | (d < without - opt.k_sigma * sigma))
    vv, uu = np.nonzero(keep)
    pts = camera.back_project(np.stack([uu, vv], axis=1).astype(np.float64), d[vv, uu])
    pts = pts[np.linalg.norm(pts - finding.position_world_m, axis=1) <= reach_m]

    # The object's model in its own frame, from its twin meshes.
    T_object_world = T_world_object.inverse()
    verts, faces, offset = [], [], 0
    for m in own:
        verts.append(T_object_world.apply(m.vertices))
        faces.append(np.asarray(m.faces) + offset)
        offset += len(m.vertices)
    model_p, model_n = sample_surface(np.vstack(verts), np.vstack(faces), n_model_points, rng)

    twin = render_depth(twin_meshes, camera)
    ov, ou = np.nonzero(twin.object_mask(name))
    if len(ov) and len(pts):
        seen_then = camera.back_project(
            np.stack([ou, ov], axis=1).astype(np.float64), twin.depth_m[ov, ou]
        )
        shift = np.median(pts, axis=0) - np.median(seen_then, axis=0)
    else:
        shift = finding.position_world_m - T_world_object.translation()
    start = SE3.from_translation(shift) @ T_world_object
    return icp_point_to_plane(model_p, model_n, pts, start, options=icp_options)
