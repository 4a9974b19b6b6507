"""Commands the site accepts: a Cartesian target for the arm, and one for the gripper.

Commands come from outside (the link), so they are *not* validated on construction: the
site's guard (:mod:`teletwin.sim.guard`) checks every field, rejects and counts bad ones.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy.typing as npt

from teletwin.sim.impedance import ImpedanceGains

__all__ = ["ArmCommand", "GripperCommand", "GripperMode"]

GripperMode = Literal["position", "force"]


@dataclass(frozen=True)
class GripperCommand:
    """Finger command.

    Attributes:
        mode: ``"position"``: drive the pad gap to ``opening_m``, pushing with at most
            ``force_n`` per finger; ``"force"``: close with ``force_n`` per finger.
        opening_m: pad gap target, m (position mode).
        force_n: force per finger, N.
    """

    mode: GripperMode = "position"
    opening_m: float = 0.08
    force_n: float = 10.0


@dataclass(frozen=True)
class ArmCommand:
    """A Cartesian impedance target for the TCP.

    Attributes:
        stamp_s: time the command was produced, s (older than the last accepted → dropped).
        p_world: (3,) TCP target in the world frame, m.
        pitch_rad: hand angle below the horizontal, rad (π/2 = pointing down).
        gripper: finger command, or None to keep the current one.
        gains: new impedance gains, or None to keep the current ones.
        hold: hold the current measured pose instead (``p_world`` is ignored).
        expires_s: the site stops following this command after this time and holds.
    """

    stamp_s: float
    p_world: npt.ArrayLike = (0.5, 0.0, 0.45)
    pitch_rad: float = math.pi / 2
    gripper: GripperCommand | None = None
    gains: ImpedanceGains | None = None
    hold: bool = False
    expires_s: float = math.inf
