"""What a camera can see of the scene: features and edges in front, in the image, and not
hidden behind their own (convex) primitive."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from teletwin.camera import Camera
from teletwin.scene.primitives import Edge, Feature

__all__ = ["edge_faces_camera", "faces_camera", "visible_features"]


def faces_camera(
    camera_world: npt.NDArray[np.float64],
    p_world: npt.NDArray[np.float64],
    normals_world: npt.NDArray[np.float64],
) -> bool:
    """True when any adjacent face's outward normal points towards the camera (or none)."""
    if normals_world.shape[0] == 0:
        return True
    return bool(np.any(normals_world @ (camera_world - p_world) > 0.0))


def edge_faces_camera(camera_world: npt.NDArray[np.float64], edge: Edge) -> bool:
    mid = 0.5 * (edge.a_world + edge.b_world)
    return faces_camera(camera_world, mid, edge.normals_world)


def visible_features(
    features: dict[str, Feature], camera: Camera, *, margin_px: float = 2.0
) -> list[Feature]:
    """Features this camera sees: in front, inside the image (with a margin), self-unoccluded."""
    if not features:
        return []
    names = list(features)
    pts = np.stack([features[n].p_world for n in names])
    proj = camera.project(pts)
    inside = proj.in_front & camera.intrinsics.inside(
        np.nan_to_num(proj.pixels, nan=-1e9), margin_px=margin_px
    )
    c = camera.position_world
    return [
        features[n]
        for n, ok in zip(names, inside, strict=True)
        if ok and faces_camera(c, features[n].p_world, features[n].normals_world)
    ]
