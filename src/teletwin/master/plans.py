"""Task plans in the twin: approach, grasp, pull, press, lift — as timed waypoints.

Everything here is computed from the *twin* (the nominal scene improved by calibration and
perception), never from the true world: a plan is as good as the twin is. A plan is a list
of :class:`Waypoint` (TCP position, hand pitch, gripper opening and force, duration); the
operator moves between waypoints along minimum-jerk profiles.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from teletwin.errors import MissionError
from teletwin.scene import Scene, tcp_pose

__all__ = [
    "Plan",
    "Waypoint",
    "ball_grasp_plan",
    "button_press_plan",
    "grip_opening_m",
    "lever_pull_plan",
    "min_jerk",
]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Waypoint:
    """Reach ``p_world`` (m) with hand pitch ``pitch_rad`` over ``duration_s``; the gripper
    goes to ``gripper_m`` with at most ``grip_force_n`` per finger."""

    label: str
    p_world: tuple[float, float, float]
    pitch_rad: float
    gripper_m: float
    duration_s: float
    grip_force_n: float = 10.0


def _wp(
    label: str, p: npt.ArrayLike, pitch: float, gripper: float, dt: float, f: float = 10.0
) -> Waypoint:
    a = np.asarray(p, dtype=np.float64)
    return Waypoint(label, (float(a[0]), float(a[1]), float(a[2])), pitch, gripper, dt, f)


def min_jerk(s: float) -> float:
    """Minimum-jerk blend 10s³ − 15s⁴ + 6s⁵ on s ∈ [0, 1]."""
    s = min(max(s, 0.0), 1.0)
    return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)


@dataclass(frozen=True)
class Plan:
    """Waypoints from a start pose; :meth:`at` gives the target at a time since the start."""

    start_p_world: tuple[float, float, float]
    start_pitch_rad: float
    start_gripper_m: float
    waypoints: tuple[Waypoint, ...]

    @property
    def duration_s(self) -> float:
        return sum(w.duration_s for w in self.waypoints)

    def at(self, t_s: float) -> tuple[FloatArray, float, float, float, str]:
        """(position, pitch, gripper, grip force, label) at ``t_s`` after the plan's start."""
        p0 = np.array(self.start_p_world)
        pitch0, g0, f0, label = self.start_pitch_rad, self.start_gripper_m, 10.0, "start"
        t = t_s
        for w in self.waypoints:
            p1 = np.array(w.p_world)
            if t <= w.duration_s:
                b = min_jerk(t / w.duration_s) if w.duration_s > 0 else 1.0
                return (
                    p0 + b * (p1 - p0),
                    pitch0 + b * (w.pitch_rad - pitch0),
                    g0 + b * (w.gripper_m - g0),
                    w.grip_force_n,
                    w.label,
                )
            t -= w.duration_s
            p0, pitch0, g0, f0, label = p1, w.pitch_rad, w.gripper_m, w.grip_force_n, w.label
        return p0, pitch0, g0, f0, label

    def then(self, other: Sequence[Waypoint]) -> Plan:
        return Plan(
            self.start_p_world,
            self.start_pitch_rad,
            self.start_gripper_m,
            (*self.waypoints, *other),
        )

    def end(self) -> tuple[FloatArray, float, float]:
        p, pitch, g, _, _ = self.at(self.duration_s + 1.0)
        return p, pitch, g


def _duration(a: npt.ArrayLike, b: npt.ArrayLike, speed_m_s: float, minimum_s: float) -> float:
    # A minimum-jerk move peaks at 1.875 × its mean speed.
    d = float(np.linalg.norm(np.asarray(b) - np.asarray(a)))
    return max(minimum_s, 1.875 * d / speed_m_s)


def lever_pull_plan(
    twin: Scene,
    *,
    start: tuple[FloatArray, float, float],
    lever: str = "lever",
    grasp_fraction: float = 0.75,
    angle_to_rad: float = math.radians(65.0),
    speed_m_s: float = 0.15,
    pull_s: float = 3.0,
) -> Plan:
    """Grasp the lever's handle near its tip, swing it down about the hinge, let go.

    The hand stays horizontal (pitch 0) and closes across the handle; the pull follows the
    arc of the grasp point about the twin's hinge axis in 10 steps.
    """
    spec = twin.robot
    o = twin.objects[lever]
    root = twin.feature(f"{lever}.handle_root").p_world
    R = twin.T_world_object(lever).rotation().as_matrix()
    s = grasp_fraction * o.values["length"]

    def grasp(theta: float) -> FloatArray:
        return root + s * (R @ np.array([math.sin(theta), 0.0, math.cos(theta)]))

    g0 = grasp(0.0)
    z = tcp_pose(spec, g0, 0.0).rotation().as_matrix()[:, 2]
    pre = g0 - 0.12 * z
    p_start = start[0]
    wps = [
        _wp("approach lever", pre, 0.0, 0.07, _duration(p_start, pre, speed_m_s, 1.5)),
        _wp("reach handle", g0, 0.0, 0.07, _duration(pre, g0, 0.5 * speed_m_s, 1.0)),
        _wp("grasp handle", g0, 0.0, 0.0, 0.8, 20.0),
    ]
    steps = 10
    for k in range(1, steps + 1):
        th = angle_to_rad * k / steps
        wps.append(_wp("pull lever", grasp(th), 0.0, 0.0, pull_s / steps, 20.0))
    end = grasp(angle_to_rad)
    z_end = tcp_pose(spec, end, 0.0).rotation().as_matrix()[:, 2]
    wps += [
        _wp("release lever", end, 0.0, 0.07, 0.6),
        _wp("back off", end - 0.12 * z_end, 0.0, 0.07, 1.2),
    ]
    return Plan(tuple(p_start.tolist()), start[1], start[2], tuple(wps))  # type: ignore[arg-type]


