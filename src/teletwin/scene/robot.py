"""The robot's design data: mount pose, arm kinematics, limits; forward/inverse kinematics.

The 4-DOF arm of Oyama/Zhu: base yaw, shoulder pitch, elbow pitch, wrist pitch, and a
parallel gripper. Both the site simulator (MJCF) and the master's twin (phantom robot) build
the robot from this module, so it is pure numpy (no MuJoCo).

Kinematic chain (all pitch axes are the yawed base's y axis)::

    T_world_tcp = T_world_base · Rz(q0) · Tz(h) · Ry(q1) · Tz(L1) · Ry(q2) · Tz(L2)
                  · Ry(q3) · Tz(L3)

At q = 0 the arm points straight up; a positive pitch leans the following links forward
(towards the base's +x). Every link frame has its z axis along the link; the TCP frame's z
is the approach direction of the gripper and its y the fingers' closing axis. The hand
pitch ``ψ = q1 + q2 + q3 − π/2`` is the angle of the hand below the horizontal (π/2: the
gripper points straight down).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from functools import cached_property
from typing import Any

import numpy as np
import numpy.typing as npt

from teletwin.errors import SceneError
from teletwin.geometry import SE3, SO3
from teletwin.scene.fields import check_keys, number, vector
from teletwin.scene.markers import Marker, parse_markers

__all__ = [
    "JOINT_NAMES",
    "LINK_NAMES",
    "RobotSpec",
    "forward_kinematics",
    "hand_pitch_rad",
    "inverse_kinematics",
    "parse_robot",
]

FloatArray = npt.NDArray[np.float64]

JOINT_NAMES = ("base_yaw", "shoulder_pitch", "elbow_pitch", "wrist_pitch")
LINK_NAMES = ("base", "upper_arm", "forearm", "hand", "tcp")

_DEG = np.pi / 180.0


@dataclass(frozen=True)
class RobotSpec:
    """Arm dimensions (m), masses (kg), limits and the mount pose ``T_world_base``.

    Attributes:
        T_world_base: mount pose of the base (z up along the yaw axis).
        shoulder_height_m, upper_arm_m, forearm_m: link lengths h, L1, L2.
        hand_m: wrist axis to TCP (between the finger pads), L3.
        gripper_max_opening_m: finger pad gap when fully open.
        joint_lower_rad, joint_upper_rad: (4,) position limits.
        joint_speed_limit_rad_s: (4,) speed limits.
        joint_torque_limit_nm: (4,) actuator torque limits.
        link_mass_kg: (4,) masses of the upper arm, forearm, hand and gripper.
        finger_force_limit_n: largest force a finger actuator applies.
        finger_speed_m_s: finger travel speed in position mode.
        finger_stiffness_n_per_m: position-mode servo stiffness per finger: in series with
            a grasped object's contact stiffness, it sets the grip force of a commanded
            opening (the twin's virtual force uses it).
        finger_tip_m: how far the fingertips reach beyond the TCP along the approach axis.
        markers: fiducials fixed to the base (the pedestal, which does not turn with q0),
            posed in the base frame.
    """

    T_world_base: SE3
    shoulder_height_m: float = 0.30
    upper_arm_m: float = 0.45
    forearm_m: float = 0.40
    hand_m: float = 0.16
    gripper_max_opening_m: float = 0.10
    joint_lower_rad: tuple[float, float, float, float] = (
        -170 * _DEG, -100 * _DEG, -10 * _DEG, -120 * _DEG,
    )  # fmt: skip
    joint_upper_rad: tuple[float, float, float, float] = (
        170 * _DEG, 110 * _DEG, 150 * _DEG, 120 * _DEG,
    )  # fmt: skip
    joint_speed_limit_rad_s: tuple[float, float, float, float] = (1.5, 1.5, 2.0, 3.0)
    joint_torque_limit_nm: tuple[float, float, float, float] = (40.0, 90.0, 50.0, 15.0)
    link_mass_kg: tuple[float, float, float, float] = (2.0, 1.2, 0.5, 0.4)
    finger_force_limit_n: float = 20.0
    finger_speed_m_s: float = 0.10
    finger_stiffness_n_per_m: float = 2000.0
    finger_tip_m: float = 0.025
    markers: tuple[Marker, ...] = ()

    def __post_init__(self) -> None:
        for name in ("shoulder_height_m", "upper_arm_m", "forearm_m", "hand_m"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise SceneError(f"robot.{name} must be > 0 m, got {v}")
        if not (np.isfinite(self.gripper_max_opening_m) and self.gripper_max_opening_m > 0):
            raise SceneError(
                f"robot.gripper_max_opening_m must be > 0 m, got {self.gripper_max_opening_m}"
            )
        lo, hi = np.asarray(self.joint_lower_rad), np.asarray(self.joint_upper_rad)
        if lo.shape != (4,) or hi.shape != (4,) or not np.all(lo < hi):
            raise SceneError(f"robot joint limits must be 4 pairs lower < upper, got {lo}, {hi}")
        for name in ("joint_speed_limit_rad_s", "joint_torque_limit_nm", "link_mass_kg"):
            v = np.asarray(getattr(self, name), dtype=np.float64)
            if v.shape != (4,) or not np.all(np.isfinite(v) & (v > 0)):
                raise SceneError(f"robot.{name} must be 4 positive numbers, got {v}")

    @cached_property
    def base_matrix(self) -> FloatArray:
        """(4, 4) ``T_world_base`` as a matrix, computed once (for 1 kHz loops)."""
        return self.T_world_base.as_matrix()

    @property
    def link_lengths_m(self) -> FloatArray:
        """(4,) h, L1, L2, L3 in metres."""
        return np.array([self.shoulder_height_m, self.upper_arm_m, self.forearm_m, self.hand_m])

    @property
    def reach_m(self) -> float:
        """Largest distance from the shoulder axis to the wrist axis, metres."""
        return self.upper_arm_m + self.forearm_m

    @property
    def shoulder_world(self) -> FloatArray:
        """(3,) shoulder axis point in the world frame, metres."""
        return self.T_world_base.apply(np.array([0.0, 0.0, self.shoulder_height_m]))

    def home_tcp_world(self) -> FloatArray:
        """(3,) TCP position of :meth:`home_q`: 0.45 m in front of the base, 0.65 m up."""
        return self.T_world_base.apply(np.array([0.45, 0.0, 0.65]))

    def home_q(self) -> FloatArray:
        """(4,) a comfortable posture: elbow up, hand pointing down in front of the base."""
        q = inverse_kinematics(self, self.home_tcp_world(), np.pi / 2)
        if q is None:
            raise SceneError(f"robot: the home pose {self.home_tcp_world()} is out of reach")
        return q


def _ry(angle: float) -> FloatArray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def forward_kinematics(spec: RobotSpec, q: npt.ArrayLike) -> SE3:
    """Link frames of the arm at joint angles ``q``.

    Args:
        q: (4,) joint angles, rad, in :data:`JOINT_NAMES` order.

    Returns:
        A batch SE3 of shape (5,): ``Ts_world_link`` for :data:`LINK_NAMES`
        (base after yaw, upper arm at the shoulder axis, forearm at the elbow, hand at the
        wrist, TCP).
    """
    qa = np.asarray(q, dtype=np.float64).reshape(4)
    h, l1, l2, l3 = spec.link_lengths_m
    T = spec.T_world_base.as_matrix()
    c, s = np.cos(qa[0]), np.sin(qa[0])
    step = np.eye(4)
    step[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    frames = [T @ step]
    offsets = (h, l1, l2, l3)
    for i in range(4):
        local = np.eye(4)
        if i < 3:
            local[:3, :3] = _ry(qa[i + 1])
        local[2, 3] = offsets[i]
        frames.append(frames[-1] @ local)
    return SE3.from_matrix(np.stack(frames))


def hand_pitch_rad(q: npt.ArrayLike) -> float:
    """Angle of the hand below the base's horizontal plane, rad (π/2 = pointing down)."""
    qa = np.asarray(q, dtype=np.float64).reshape(4)
    return float(qa[1] + qa[2] + qa[3] - np.pi / 2)


def inverse_kinematics(
    spec: RobotSpec,
    p_world_tcp: npt.ArrayLike,
    pitch_rad: float,
    *,
    yaw_hint_rad: float = 0.0,
) -> FloatArray | None:
    """Joint angles placing the TCP at ``p_world_tcp`` with hand pitch ``pitch_rad``.

    The elbow-up solution (q2 ≥ 0). Returns None when the wrist point is out of reach.
    Joint limits are not checked; :func:`forward_kinematics` of the answer reproduces
    the target exactly when it is reachable.

    Args:
        p_world_tcp: (3,) target TCP position, metres.
        pitch_rad: hand angle below the horizontal, rad.
        yaw_hint_rad: base yaw used when the target lies on the yaw axis.
    """
    h, l1, l2, l3 = spec.link_lengths_m
    p = spec.T_world_base.inverse().apply(np.asarray(p_world_tcp, dtype=np.float64))
    r_xy = float(np.hypot(p[0], p[1]))
    yaw = float(np.arctan2(p[1], p[0])) if r_xy > 1e-9 else yaw_hint_rad
    # Planar problem in the yawed (forward, up) plane, measured from the shoulder.
    forward, up = r_xy, float(p[2]) - h
    w_f = forward - l3 * np.cos(pitch_rad)
    w_u = up + l3 * np.sin(pitch_rad)
    d2 = w_f * w_f + w_u * w_u
    c2 = (d2 - l1 * l1 - l2 * l2) / (2 * l1 * l2)
    if not -1.0 <= c2 <= 1.0:
        return None
    q2 = float(np.arccos(c2))
    alpha = float(np.arctan2(w_f, w_u))  # direction to the wrist, from vertical
    q1 = alpha - float(np.arctan2(l2 * np.sin(q2), l1 + l2 * np.cos(q2)))
    q3 = pitch_rad + np.pi / 2 - q1 - q2
    return np.array([yaw, q1, q2, q3])


_FIELDS = ("shoulder_height_m", "upper_arm_m", "forearm_m", "hand_m", "gripper_max_opening_m")


def parse_robot(raw: Mapping[str, Any] | None, where: str) -> RobotSpec:
    """Validate the ``robot:`` section of a scene file.

    Raises:
        SceneError: naming ``where`` (file and field) and what is expected.
    """
    if raw is None:
        return RobotSpec(T_world_base=SE3.identity())
    if not isinstance(raw, Mapping):
        raise SceneError(f"{where}: robot must be a mapping, got {type(raw).__name__}")
    # ``sigma`` (of the robot.base.* parameters) is the scene's; see teletwin.scene.loader.
    check_keys(raw, {"base_position", "base_yaw", "markers", "sigma", *_FIELDS}, where)
    p = vector(raw.get("base_position", [0.0, 0.0, 0.0]), 3, f"{where}.base_position")
    yaw = number(raw.get("base_yaw", 0.0), f"{where}.base_yaw")
    values = {k: number(raw[k], f"{where}.{k}", positive=True) for k in _FIELDS if k in raw}
    T = SE3.from_rotation_and_translation(SO3.from_z_radians(yaw), p)
    markers = parse_markers(raw.get("markers"), f"{where}.markers", on_robot=True)
    return replace(RobotSpec(T_world_base=T, markers=markers), **values)
