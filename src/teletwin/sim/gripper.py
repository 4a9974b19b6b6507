"""Finger control of the parallel gripper: position mode with a force cap, or force mode.

Each finger's joint coordinate is the distance of its pad from the gripper's mid-plane
(0 = closed, opening/2 = open), driven by a force motor. Position mode is a PD law on that
distance, capped at the commanded force; force mode closes with the commanded force.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from teletwin.scene import RobotSpec
from teletwin.sim.command import GripperCommand

__all__ = ["FINGER_KD_NS_PER_M", "FINGER_KP_N_PER_M", "finger_forces"]

FloatArray = npt.NDArray[np.float64]

FINGER_KP_N_PER_M = RobotSpec.finger_stiffness_n_per_m
"""Position-mode stiffness per finger, N/m (10 N at 5 mm): the robot's design value."""
FINGER_KD_NS_PER_M = 40.0
"""Position-mode damping per finger, N·s/m (about critical for a 0.05 kg finger + load)."""


def finger_forces(q_m: npt.ArrayLike, qd_m_s: npt.ArrayLike, command: GripperCommand) -> FloatArray:
    """Force (2,) N on each finger joint (positive opens) for ``command``.

    Args:
        q_m: (2,) finger coordinates, m (pad distance from the mid-plane).
        qd_m_s: (2,) their rates, m/s.
    """
    q = np.asarray(q_m, dtype=np.float64)
    qd = np.asarray(qd_m_s, dtype=np.float64)
    f_max = command.force_n
    if command.mode == "force":
        # Close with the set force; a little damping keeps the free fingers from slamming.
        return np.full(2, -f_max) - FINGER_KD_NS_PER_M * 0.25 * qd
    f = FINGER_KP_N_PER_M * (0.5 * command.opening_m - q) - FINGER_KD_NS_PER_M * qd
    return np.minimum(np.maximum(f, -f_max), f_max)
