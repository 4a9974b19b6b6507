"""Indices of the arm inside a compiled MuJoCo model, resolved once by name."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from teletwin.errors import SimError
from teletwin.scene import JOINT_NAMES
from teletwin.sim._mj import MjModel, mujoco
from teletwin.sim.robot_mjcf import (
    ARM_ACTUATORS,
    FINGER_ACTUATORS,
    FINGER_JOINTS,
    FT_FORCE_SENSOR,
    FT_SITE,
    FT_TORQUE_SENSOR,
    PAD_GEOMS,
    ROBOT_PREFIX,
    TCP_SITE,
)

__all__ = ["ArmModel"]

IntArray = npt.NDArray[np.int64]


def _id(model: MjModel, kind: Any, name: str) -> int:
    i = mujoco.mj_name2id(model, kind, name)
    if i < 0:
        raise SimError(f"compiled model has no {kind.name} named {name!r}")
    return int(i)


@dataclass(frozen=True)
class ArmModel:
    """Where the arm lives in ``model``: qpos/dof addresses, actuators, sites, sensors.

    Attributes:
        qpos: (4,) qpos addresses of the arm joints.
        dof: (4,) dof addresses of the arm joints.
        act: (4,) actuator ids of the arm motors.
        finger_qpos, finger_dof, finger_act: (2,) the same for the fingers (left, right).
        tcp_site, ft_site: site ids.
        turret_body, gripper_body: body ids (the yawed frame; the F/T sensor's child).
        pad_geoms: (2,) geom ids of the finger pads (left, right).
        ft_force_adr, ft_torque_adr: sensordata addresses of the wrist F/T sensor.
    """

    qpos: IntArray
    dof: IntArray
    act: IntArray
    finger_qpos: IntArray
    finger_dof: IntArray
    finger_act: IntArray
    tcp_site: int
    ft_site: int
    turret_body: int
    gripper_body: int
    pad_geoms: IntArray
    ft_force_adr: int
    ft_torque_adr: int

    @staticmethod
    def from_model(model: MjModel) -> ArmModel:
        J, A = mujoco.mjtObj.mjOBJ_JOINT, mujoco.mjtObj.mjOBJ_ACTUATOR
        arm_j = [_id(model, J, f"{ROBOT_PREFIX}{n}") for n in JOINT_NAMES]
        fin_j = [_id(model, J, n) for n in FINGER_JOINTS]
        S = mujoco.mjtObj.mjOBJ_SENSOR
        return ArmModel(
            qpos=np.array([model.jnt_qposadr[j] for j in arm_j]),
            dof=np.array([model.jnt_dofadr[j] for j in arm_j]),
            act=np.array([_id(model, A, n) for n in ARM_ACTUATORS]),
            finger_qpos=np.array([model.jnt_qposadr[j] for j in fin_j]),
            finger_dof=np.array([model.jnt_dofadr[j] for j in fin_j]),
            finger_act=np.array([_id(model, A, n) for n in FINGER_ACTUATORS]),
            tcp_site=_id(model, mujoco.mjtObj.mjOBJ_SITE, TCP_SITE),
            ft_site=_id(model, mujoco.mjtObj.mjOBJ_SITE, FT_SITE),
            turret_body=_id(model, mujoco.mjtObj.mjOBJ_BODY, f"{ROBOT_PREFIX}turret"),
            gripper_body=_id(model, mujoco.mjtObj.mjOBJ_BODY, f"{ROBOT_PREFIX}gripper"),
            pad_geoms=np.array([_id(model, mujoco.mjtObj.mjOBJ_GEOM, n) for n in PAD_GEOMS]),
            ft_force_adr=int(model.sensor_adr[_id(model, S, FT_FORCE_SENSOR)]),
            ft_torque_adr=int(model.sensor_adr[_id(model, S, FT_TORQUE_SENSOR)]),
        )
