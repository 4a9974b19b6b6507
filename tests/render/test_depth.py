"""render.depth: the twin's depth image against closed-form answers."""

from __future__ import annotations

import numpy as np
import pytest

from teletwin.camera import Camera, Intrinsics, look_at
from teletwin.errors import RenderError
from teletwin.geometry import SE3
from teletwin.render import Mesh, render_depth

K = Intrinsics(580.0, 580.0, 319.5, 239.5, 640, 480)


def _quad(name: str, z_m: float, half_m: float) -> Mesh:
    """A square facing the camera at the origin (world = camera frame), at depth z."""
    v = np.array(
        [
            [-half_m, -half_m, z_m],
            [half_m, -half_m, z_m],
            [half_m, half_m, z_m],
            [-half_m, half_m, z_m],
        ]
    )
    return Mesh(name, name, v, np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int32), (1, 1, 1, 1))


def test_fronto_parallel_square_has_its_depth_and_its_pixels() -> None:
    cam = Camera("k", K, SE3.identity())
    r = render_depth([_quad("wall", 1.0, 0.1)], cam)
    mask = r.mesh_index == 0
    np.testing.assert_allclose(r.depth_m[mask], 1.0, atol=1e-12)
    assert np.all(r.depth_m[~mask] == 0.0)
    # ±0.1 m at 1 m is ±58 px around the centre (319.5, 239.5): columns 262…377, 116 of them.
    cols = np.flatnonzero(mask.any(axis=0))
    assert cols[0] == 262 and cols[-1] == 377
    assert r.object_mask("wall").sum() == mask.sum() == 116 * 116


def test_nearer_surface_wins_and_names_its_object() -> None:
    cam = Camera("k", K, SE3.identity())
    r = render_depth([_quad("far", 1.0, 0.3), _quad("near", 0.8, 0.05)], cam)
    assert r.objects == ("far", "near")
    centre = r.depth_m[240, 320], r.mesh_index[240, 320]
    assert centre == (pytest.approx(0.8), 1)
    assert r.mesh_index[240, 200] == 0 and r.depth_m[240, 200] == pytest.approx(1.0)


def test_tilted_plane_depth_is_exact_per_pixel() -> None:
    # The plane z = 1 + 0.5 x seen from the origin: at pixel ray (x', y', 1), z = 1/(1 − 0.5 x').
    v = np.array([[-0.3, -0.3, 0.85], [0.3, -0.3, 1.15], [0.3, 0.3, 1.15], [-0.3, 0.3, 0.85]])
    mesh = Mesh("ramp", "ramp", v, np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int32), (1, 1, 1, 1))
    r = render_depth([mesh], Camera("k", K, SE3.identity()))
    vv, uu = np.nonzero(r.mesh_index == 0)
    x = (uu - K.cx) / K.fx
    np.testing.assert_allclose(r.depth_m[vv, uu], 1.0 / (1.0 - 0.5 * x), rtol=1e-12)


def test_sphere_mesh_matches_the_analytic_sphere() -> None:
    from teletwin.render.mesh import _sphere  # the scene's own sphere tessellation

    v, f = _sphere(0.05, 48, 96)
    centre = np.array([0.0, 0.0, 0.05])
    cam = Camera("k", K, look_at(centre + np.array([0.5, 0.3, 0.5]), centre))
    r = render_depth([Mesh("b", "ball", v + centre, f, (1, 0, 0, 1))], cam)
    vv, uu = np.mgrid[0 : K.height, 0 : K.width]
    rays = np.stack([(uu - K.cx) / K.fx, (vv - K.cy) / K.fy, np.ones(uu.shape)], -1).reshape(-1, 3)
    d = cam.T_world_camera.rotation().apply(rays)
    oc = cam.position_world - centre
    b = np.einsum("ij,j->i", d, oc)
    a = np.einsum("ij,ij->i", d, d)
    disc = b * b - a * (oc @ oc - 0.05**2)
    z = np.where(disc >= 0, (-b - np.sqrt(np.maximum(disc, 0))) / a, 0.0).reshape(K.height, K.width)
    both = (z > 0) & (r.mesh_index == 0)
    # 96 × 48 facets of a 50 mm sphere: chord sag ≤ 0.05·(1 − cos(π/48)) = 0.1 mm in the
    # middle, more at grazing silhouettes; silhouettes differ by at most a pixel ring.
    assert np.median(np.abs(r.depth_m[both] - z[both])) < 1e-4
    assert np.count_nonzero((z > 0) != (r.mesh_index == 0)) < 0.02 * np.count_nonzero(z > 0)


def test_behind_the_camera_and_empty_render_nothing() -> None:
    cam = Camera("k", K, SE3.identity())
    r = render_depth([_quad("behind", -1.0, 0.3)], cam)
    assert np.all(r.mesh_index == -1) and np.all(r.depth_m == 0.0)
    assert render_depth([], cam).depth_m.shape == (480, 640)


def test_bad_inputs_are_refused() -> None:
    distorted = Intrinsics(580.0, 580.0, 319.5, 239.5, 640, 480, np.array([0.1, 0, 0, 0, 0]))
    with pytest.raises(RenderError, match="distortion"):
        render_depth([_quad("w", 1.0, 0.1)], Camera("d", distorted, SE3.identity()))
    bad = Mesh("x", "x", np.zeros((3, 3)), np.array([[0, 1, 5]], dtype=np.int32), (1, 1, 1, 1))
    with pytest.raises(RenderError, match="past its 3 vertices"):
        render_depth([bad], Camera("k", K, SE3.identity()))
    r = render_depth([_quad("w", 1.0, 0.1)], Camera("k", K, SE3.identity()))
    with pytest.raises(RenderError, match="rendered: \\['w'\\]"):
        r.object_mask("lever")
