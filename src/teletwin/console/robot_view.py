"""The robot as boxes for the 3D view: the phantom from the phantom TCP, the ghost from the
delayed measured joints.

Each of the arm's four links (base column, upper arm, forearm, hand) is a box between two
consecutive link frames of :func:`~teletwin.scene.robot.forward_kinematics`, and the
gripper is two finger boxes either side of the TCP along its closing axis (TCP y).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from teletwin.scene import RobotSpec, forward_kinematics, inverse_kinematics

__all__ = ["LINK_BOXES", "RobotPose", "robot_pose", "robot_pose_from_tcp"]

FloatArray = npt.NDArray[np.float64]

LINK_BOXES: tuple[str, ...] = ("base", "upper_arm", "forearm", "hand", "finger_l", "finger_r")
_WIDTH_M = (0.10, 0.07, 0.06, 0.05)
_FINGER_M = (0.012, 0.02, 0.05)  # thickness along the closing axis, width, length


@dataclass(frozen=True)
class RobotPose:
    """Boxes of one robot drawing.

    Attributes:
        dims_m: (6, 3) box sizes along their own x, y, z, m (:data:`LINK_BOXES` order).
        positions_world: (6, 3) box centres, m.
        wxyz: (6, 4) box orientations.
        tcp_world: (3,) TCP position, m.
    """

    dims_m: FloatArray
    positions_world: FloatArray
    wxyz: FloatArray
    tcp_world: FloatArray


def robot_pose(spec: RobotSpec, q_rad: npt.ArrayLike, opening_m: float) -> RobotPose:
    """Boxes of the arm at joints ``q_rad`` (4,) with the fingers ``opening_m`` apart."""
    Ts = forward_kinematics(spec, q_rad)
    M = Ts.as_matrix()  # (5, 4, 4)
    lengths = spec.link_lengths_m
    dims, pos, rot = [], [], []
    for i in range(4):
        w = _WIDTH_M[i]
        dims.append((w, w, lengths[i]))
        pos.append(0.5 * (M[i, :3, 3] + M[i + 1, :3, 3]))
        rot.append(M[i, :3, :3])
    tcp = M[4]
    half = 0.5 * max(float(opening_m), 0.0) + 0.5 * _FINGER_M[0]
    for sign in (1.0, -1.0):
        dims.append(_FINGER_M)
        centre = (
            tcp[:3, 3]
            + sign * half * tcp[:3, 1]
            + (spec.finger_tip_m - 0.5 * _FINGER_M[2]) * tcp[:3, 2]
        )
        pos.append(centre)
        rot.append(tcp[:3, :3])
    from teletwin.geometry import SO3

    wxyz = SO3.from_matrix(np.stack(rot)).wxyz
    return RobotPose(
        np.asarray(dims, dtype=np.float64),
        np.asarray(pos, dtype=np.float64),
        np.asarray(wxyz, dtype=np.float64),
        tcp[:3, 3].copy(),
    )


def robot_pose_from_tcp(
    spec: RobotSpec, p_world_tcp: npt.ArrayLike, pitch_rad: float, opening_m: float
) -> RobotPose | None:
    """Boxes of the arm whose TCP is at ``p_world_tcp`` with hand pitch ``pitch_rad`` (IK);
    None when out of reach."""
    q = inverse_kinematics(spec, p_world_tcp, pitch_rad)
    if q is None:
        return None
    return robot_pose(spec, q, opening_m)
