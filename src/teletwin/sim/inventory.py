"""What a simulated site is made of: bodies, joints and actuators, as plain values.

``teletwin site info`` lists them; reading MuJoCo's model is this package's business, so the
CLI gets a frozen :class:`SiteInventory` instead of the model.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from teletwin.sim._mj import mujoco
from teletwin.sim.sim_site import SimSite

__all__ = ["BodyInfo", "JointInfo", "SiteInventory", "site_inventory"]

JointKind = Literal["free", "ball", "slide", "hinge"]
_JOINT_KINDS: dict[int, JointKind] = {0: "free", 1: "ball", 2: "slide", 3: "hinge"}


@dataclass(frozen=True)
class BodyInfo:
    """One body: its name, mass (kg) and position (3,) in the world frame (m)."""

    name: str
    mass_kg: float
    p_world: tuple[float, float, float]


@dataclass(frozen=True)
class JointInfo:
    """One joint: its name, kind and, for a hinge or a slide, its value (rad or m)."""

    name: str
    kind: JointKind
    value: float | None


@dataclass(frozen=True)
class SiteInventory:
    """The site's bodies (MuJoCo's world body excluded: it is neither listed nor counted),
    joints, actuators and physics time step (s)."""

    bodies: tuple[BodyInfo, ...]
    joints: tuple[JointInfo, ...]
    actuators: tuple[str, ...]
    timestep_s: float


def site_inventory(site: SimSite) -> SiteInventory:
    """The bodies, joints and actuators of ``site`` in its current state."""
    m, d = site.model, site.data
    bodies = tuple(
        BodyInfo(
            name=mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, i),
            mass_kg=float(m.body_mass[i]),
            p_world=(float(d.xpos[i][0]), float(d.xpos[i][1]), float(d.xpos[i][2])),
        )
        for i in range(1, m.nbody)
    )
    joints = []
    for j in range(m.njnt):
        kind = _JOINT_KINDS[int(m.jnt_type[j])]
        value = float(np.asarray(d.qpos)[m.jnt_qposadr[j]]) if kind in ("hinge", "slide") else None
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) or f"joint {j}"
        joints.append(JointInfo(name=name, kind=kind, value=value))
    actuators = tuple(
        mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, a) or f"actuator {a}"
        for a in range(m.nu)
    )
    return SiteInventory(bodies, tuple(joints), actuators, float(m.opt.timestep))
