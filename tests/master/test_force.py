import math

import numpy as np
import pytest

from teletwin.errors import MasterError
from teletwin.geometry import SE3, SO3
from teletwin.master.force import (
    Box,
    ContactCase,
    Cylinder,
    Sphere,
    VirtualBall,
    ball_contact,
    grasp_threshold_m,
    penalty_contact,
    penalty_force_n,
    saturate,
)

# The space-ball mission's ball: r = 35 mm; a soft ball, K = 1000 N/m, 100 g, mu = 0.5.
R = 0.035
BALL = dict(stiffness_n_per_m=1000.0, mass_kg=0.1, mu=0.5, dl_max_m=0.005)
DL0 = 0.1 * 9.81 / (2 * 0.5 * 1000.0)  # Zhu eq. 10: 0.981 mm


def test_grasp_threshold_is_zhu_eq_10():
    assert grasp_threshold_m(mass_kg=0.1, mu=0.5, stiffness_n_per_m=1000.0) == pytest.approx(
        9.81e-4
    )
    # cos 60° halves it.
    assert grasp_threshold_m(
        mass_kg=0.1, mu=0.5, stiffness_n_per_m=1000.0, theta_rad=math.pi / 3
    ) == pytest.approx(4.905e-4)
    with pytest.raises(MasterError, match="mu"):
        grasp_threshold_m(mass_kg=0.1, mu=0.0, stiffness_n_per_m=1000.0)


def fingers(depth1, depth2):
    """Fingers on the x axis, each ``depth`` inside the ball's surface (negative = outside)."""
    return np.array([R - depth1, 0.0, 0.0]), np.array([-(R - depth2), 0.0, 0.0])


@pytest.mark.parametrize(
    ("d1", "d2", "case"),
    [
        (-0.001, -0.002, ContactCase.NO_CONTACT),
        (0.0, -0.002, ContactCase.ELASTIC),  # OP1 = r counts as contact (OPi <= r)
        (0.5 * DL0, -0.002, ContactCase.ELASTIC),
        (0.5 * DL0, 0.9 * DL0, ContactCase.ELASTIC),
        (1.1 * DL0, 0.5 * DL0, ContactCase.ONE_FIRM),
        (1.1 * DL0, -0.001, ContactCase.ONE_FIRM),
        (1.1 * DL0, 1.1 * DL0, ContactCase.GRASPED),
        (0.004, 0.0049, ContactCase.GRASPED),
        (0.010, 0.020, ContactCase.GRASPED),  # beyond dl_max: clamped, still firm
    ],
)
def test_the_four_cases(d1, d2, case):
    p1, p2 = fingers(d1, d2)
    contact = ball_contact(p1, p2, np.zeros(3), R, **BALL)
    assert contact.case is case
    assert contact.held == (case is ContactCase.GRASPED)
    assert contact.threshold_m == pytest.approx(DL0)


def test_force_is_k_dl_along_the_outward_normal_by_direction_cosines():
    direction = np.array([1.0, 2.0, -2.0]) / 3.0
    p1 = (R - 0.002) * direction
    p2 = np.array([-R - 0.01, 0.0, 0.0])  # off the ball
    contact = ball_contact(p1, p2, np.zeros(3), R, **BALL)
    # Zhu eq. 8: F = K Δl = 1000 N/m × 2 mm = 2 N; eqs. 11–13: (Fx, Fy, Fz) = F cos(α, β, γ).
    assert contact.finger_force_norm_n[0] == pytest.approx(2.0)
    np.testing.assert_allclose(contact.direction_cosines[0], direction, atol=1e-12)
    np.testing.assert_allclose(contact.finger_force_n[0], 2.0 * direction, atol=1e-12)
    np.testing.assert_array_equal(contact.finger_force_n[1], 0.0)
    assert contact.in_contact == (True, False)


def test_penetration_saturates_at_dl_max():
    p1, p2 = fingers(0.02, 0.003)
    contact = ball_contact(p1, p2, np.zeros(3), R, **BALL)
    np.testing.assert_allclose(contact.penetration_m, [0.005, 0.003])
    np.testing.assert_allclose(contact.finger_force_norm_n, [5.0, 3.0])


def test_grasped_ball_adds_its_weight_to_the_net_force():
    p1, p2 = fingers(0.002, 0.002)
    contact = ball_contact(p1, p2, np.zeros(3), R, **BALL)
    # Squeeze forces cancel (+2 N and −2 N along x); the held ball weighs 0.1 × 9.81 N.
    np.testing.assert_allclose(contact.net_force_n, [0.0, 0.0, -0.981], atol=1e-12)


