import math

import numpy as np
import pytest

from teletwin.errors import MasterError
from teletwin.geometry import SE3
from teletwin.master.contact import Box, Cylinder
from teletwin.master.force import ContactCase, VirtualBall, ball_contact, grasp_threshold_m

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
