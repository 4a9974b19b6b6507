"""SE3/SO3 laws (hypothesis) and constructors."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from teletwin.errors import GeometryError
from teletwin.geometry import SE3, SO3

angles = st.floats(-np.pi, np.pi, allow_nan=False)
coords = st.floats(-5.0, 5.0, allow_nan=False)


@st.composite
def poses(draw: st.DrawFn) -> SE3:
    r = SO3.from_rpy_radians(draw(angles), draw(st.floats(-1.5, 1.5)), draw(angles))
    return SE3.from_rotation_and_translation(r, [draw(coords), draw(coords), draw(coords)])


@settings(max_examples=60, deadline=None)
@given(poses(), poses(), poses())
def test_composition_is_associative(a: SE3, b: SE3, c: SE3) -> None:
    np.testing.assert_allclose(((a @ b) @ c).as_matrix(), (a @ (b @ c)).as_matrix(), atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(poses())
def test_inverse_composes_to_identity(a: SE3) -> None:
    np.testing.assert_allclose((a @ a.inverse()).as_matrix(), np.eye(4), atol=1e-9)
    np.testing.assert_allclose((a.inverse() @ a).as_matrix(), np.eye(4), atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(poses(), st.lists(st.tuples(coords, coords, coords), min_size=1, max_size=5))
def test_apply_matches_matrix(a: SE3, pts: list[tuple[float, float, float]]) -> None:
    p = np.array(pts)
    hom = (a.as_matrix() @ np.column_stack([p, np.ones(len(p))]).T).T[:, :3]
    np.testing.assert_allclose(a @ p, hom, atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(angles, st.floats(-1.5, 1.5), angles)
def test_rpy_round_trip(roll: float, pitch: float, yaw: float) -> None:
    r = SO3.from_rpy_radians(roll, pitch, yaw)
    back = SO3.from_rpy_radians(*r.as_rpy_radians())
    np.testing.assert_allclose(back.as_matrix(), r.as_matrix(), atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(poses())
def test_matrix_and_quaternion_round_trips(a: SE3) -> None:
    np.testing.assert_allclose(SE3.from_matrix(a.as_matrix()).as_matrix(), a.as_matrix(), atol=1e-9)
    r = a.rotation()
    q = SO3.from_quaternion_xyzw(r.as_quaternion_xyzw())
    np.testing.assert_allclose(q.as_matrix(), r.as_matrix(), atol=1e-12)
    np.testing.assert_allclose(SO3.exp(r.log()).as_matrix(), r.as_matrix(), atol=1e-9)


def test_rpy_convention_is_z_y_x() -> None:
    # yaw 90°: x axis → y axis
    r = SO3.from_rpy_radians(0.0, 0.0, np.pi / 2)
    np.testing.assert_allclose(r @ np.array([1.0, 0.0, 0.0]), [0.0, 1.0, 0.0], atol=1e-12)
    # Rz(y) Ry(p) Rx(r) as explicit product
    a, b, c = 0.3, -0.2, 1.1
    expected = (
        SO3.from_z_radians(c).as_matrix()
        @ SO3.from_y_radians(b).as_matrix()
        @ SO3.from_x_radians(a).as_matrix()
    )
    np.testing.assert_allclose(SO3.from_rpy_radians(a, b, c).as_matrix(), expected, atol=1e-12)


def test_batch_axes_broadcast() -> None:
    yaws = np.linspace(0, np.pi, 5)
    rs = SO3.from_rpy_radians(np.zeros(5), np.zeros(5), yaws)
    Ts = SE3.from_rotation_and_translation(rs, np.zeros(3))
    assert Ts.batch_shape == (5,)
    out = Ts @ np.array([1.0, 0.0, 0.0])
    np.testing.assert_allclose(out[:, 0], np.cos(yaws), atol=1e-12)


def test_values_are_read_only_and_validated() -> None:
    t = SE3.identity()
    with pytest.raises(ValueError):
        t.wxyz_xyz[0] = 2.0
    with pytest.raises(GeometryError, match="NaN"):
        SE3(np.array([1, 0, 0, 0, np.nan, 0, 0]))
    with pytest.raises(GeometryError, match="overflows"):
        SO3(np.array([1e300, 1e300, 0.0, 0.0]))
    with pytest.raises(GeometryError, match="reflection"):
        SO3.from_matrix(np.diag([1.0, 1.0, -1.0]))


def test_a_checked_unit_pose_is_kept_as_given_and_anything_else_refused() -> None:
    v = SE3(np.array([0.5, 0.5, -0.5, 0.5, 0.1, -0.2, 0.3])).wxyz_xyz  # read-only, unit
    pose = SE3.from_checked_unit(v)
    assert pose.wxyz_xyz is v  # not copied, not normalised again
    np.testing.assert_allclose(
        (pose @ pose.inverse()).wxyz_xyz, SE3.identity().wxyz_xyz, atol=1e-15
    )
    writable = v.copy()
    for bad in (writable, v[:6], v.astype(np.float32), v.tolist()):
        if isinstance(bad, np.ndarray) and bad is not writable:
            bad.flags.writeable = False
        with pytest.raises(GeometryError, match="read-only \\(7,\\) float64"):
            SE3.from_checked_unit(bad)  # type: ignore[arg-type]