def test_finger_at_the_centre_is_pushed_away_from_the_other_finger():
    contact = ball_contact(np.zeros(3), np.array([0.0, -0.03, 0.0]), np.zeros(3), R, **BALL)
    np.testing.assert_allclose(contact.direction_cosines[0], [0.0, 1.0, 0.0])
    assert contact.penetration_m[0] == pytest.approx(0.005)


def test_virtual_ball_follows_the_gripper_only_while_grasped():
    ball = VirtualBall(np.zeros(3), R, **BALL)
    p1, p2 = fingers(0.002, 0.0005)  # one firm, one elastic: case 3, not held
    lift = np.array([0.0, 0.0, 0.05])
    assert ball.update(p1, p2).case is ContactCase.ONE_FIRM
    assert ball.update(p1 + lift, p2 + lift).case is ContactCase.NO_CONTACT
    np.testing.assert_array_equal(ball.centre_m, 0.0)  # not held: the ball stayed
    p1, p2 = fingers(0.002, 0.002)
    assert ball.update(p1, p2).held
    for k in range(1, 11):  # lift 5 cm in 10 steps
        assert ball.update(p1 + lift * k / 10, p2 + lift * k / 10).held
    np.testing.assert_allclose(ball.centre_m, lift, atol=1e-15)
    opened = (p1 + lift + [0.01, 0, 0], p2 + lift - [0.01, 0, 0])
    assert not ball.update(*opened).held  # opened: released where it is
    assert not ball.update(p1, p2).held  # the ball is no longer at the old place
    np.testing.assert_allclose(ball.centre_m, lift, atol=1e-15)


def potential(p, r, shape, k):
    return 0.5 * k * penalty_contact(p, r, shape, stiffness_n_per_m=k).depth_m ** 2


BOX = Box(
    SE3.from_rotation_and_translation(SO3.from_rpy_radians(0.3, -0.2, 0.9), [0.5, 0.1, 0.2]),
    (0.10, 0.05, 0.03),
)
CYL = Cylinder(
    SE3.from_rotation_and_translation(SO3.from_rpy_radians(1.2, 0.4, 0.0), [0.0, 0.3, 0.1]),
    radius_m=0.02,
    half_length_m=0.3,
)
SPH = Sphere((0.1, -0.2, 0.3), 0.05)


@pytest.mark.parametrize("shape", [BOX, CYL, SPH], ids=["box", "cylinder", "sphere"])
def test_penalty_force_is_minus_the_gradient_of_half_k_depth_squared(shape):
    # F = K·depth·n must be −∇(½ K depth²): checked by central differences (1 µm steps) at
    # random points in contact, inside and outside. The gradient only jumps on medial
    # surfaces (equidistant from two faces), which a 1 µm step almost never straddles.
    rng = np.random.default_rng(0)
    k, r = 2000.0, 0.01
    centre = np.asarray(shape.centre_m if isinstance(shape, Sphere) else shape._frame[9:])
    checked = 0
    for _ in range(3000):
        p = centre + rng.uniform(-0.12, 0.12, 3)
        c = penalty_contact(p, r, shape, stiffness_n_per_m=k)
        if c.depth_m < 1e-4:
            continue
        h = 1e-6
        grad = [
            (potential(p + h * e, r, shape, k) - potential(p - h * e, r, shape, k)) / (2 * h)
            for e in np.eye(3)
        ]
        np.testing.assert_allclose(-np.array(grad), c.force_n, rtol=1e-5, atol=1e-6)
        checked += 1
    assert checked > 40  # enough points actually compared


def test_box_contact_inside_and_outside():
    box = Box(SE3.from_translation([1.0, 0.0, 0.0]), (0.1, 0.2, 0.3))
    # Probe of 1 cm, centre 4 mm outside the +x face: 6 mm penetration along +x.
    c = penalty_contact([1.104, 0.0, 0.0], 0.01, box, stiffness_n_per_m=1000.0)
    assert c.depth_m == pytest.approx(0.006)
    np.testing.assert_allclose(c.force_n, [6.0, 0.0, 0.0], atol=1e-12)
    # A point 2 cm inside the −y face is pushed out through it: depth 2 cm.
    c = penalty_contact([1.0, -0.18, 0.0], 0.0, box, stiffness_n_per_m=1000.0)
    assert c.depth_m == pytest.approx(0.02)
    np.testing.assert_allclose(c.normal, [0.0, -1.0, 0.0])
    # Off a corner: distance to the corner along the diagonal.
    c = penalty_contact([1.103, 0.204, 0.3], 0.01, box, stiffness_n_per_m=1000.0)
    assert c.depth_m == pytest.approx(0.005)
    np.testing.assert_allclose(c.normal, [0.6, 0.8, 0.0], atol=1e-12)
    assert penalty_contact([1.2, 0.0, 0.0], 0.01, box, stiffness_n_per_m=1.0).depth_m == 0.0


