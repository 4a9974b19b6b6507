"""How far a calibrated lever is from the truth, along and across the line of sight.

The design data puts the smoke-lever's lever 4.5 cm off along the stereo cameras' line of
sight (Oyama §4.2); errors are split along and across the line from the cameras' midpoint,
the hard and the easy direction of image measurement.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from teletwin.scene import Scene

__all__ = ["LEVER_POSE", "PoseError", "line_of_sight", "pose_error"]

FloatArray = npt.NDArray[np.float64]
Image = npt.NDArray[np.uint8]

LEVER_POSE = ("lever.position.x", "lever.position.y", "lever.position.z", "lever.yaw")


@dataclass(frozen=True)
class PoseError:
    """Position error split along/across the line of sight (m) and the yaw error (rad)."""

    along_m: float
    across_m: float
    yaw_rad: float

    def to_json(self) -> dict[str, float]:
        return {
            "along_mm": 1000 * self.along_m,
            "across_mm": 1000 * self.across_m,
            "yaw_deg": float(np.degrees(self.yaw_rad)),
        }


def line_of_sight(scene: Scene, cameras: Sequence[str], target_world: FloatArray) -> FloatArray:
    """Unit vector from the cameras' midpoint to ``target_world``."""
    mid = np.mean([scene.cameras[c].position_world for c in cameras], axis=0)
    d = np.asarray(target_world) - mid
    return d / np.linalg.norm(d)


def pose_error(model: Scene, truth: Scene, obj: str, los: FloatArray) -> PoseError:
    keys = ("position.x", "position.y", "position.z")
    e = np.array([model.value(f"{obj}.{k}") - truth.value(f"{obj}.{k}") for k in keys])
    along = float(e @ los)
    across = float(np.linalg.norm(e - along * los))
    dyaw = model.value(f"{obj}.yaw") - truth.value(f"{obj}.yaw")
    return PoseError(abs(along), across, float(np.angle(np.exp(1j * dyaw))))
