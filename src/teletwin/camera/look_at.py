"""Build a camera mount pose from an eye position and a target (OpenCV camera frame)."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from teletwin.errors import CameraError
from teletwin.geometry import SE3, SO3

__all__ = ["look_at"]


def look_at(
    eye_world: npt.ArrayLike,
    target_world: npt.ArrayLike,
    *,
    up_world: npt.ArrayLike = (0.0, 0.0, 1.0),
) -> SE3:
    """``T_world_camera`` for a camera at ``eye`` looking at ``target``; image-up ≈ ``up``.

    Raises:
        CameraError: eye equals target, or the view direction is parallel to ``up``.
    """
    eye = np.asarray(eye_world, dtype=np.float64)
    z = np.asarray(target_world, dtype=np.float64) - eye
    n = np.linalg.norm(z)
    if n < 1e-9:
        raise CameraError("look_at: eye and target are the same point")
    z = z / n
    x = np.cross(z, np.asarray(up_world, dtype=np.float64))
    if np.linalg.norm(x) < 1e-9:
        raise CameraError("look_at: view direction is parallel to the up vector")
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    return SE3.from_rotation_and_translation(SO3.from_matrix(np.stack([x, y, z], axis=1)), eye)
