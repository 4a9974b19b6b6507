"""The ``Site`` interface the rest of teletwin codes against, and what it reports.

A site is everything the master must not see directly; the master only gets what the site's
sensors report. :class:`teletwin.sim.sim_site.SimSite` (MuJoCo) is the first implementation;
a real-robot adapter would be another. Every report carries the time it was sampled.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

from teletwin.camera import Camera
from teletwin.geometry import SE3
from teletwin.sim.guard import Verdict
from teletwin.sim.tasks import SiteEvent, TaskState

__all__ = [
    "CameraImage",
    "CommandCounts",
    "GroundTruth",
    "Observation",
    "RgbdFrame",
    "Site",
]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class GroundTruth:
    """True object poses, **for evaluation only**: never feed these to the master's twin.

    Attributes:
        stamp_s: sample time, s.
        T_world_object: object name → true pose (the object's body frame).
    """

    stamp_s: float
    T_world_object: Mapping[str, SE3]


@dataclass(frozen=True)
class CommandCounts:
    """How many commands the site accepted, clamped onto the workspace, and rejected."""

    accepted: int
    clamped: int
    rejected: int


@dataclass(frozen=True)
class Observation:
    """The robot's and the task's sensors, all sampled at ``stamp_s``.

    Attributes:
        stamp_s: sample time, s.
        q_rad, qd_rad_s: (4,) joint positions and velocities.
        T_world_tcp: TCP pose (z = approach direction, y = finger closing axis).
        wrist_wrench_ft: (6,) force (N) and torque (N·m) the environment applies on the
            gripper, in the wrist sensor's frame (gravity of the gripper tared out).
        wrist_force_world_n: (3,) the same force in the world frame, N.
        finger_force_n: (2,) normal force at the left and right finger pads, N.
        gripper_opening_m: gap between the pads, m.
        task: lever, button and fan state.
        ground_truth: true object poses (evaluation only).
        commands: command counts so far.
    """

    stamp_s: float
    q_rad: FloatArray
    qd_rad_s: FloatArray
    T_world_tcp: SE3
    wrist_wrench_ft: FloatArray
    wrist_force_world_n: FloatArray
    finger_force_n: FloatArray
    gripper_opening_m: float
    task: TaskState
    ground_truth: GroundTruth
    commands: CommandCounts


@dataclass(frozen=True)
class CameraImage:
    """One camera frame: (H, W, 3) uint8 RGB, with the camera model it was taken with."""

    stamp_s: float
    camera: Camera
    rgb: npt.NDArray[np.uint8]


@dataclass(frozen=True)
class RgbdFrame:
    """A registered RGB-D frame.

    Attributes:
        rgb: (H, W, 3) uint8.
        depth_m: (H, W) float32 camera-z depth, metres; 0 = no return.
    """

    stamp_s: float
    camera: Camera
    rgb: npt.NDArray[np.uint8]
    depth_m: npt.NDArray[np.float32]


@runtime_checkable
class Site(Protocol):
    """What a remote site offers the master side (through the link)."""

    @property
    def time_s(self) -> float:
        """The site's current time, s."""
        ...

    def step(self) -> None:
        """Advance the site to its clock's current time."""
        ...

    def apply(self, command: object) -> Verdict:
        """Hand a command to the site's guard; bad commands are rejected and counted."""
        ...

    def observe(self) -> Observation:
        """Sample the robot and task sensors now."""
        ...

    def render(self, camera: str) -> CameraImage:
        """A frame of the named camera (``left``, ``right``, ``rgbd`` …) as it sees now."""
        ...

    def rgbd(self) -> RgbdFrame:
        """A registered RGB-D frame of the depth sensor."""
        ...

    def events(self) -> list[SiteEvent]:
        """Events raised since the last call (``fan_on``, ``lever_shut`` …), oldest first."""
        ...
