"""Camera mounts and the robot base as named parameters (Oyama §5: "the position and
orientation of the robot" are among the parameters to estimate).

``camera.<name>.<local>`` with ``<local>`` in :data:`CAMERA_LOCALS` is the pose of the
camera's *mount frame* — x forward along the optical axis, y left, z up, the body
convention of the rest of the scene — so ``yaw`` pans the camera about the world's z axis,
``pitch`` tilts it (positive: looking down) and ``roll`` turns it about its optical axis, in
the scene's ``Rz(yaw) Ry(pitch) Rx(roll)`` convention. The OpenCV optical frame (z forward,
x right, y down) is ``R_world_optical = R_world_mount · R_MOUNT_OPTICAL``.

``robot.base.<local>`` with ``<local>`` in :data:`ROBOT_BASE_LOCALS` is the base's mount
pose (the scene file's ``base_position`` and ``base_yaw``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace

import numpy as np
import numpy.typing as npt

from teletwin.camera import Camera
from teletwin.geometry import SE3, SO3
from teletwin.scene.robot import RobotSpec

__all__ = [
    "CAMERA_LOCALS",
    "CAMERA_PREFIX",
    "DEFAULT_MOUNT_SIGMA",
    "RESERVED_NAMES",
    "ROBOT_BASE_LOCALS",
    "ROBOT_BASE_PREFIX",
    "R_MOUNT_OPTICAL",
    "camera_mount_values",
    "camera_with_mount",
    "mount_values_to_T",
    "robot_base_values",
    "robot_with_base",
]

FloatArray = npt.NDArray[np.float64]

CAMERA_PREFIX = "camera"
ROBOT_BASE_PREFIX = "robot.base"
RESERVED_NAMES = ("camera", "robot")
"""Object names that would clash with the mount parameters' prefixes."""
CAMERA_LOCALS = ("position.x", "position.y", "position.z", "roll", "pitch", "yaw")
ROBOT_BASE_LOCALS = ("position.x", "position.y", "position.z", "yaw")
# Columns: the mount frame's axes (forward, left, up) in the optical frame.
R_MOUNT_OPTICAL = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]]).T
# A bracket is placed to about a centimetre and a degree; a robot base to a centimetre and
# two degrees. Scene files may say otherwise (``sigma:`` of a camera or the robot).
DEFAULT_MOUNT_SIGMA: dict[str, float] = {
    **dict.fromkeys(("position.x", "position.y", "position.z"), 0.01),
    **dict.fromkeys(("roll", "pitch"), 0.02),
    "yaw": 0.03,
}


def _rpy(R: FloatArray) -> tuple[float, float, float]:
    roll, pitch, yaw = SO3.from_matrix(R).as_rpy_radians()
    return float(roll), float(pitch), float(yaw)


def camera_mount_values(camera: Camera) -> dict[str, float]:
    """The camera's mount pose as ``{local: value}`` (m, rad)."""
    T = camera.T_world_camera
    R_world_mount = T.rotation().as_matrix() @ R_MOUNT_OPTICAL.T
    p = T.translation()
    roll, pitch, yaw = _rpy(R_world_mount)
    return dict(zip(CAMERA_LOCALS, (*p.tolist(), roll, pitch, yaw), strict=True))


def mount_values_to_T(values: Mapping[str, float]) -> SE3:
    """``T_world_optical`` of a camera whose mount pose is ``values`` (all of CAMERA_LOCALS)."""
    R = SO3.from_rpy_radians(values["roll"], values["pitch"], values["yaw"]).as_matrix()
    p = np.array([values["position.x"], values["position.y"], values["position.z"]])
    return SE3.from_rotation_and_translation(SO3.from_matrix(R @ R_MOUNT_OPTICAL), p)


def camera_with_mount(camera: Camera, values: Mapping[str, float]) -> Camera:
    """``camera`` moved to the mount pose ``values`` (a partial mapping keeps the rest)."""
    full = camera_mount_values(camera) | dict(values)
    return replace(camera, T_world_camera=mount_values_to_T(full))


def robot_base_values(robot: RobotSpec) -> dict[str, float]:
    """The base's mount pose as ``{local: value}`` (m, rad)."""
    p = robot.T_world_base.translation()
    yaw = _rpy(robot.T_world_base.rotation().as_matrix())[2]
    return dict(zip(ROBOT_BASE_LOCALS, (*p.tolist(), yaw), strict=True))


def robot_with_base(robot: RobotSpec, values: Mapping[str, float]) -> RobotSpec:
    """``robot`` with its base moved to ``values`` (a partial mapping keeps the rest)."""
    full = robot_base_values(robot) | dict(values)
    p = np.array([full["position.x"], full["position.y"], full["position.z"]])
    T = SE3.from_rotation_and_translation(SO3.from_z_radians(full["yaw"]), p)
    return replace(robot, T_world_base=T)