def button_press_plan(
    twin: Scene,
    *,
    start: tuple[FloatArray, float, float],
    button: str = "fan_button",
    press_m: float = 0.012,
    speed_m_s: float = 0.15,
) -> Plan:
    """Push the button along its axis with the closed fingertips ``press_m`` past its face."""
    spec = twin.robot
    centre = twin.feature(f"{button}.center").p_world
    n = twin.expand(button).joints[0].T_world_joint.rotation().as_matrix()[:, 2]

    def tcp_for(tip: FloatArray) -> FloatArray:
        # The fingertips sit finger_tip_m beyond the TCP along the hand's approach axis.
        p = tip.copy()
        for _ in range(3):
            z = tcp_pose(spec, p, 0.0).rotation().as_matrix()[:, 2]
            p = tip - spec.finger_tip_m * z
        return p

    before = tcp_for(centre + 0.08 * n)
    touch = tcp_for(centre + 0.005 * n)
    pressed = tcp_for(centre - press_m * n)
    p_start = start[0]
    wps = (
        _wp("approach button", before, 0.0, 0.0, _duration(p_start, before, speed_m_s, 1.5)),
        _wp("touch button", touch, 0.0, 0.0, 1.0),
        _wp("press button", pressed, 0.0, 0.0, 0.8),
        _wp("hold button", pressed, 0.0, 0.0, 0.5),
        _wp("release button", before, 0.0, 0.0, 1.0),
    )
    return Plan(tuple(p_start.tolist()), start[1], start[2], wps)  # type: ignore[arg-type]


def grip_opening_m(
    twin: Scene, *, radius_m: float, stiffness_n_per_m: float, force_n: float
) -> float:
    """The opening that squeezes a ball of ``radius_m`` with ``force_n`` per finger.

    Each finger's position servo (stiffness k_f) is in series with the ball's contact
    stiffness K: the pads stop at penetration Δl = F / K, and the servo needs a further
    F / k_f to push with F, so the target is ``2 (r − F/K − F/k_f)``.
    """
    kf = twin.robot.finger_stiffness_n_per_m
    g = 2.0 * (radius_m - force_n / stiffness_n_per_m - force_n / kf)
    if g < 0:
        raise MissionError(f"grip of {force_n} N needs a negative opening for r={radius_m} m")
    return g


def ball_grasp_plan(
    twin: Scene,
    *,
    start: tuple[FloatArray, float, float],
    ball: str = "ball",
    grip_force_n: float = 6.0,
    lift_m: float = 0.05,
    settle_s: float = 1.5,
    hold_s: float = 6.0,
    speed_m_s: float = 0.12,
) -> Plan:
    """From above: open, descend around the twin's ball, squeeze, lift ``lift_m``, hold."""
    o = twin.objects[ball]
    c = twin.T_world_object(ball).translation()
    r = o.values["radius"]
    opening = min(twin.robot.gripper_max_opening_m * 0.95, 2 * r + 0.025)
    squeeze = grip_opening_m(
        twin, radius_m=r, stiffness_n_per_m=o.stiffness_n_per_m, force_n=grip_force_n
    )
    down = math.pi / 2
    above = c + np.array([0.0, 0.0, 0.12])
    lifted = c + np.array([0.0, 0.0, lift_m])
    p_start = start[0]
    cap = 2.5 * grip_force_n
    wps = (
        _wp("approach ball", above, down, opening, _duration(p_start, above, speed_m_s, 1.5)),
        _wp("descend", c, down, opening, 1.6),
        _wp("grasp ball", c, down, squeeze, 1.0, cap),
        _wp("settle grasp", c, down, squeeze, settle_s, cap),
        _wp("lift ball", lifted, down, squeeze, 1.5, cap),
        _wp("hold ball", lifted, down, squeeze, hold_s, cap),
    )
    return Plan(tuple(p_start.tolist()), start[1], start[2], wps)  # type: ignore[arg-type]
