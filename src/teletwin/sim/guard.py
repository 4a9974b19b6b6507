"""The site's command guard: validate, clamp to the workspace, rate-limit, hold.

The site never trusts the link (DESIGN §10). A command with a NaN, an out-of-range value,
an old time stamp or a target far outside the workspace is rejected and counted, and the
arm keeps its current target. A target slightly outside the workspace is clamped onto it.
The impedance anchor then moves towards the accepted goal no faster than the speed limit,
so no command makes the arm jump.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from teletwin.scene import RobotSpec
from teletwin.sim.command import ArmCommand, GripperCommand
from teletwin.sim.impedance import ImpedanceGains

__all__ = ["CommandStats", "GuardLimits", "Verdict", "Workspace", "check_command", "step_toward"]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Workspace:
    """Reachable TCP region: an axis-aligned box and the wrist's reach shell.

    Attributes:
        box_min_world, box_max_world: (3,) box corners, m.
        shoulder_world: (3,) shoulder point, m.
        wrist_min_m, wrist_max_m: allowed shoulder-to-wrist distance, m.
        hand_m: wrist-to-TCP length, m (the hand lies in the vertical plane through the
            shoulder and the target, tilted by the commanded pitch).
    """

    box_min_world: FloatArray
    box_max_world: FloatArray
    shoulder_world: FloatArray
    wrist_min_m: float
    wrist_max_m: float
    hand_m: float

    @staticmethod
    def from_robot(spec: RobotSpec, *, floor_z_m: float = 0.0) -> Workspace:
        base = spec.T_world_base.translation()
        reach = spec.reach_m + spec.hand_m
        lo = base - np.array([reach, reach, 0.0])
        hi = base + np.array([reach, reach, spec.shoulder_height_m + reach])
        lo[2] = floor_z_m + 0.02
        return Workspace(
            box_min_world=lo,
            box_max_world=hi,
            shoulder_world=spec.shoulder_world,
            wrist_min_m=0.25 * spec.reach_m,
            wrist_max_m=0.97 * spec.reach_m,
            hand_m=spec.hand_m,
        )

    def clamp(self, p_world: npt.ArrayLike, pitch_rad: float) -> FloatArray:
        """The nearest point of the workspace to ``p_world`` (box, then reach shell)."""
        p = np.minimum(np.maximum(np.asarray(p_world, dtype=np.float64), self.box_min_world),
                       self.box_max_world)  # fmt: skip
        rel = p - self.shoulder_world
        heading = math.atan2(rel[1], rel[0]) if math.hypot(rel[0], rel[1]) > 1e-9 else 0.0
        hand = self.hand_m * np.array(
            [math.cos(pitch_rad) * math.cos(heading), math.cos(pitch_rad) * math.sin(heading),
             -math.sin(pitch_rad)]
        )  # fmt: skip
        wrist = p - hand - self.shoulder_world
        r = float(np.linalg.norm(wrist))
        r_new = min(max(r, self.wrist_min_m), self.wrist_max_m)
        if r > 1e-9 and r_new != r:
            p = self.shoulder_world + wrist * (r_new / r) + hand
        return np.minimum(np.maximum(p, self.box_min_world), self.box_max_world)


@dataclass(frozen=True)
class GuardLimits:
    """What the guard accepts.

    Attributes:
        clamp_tolerance_m: targets farther than this outside the workspace are rejected.
        pitch_range_rad: allowed hand pitch.
        max_speed_m_s, max_pitch_rate_rad_s: rate limit of the impedance anchor.
        max_stiffness_n_per_m, max_force_limit_n: largest gains a command may set.
        max_stamp_lead_s: a command stamped more than this ahead of the site's time is
            rejected: accepted, it would make every later command "out of order".
    """

    clamp_tolerance_m: float = 0.10
    pitch_range_rad: tuple[float, float] = (-math.pi / 2, math.pi)
    max_speed_m_s: float = 0.30
    max_pitch_rate_rad_s: float = 1.5
    max_stiffness_n_per_m: float = 5000.0
    max_force_limit_n: float = 80.0
    max_stamp_lead_s: float = 1.0


@dataclass(frozen=True)
class Verdict:
    """The guard's answer: accepted or not, why, and the (possibly clamped) goal."""

    accepted: bool
    reason: str
    p_goal_world: FloatArray | None = None
    clamped: bool = False


@dataclass
class CommandStats:
    """Counts of commands by outcome (mutable, owned by the site)."""

    accepted: int = 0
    clamped: int = 0
    rejected: int = 0
    reasons: Counter[str] = field(default_factory=Counter)

    def record(self, verdict: Verdict) -> None:
        if verdict.accepted:
            self.accepted += 1
            self.clamped += int(verdict.clamped)
        else:
            self.rejected += 1
            self.reasons[verdict.reason] += 1


def _real(value: object) -> float | None:
    """``value`` as a float if it is one real number (not a bool), else None; may be ±inf/NaN."""
    if isinstance(value, bool | np.bool_) or not isinstance(
        value, int | float | np.integer | np.floating
    ):
        return None
    try:
        return float(value)
    except OverflowError:  # an int beyond float range
        return None


def _finite(value: object) -> float | None:
    """``value`` as a float if it is one finite real number, else None."""
    v = _real(value)
    return v if v is not None and math.isfinite(v) else None


