"""Compliant pads: the series-spring grip the twin's virtual force uses."""

import numpy as np
import pytest

from teletwin.master.station import compliant_pads


def test_compliant_pads_give_the_series_stiffness_force() -> None:
    o, r, K, kf = np.array([0.5, 0.0, 0.4]), 0.035, 3000.0, 2000.0
    # Pads commanded 3 mm into the ball on each side.
    d = np.array([0.0, r - 0.003, 0.0])
    p1, p2 = o + d, o - d
    q1, q2 = compliant_pads(p1, p2, o, r, K, kf)
    dl = r - np.linalg.norm(q1 - o)
    # F = K Δl = k_s δ with k_s = K k_f / (K + k_f) = 1200 N/m.
    assert K * dl == pytest.approx(1200.0 * 0.003)
    assert np.linalg.norm(q2 - o) == pytest.approx(r - dl)


def test_pads_outside_the_ball_are_left_alone() -> None:
    o = np.zeros(3)
    p1, p2 = np.array([0.0, 0.05, 0.0]), np.array([0.0, -0.05, 0.0])
    q1, q2 = compliant_pads(p1, p2, o, 0.035, 3000.0, 2000.0)
    np.testing.assert_array_equal(q1, p1)
    np.testing.assert_array_equal(q2, p2)


def test_twin_penalty_shapes_carry_each_objects_stiffness() -> None:
    from teletwin.master.contact import penalty_force_n
    from teletwin.master.twin import Twin
    from teletwin.scene import load_scene

    twin = Twin(load_scene("smoke-lever"))
    shapes = twin.penalty_shapes()
    box_k = twin.scene.objects["box"].stiffness_n_per_m
    assert any(k == box_k for _, k in shapes)
    # A probe 2 mm inside the box's -x face is pushed back along -x with K · 2 mm.
    face = twin.scene.feature("box.corner_mxpypz").p_world
    p = face + np.array([0.002, -0.05, -0.05])
    f = sum(penalty_force_n(p, 0.0, (s,), stiffness_n_per_m=k) for s, k in shapes)
    np.testing.assert_allclose(f, [-box_k * 0.002, 0.0, 0.0], atol=1e-6)
