"""The arm's TCP frame from a position and a hand pitch, and back.

A 4-DOF arm (base yaw + three pitch joints) reaches a TCP *position* with a chosen hand
*pitch*; the rest of the orientation follows (the fingers close along the yawed base's y
axis). Commands on the link carry a full pose; these two functions are the one convention
both sides use to go between the pose and (position, pitch).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from teletwin.errors import SceneError
from teletwin.geometry import SE3, SO3
from teletwin.scene.robot import RobotSpec

__all__ = ["closing_axis_world", "tcp_pitch_rad", "tcp_pose"]


def tcp_pose(spec: RobotSpec, p_world: npt.ArrayLike, pitch_rad: float) -> SE3:
    """``T_world_tcp`` with z the approach direction tilted ``pitch_rad`` below horizontal,
    heading away from the base axis, y horizontal (the fingers' closing axis).

    Raises:
        SceneError: the position is on the base's vertical axis (heading undefined).
    """
    p = np.asarray(p_world, dtype=np.float64)
    T_base = spec.T_world_base
    rel = T_base.inverse().apply(p)
    r = float(np.hypot(rel[0], rel[1]))
    if r < 1e-6:
        raise SceneError(f"TCP target {p.tolist()} lies on the base axis; heading undefined")
    h = float(np.arctan2(rel[1], rel[0]))
    c, s = np.cos(pitch_rad), np.sin(pitch_rad)
    z = np.array([c * np.cos(h), c * np.sin(h), -s])
    y = np.array([-np.sin(h), np.cos(h), 0.0])
    x = np.cross(y, z)
    R_base = np.stack([x, y, z], axis=1)
    R = T_base.rotation().as_matrix() @ R_base
    return SE3.from_rotation_and_translation(SO3.from_matrix(R), p)


def tcp_pitch_rad(spec: RobotSpec, T_world_tcp: SE3) -> float:
    """The hand pitch (rad below the base's horizontal plane) of a TCP pose."""
    z_base = (
        spec.T_world_base.rotation()
        .inverse()
        .apply(T_world_tcp.rotation().apply(np.array([0.0, 0.0, 1.0])))
    )
    return float(np.arcsin(np.clip(-z_base[2], -1.0, 1.0)))


def closing_axis_world(spec: RobotSpec, p_world: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """(3,) the fingers' closing axis (TCP y) for a TCP at ``p_world``: cheap, for 1 kHz.

    The same axis as ``tcp_pose(spec, p, pitch).rotation().as_matrix()[:, 1]`` for any pitch.
    """
    R = spec.base_matrix
    rel = R[:3, :3].T @ (np.asarray(p_world, dtype=np.float64) - R[:3, 3])
    r = float(np.hypot(rel[0], rel[1]))
    if r < 1e-6:
        raise SceneError(f"TCP target {list(p_world)} lies on the base axis; heading undefined")  # type: ignore[arg-type]
    y_base = np.array([-rel[1] / r, rel[0] / r, 0.0])
    return R[:3, :3] @ y_base
