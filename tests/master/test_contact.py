"""Penalty contact with boxes, cylinders and spheres (F = K·depth·n), and saturation."""

import math

import numpy as np
import pytest

from teletwin.errors import MasterError
from teletwin.geometry import SE3, SO3
from teletwin.master.contact import (
    Box,
    Cylinder,
    Sphere,
    penalty_contact,
    penalty_force_n,
    saturate,
)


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