def test_rotated_box_normal_is_in_world_frame():
    box = Box(SE3.from_rotation(SO3.from_z_radians(math.pi / 2)), (0.1, 0.2, 0.3))
    # Box x axis points along world y: the +x face is at world y = 0.1.
    c = penalty_contact([0.0, 0.105, 0.0], 0.01, box, stiffness_n_per_m=1000.0)
    np.testing.assert_allclose(c.normal, [0.0, 1.0, 0.0], atol=1e-12)
    assert c.depth_m == pytest.approx(0.005)


def test_cylinder_side_cap_and_rim():
    pipe = Cylinder(SE3.identity(), radius_m=0.05, half_length_m=0.5)
    side = penalty_contact([0.0, 0.052, 0.1], 0.01, pipe, stiffness_n_per_m=100.0)
    assert side.depth_m == pytest.approx(0.008)
    np.testing.assert_allclose(side.normal, [0.0, 1.0, 0.0])
    cap = penalty_contact([0.01, 0.0, -0.495], 0.0, pipe, stiffness_n_per_m=100.0)
    assert cap.depth_m == pytest.approx(0.005)
    np.testing.assert_allclose(cap.normal, [0.0, 0.0, -1.0])
    rim = penalty_contact([0.053, 0.0, 0.504], 0.01, pipe, stiffness_n_per_m=100.0)
    assert rim.depth_m == pytest.approx(0.005)
    np.testing.assert_allclose(rim.normal, [0.6, 0.0, 0.8], atol=1e-12)


def test_penalty_force_sums_over_shapes():
    a = Box(SE3.from_translation([0.1, 0.0, 0.0]), (0.1, 1.0, 1.0))  # face at x = 0
    b = Sphere((0.0, 0.0, -0.05), 0.05)  # top at z = 0
    f = penalty_force_n([-0.005, 0.0, 0.005], 0.01, [a, b], stiffness_n_per_m=1000.0)
    # Box pushes −x by (10 − 5) mm; sphere pushes along its normal by 10 − (0.0559 − 0.05) m.
    d = math.hypot(0.005, 0.055)
    n = np.array([-0.005, 0.0, 0.055]) / d
    np.testing.assert_allclose(f, [-5.0, 0.0, 0.0] + 1000.0 * (0.01 - (d - 0.05)) * n)


def test_saturate_keeps_direction():
    np.testing.assert_allclose(saturate([3.0, 4.0, 0.0], 2.5), [1.5, 2.0, 0.0])
    np.testing.assert_allclose(saturate([0.3, 0.4, 0.0], 2.5), [0.3, 0.4, 0.0])
    with pytest.raises(MasterError):
        saturate([math.nan, 0.0, 0.0], 1.0)


@pytest.mark.parametrize(
    "call",
    [
        lambda: ball_contact([0, 0, math.nan], [0, 0, 0], [0, 0, 0], R, **BALL),
        lambda: ball_contact([0, 0], [0, 0, 0], [0, 0, 0], R, **BALL),
        lambda: ball_contact([0, 0, 0], [0, 0, 0], [0, 0, 0], -1.0, **BALL),
        lambda: Box(SE3.identity(), (0.1, 0.0, 0.1)),
        lambda: Cylinder(SE3.identity(), radius_m=0.0, half_length_m=1.0),
    ],
)
def test_bad_input_raises_master_error(call):
    with pytest.raises(MasterError):
        call()


def test_ball_finger_force_is_minus_the_gradient_of_half_k_dl_squared():
    # Below Δlmax, F1 = K Δl1 n1 with Δl1 = r − |OP1| is −∂/∂P1 of ½ K Δl1² (eqs. 8, 11–13).
    rng = np.random.default_rng(1)
    p2 = np.array([-R - 0.01, 0.0, 0.0])
    for _ in range(20):
        u = rng.normal(size=3)
        p1 = (R - rng.uniform(1e-4, 4e-3)) * u / np.linalg.norm(u)

        def energy(p):
            dl = ball_contact(p, p2, np.zeros(3), R, **BALL).penetration_m[0]
            return 0.5 * BALL["stiffness_n_per_m"] * dl**2

        h = 1e-7
        grad = [(energy(p1 + h * e) - energy(p1 - h * e)) / (2 * h) for e in np.eye(3)]
        f1 = ball_contact(p1, p2, np.zeros(3), R, **BALL).finger_force_n[0]
        np.testing.assert_allclose(-np.array(grad), f1, rtol=1e-5, atol=1e-8)
