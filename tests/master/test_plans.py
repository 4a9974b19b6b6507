"""Task plans in the twin: timing, continuity, the lever arc and the grip opening."""

import math

import numpy as np
import pytest

from teletwin.master.plans import grip_opening_m, lever_pull_plan, min_jerk
from teletwin.scene import load_scene


def test_min_jerk_starts_and_ends_at_rest() -> None:
    assert min_jerk(0.0) == 0.0 and min_jerk(1.0) == 1.0 and min_jerk(0.5) == 0.5
    h = 1e-6
    for s in (0.0, 1.0):
        assert abs(min_jerk(min(1, s + h)) - min_jerk(max(0, s - h))) / (2 * h) < 1e-4


def test_lever_plan_follows_the_handle_arc_about_the_hinge() -> None:
    twin = load_scene("smoke-lever")
    start = (np.array([0.3, -0.3, 0.4]), math.pi / 2, 0.05)
    plan = lever_pull_plan(twin, start=start)
    root = twin.feature("lever.handle_root").p_world
    s = 0.75 * twin.value("lever.length")
    pulls = [w for w in plan.waypoints if w.label == "pull lever"]
    assert len(pulls) == 10
    for w in pulls:
        # Every grasp point on the arc stays at the grasp radius from the hinge.
        assert np.linalg.norm(np.array(w.p_world) - root) == pytest.approx(s, abs=1e-9)
        assert w.gripper_m == 0.0
    # The last pull point is the handle 65° down, towards the robot (world -x).
    assert pulls[-1].p_world[0] < root[0] - 0.15
    # The plan is continuous where waypoints meet.
    t = 0.0
    for w in plan.waypoints[:-1]:
        t += w.duration_s
        a, b = plan.at(t - 1e-6)[0], plan.at(t + 1e-6)[0]
        assert np.linalg.norm(a - b) < 1e-4


def test_grip_opening_accounts_for_the_finger_servo_in_series() -> None:
    twin = load_scene("smoke-lever")
    kf = twin.robot.finger_stiffness_n_per_m
    g = grip_opening_m(twin, radius_m=0.035, stiffness_n_per_m=3000.0, force_n=6.0)
    # Pad stops at Δl = F/K inside; the servo needs F/k_f more.
    assert g == pytest.approx(2 * (0.035 - 6.0 / 3000.0 - 6.0 / kf))
