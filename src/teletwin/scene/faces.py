"""The six faces of a box and the frame of each: z out of the face, x right and y up as
seen from outside (buttons and markers sit on faces)."""

from __future__ import annotations

from typing import Literal

import numpy as np

from teletwin.geometry import SO3

__all__ = ["FACES", "Face", "face_axis", "face_rotation"]

Face = Literal["+x", "-x", "+y", "-y", "+z", "-z"]
FACES: tuple[Face, ...] = ("+x", "-x", "+y", "-y", "+z", "-z")


def face_axis(face: str) -> tuple[int, float]:
    """``"-y"`` → ``(1, -1.0)``: the box axis the face is normal to, and the side."""
    return FACES.index(face) // 2, (1.0 if face[0] == "+" else -1.0)  # type: ignore[arg-type]


def face_rotation(face: str) -> SO3:
    """Rotation whose z axis is the outward normal of ``face`` of a box."""
    axis, sign = face_axis(face)
    z = np.zeros(3)
    z[axis] = sign
    helper = np.array([0.0, 0.0, 1.0]) if axis != 2 else np.array([1.0, 0.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return SO3.from_matrix(np.stack([x, np.cross(z, x), z], axis=1))