def _point(value: object) -> FloatArray | None:
    """``value`` as a (3,) finite float64 point, or None (bools and strings are not numbers)."""
    if isinstance(value, str | bytes):
        return None
    try:
        with np.errstate(all="ignore"):
            p = np.asarray(value, dtype=np.float64).reshape(3)
            raw = np.asarray(value)
    except (TypeError, ValueError, OverflowError):
        return None
    if raw.dtype.kind not in "iuf" or not bool(np.all(np.isfinite(p))):
        return None
    return p


def _gains_ok(g: ImpedanceGains, limits: GuardLimits) -> bool:
    return bool(
        np.all(g.stiffness_n_per_m <= limits.max_stiffness_n_per_m)
        and g.force_limit_n <= limits.max_force_limit_n
    )


def check_command(
    cmd: object,
    spec: RobotSpec,
    workspace: Workspace,
    limits: GuardLimits,
    *,
    now_s: float,
    last_stamp_s: float,
) -> Verdict:
    """Validate one command from outside; never raises, whatever ``cmd`` holds.

    Accepted commands have a finite ``stamp_s`` no older than ``last_stamp_s`` and at most
    ``max_stamp_lead_s`` ahead of ``now_s`` (site time), an ``expires_s`` (a number, ``inf``
    = never) not before ``now_s``, a finite pitch within ``limits``, a bool ``hold``, a
    :class:`GripperCommand` (or None) whose mode is known and whose opening and force are
    finite and within the robot's range, an :class:`ImpedanceGains` (or None) within
    ``limits``, and (unless holding) a target of 3 finite numbers within
    ``clamp_tolerance_m`` of the workspace. So no NaN and no inf but the expiry's ever
    reaches the arm. Everything else is a rejected :class:`Verdict` whose reason names the
    field (a fixed text per check, so that counting reasons stays bounded). Nothing here
    changes state: the caller records ``stamp_s`` as ``last_stamp_s`` only when accepted.
    """
    if not isinstance(cmd, ArmCommand):
        return Verdict(False, f"not an ArmCommand: {type(cmd).__name__}")
    stamp_s, pitch_rad = _finite(cmd.stamp_s), _finite(cmd.pitch_rad)
    expires_s = _real(cmd.expires_s)
    if stamp_s is None:
        return Verdict(False, "stamp_s is not a finite number")
    if pitch_rad is None:
        return Verdict(False, "pitch_rad is not a finite number")
    if expires_s is None or math.isnan(expires_s):
        return Verdict(False, "expires_s is not a number (inf = never)")
    if stamp_s < last_stamp_s:
        return Verdict(False, "out of order (older than the last accepted command)")
    if stamp_s > now_s + limits.max_stamp_lead_s:
        return Verdict(False, f"stamp_s more than {limits.max_stamp_lead_s} s ahead of the site")
    if expires_s < now_s:
        return Verdict(False, "expired")
    if not isinstance(cmd.hold, bool | np.bool_):
        return Verdict(False, f"hold must be a bool, got {type(cmd.hold).__name__}")
    g = cmd.gripper
    if g is not None:
        if not isinstance(g, GripperCommand):
            return Verdict(False, f"gripper is not a GripperCommand: {type(g).__name__}")
        opening_m, force_n = _finite(g.opening_m), _finite(g.force_n)
        if (
            not isinstance(g.mode, str)
            or g.mode not in ("position", "force")
            or opening_m is None
            or force_n is None
        ):
            return Verdict(False, "gripper: unknown mode or non-finite value")
        if not 0.0 <= opening_m <= spec.gripper_max_opening_m:
            return Verdict(False, f"gripper opening outside [0, {spec.gripper_max_opening_m}] m")
        if not 0.0 <= force_n <= spec.finger_force_limit_n:
            return Verdict(False, f"gripper force outside [0, {spec.finger_force_limit_n}] N")
    if cmd.gains is not None:
        if not isinstance(cmd.gains, ImpedanceGains):
            return Verdict(False, f"gains are not ImpedanceGains: {type(cmd.gains).__name__}")
        if not _gains_ok(cmd.gains, limits):
            return Verdict(False, "gains above the site's limits")
    if not limits.pitch_range_rad[0] <= pitch_rad <= limits.pitch_range_rad[1]:
        return Verdict(False, f"pitch outside {limits.pitch_range_rad} rad")
    if cmd.hold:
        return Verdict(True, "hold")
    p = _point(cmd.p_world)
    if p is None:
        return Verdict(False, "p_world is not 3 finite numbers")
    with np.errstate(all="ignore"):  # a target near 1e308 overflows the distance: rejected
        clamped = workspace.clamp(p, pitch_rad)
        off = float(np.linalg.norm(clamped - p))
    if not off <= limits.clamp_tolerance_m:
        return Verdict(
            False, f"target more than {limits.clamp_tolerance_m} m outside the workspace"
        )
    return Verdict(True, "ok", p_goal_world=clamped, clamped=off > 1e-9)


def step_toward(current: FloatArray, goal: FloatArray, max_step: float) -> FloatArray:
    """Move ``current`` towards ``goal`` by at most ``max_step`` (Euclidean)."""
    delta = goal - current
    n = math.sqrt(float(delta @ delta))
    if n <= max_step:
        return goal.copy()
    return current + delta * (max_step / n)
