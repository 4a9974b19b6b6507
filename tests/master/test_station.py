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
