"""The renderers on ``mesh`` solids: depth on the true surface, inside faces by winding, the
wireframe's contour and sharp edges, occlusion by a mesh."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import maximum_filter

from teletwin.camera import Camera, Intrinsics, look_at
from teletwin.render import (
    draw_wireframe,
    render_depth,
    render_virtual,
    scene_meshes,
    visible_segments,
)
from teletwin.render.edges import occluded
from teletwin.scene import Scene, load_world

K = Intrinsics(525.0, 525.0, 319.5, 239.5, 640, 480)


@pytest.fixture(scope="module")
def site() -> Scene:
    return load_world("unknown-object").true_scene()


def test_the_depth_of_the_mug_lies_on_its_true_surface(site: Scene) -> None:
    cam = site.camera("rgbd")
    out = render_depth(scene_meshes(site), cam)
    mask = out.object_mask("mug")
    assert mask.sum() > 2000  # a 7 cm mug at 0.85 m: a few thousand pixels
    v, u = np.nonzero(mask)
    pick = np.random.default_rng(0).choice(len(u), 1500, replace=False)
    uv = np.column_stack([u[pick], v[pick]]).astype(float)
    p_world = cam.back_project(uv, out.depth_m[v[pick], u[pick]])
    mug = site.objects["mug"].mesh
    assert mug is not None
    d = mug.distance_m(site.T_world_object("mug").inverse().apply(p_world))
    # Exact ray–plane depth: every point on the mug's triangles to within 1 mm (in fact µm).
    assert d.max() < 1e-3
    assert np.median(d) < 1e-5


def _looking_down(site: Scene) -> Camera:
    top = site.T_world_object("mug").apply(np.array([0.0, 0.0, 0.3]))
    return Camera(
        "down", K, look_at(top, top - np.array([0.0, 0.0, 0.3]), up_world=(1.0, 0.0, 0.0))
    )


def test_the_mugs_inside_is_drawn_by_its_winding(site: Scene) -> None:
    cam = _looking_down(site)
    img = render_virtual(site, cam)
    axis = site.T_world_object("mug").apply(np.array([0.0, 0.0, 0.05]))
    u, v = np.round(cam.project_pixels(axis[None])[0]).astype(int)
    # Seen from above, the axis shows the mug's inner bottom (mug colour, lit face-on), not
    # the table through a culled bottom — centre-based orientation would flip that face away.
    mug_rgb = np.round(255 * np.array(site.objects["mug"].rgba[:3]))
    np.testing.assert_allclose(img[v, u], mug_rgb, atol=3)
    depth = render_depth(scene_meshes(site), cam)
    z_bottom = 0.3 - site.objects["mug"].mesh.recipe["bottom"]  # type: ignore[union-attr]
    assert depth.depth_m[v, u] == pytest.approx(z_bottom, abs=1e-6)


def test_the_wireframe_of_the_mug_hugs_its_silhouette(site: Scene) -> None:
    cam = site.camera("rgbd")
    mask = render_depth(scene_meshes(site), cam).object_mask("mug")
    only_mug = site.without_object("table").without_object("blue_box")
    img = draw_wireframe(np.zeros((480, 640, 3), np.uint8), only_mug, cam, colors=(255, 255, 255))
    drawn = img.max(axis=2) > 60
    v, u = np.nonzero(drawn)
    mv, mu = np.nonzero(mask)
    # The overlay spans the mug's image (contour + rims) to within 2 px on every side.
    for a, b in (
        (u.min(), mu.min()),
        (v.min(), mv.min()),
        (u.max(), mu.max()),
        (v.max(), mv.max()),
    ):
        assert abs(int(a) - int(b)) <= 2
    assert drawn.sum() > 400


def test_a_mesh_occludes_points_behind_it(site: Scene) -> None:
    cam = site.camera("rgbd")
    c = site.feature("mug.centroid").p_world
    ray = c - cam.position_world
    ray /= np.linalg.norm(ray)
    geoms = [g for g in site.geoms() if g.object == "mug"]
    behind, before = c + 0.2 * ray, c - 0.2 * ray
    np.testing.assert_array_equal(occluded(geoms, cam, np.stack([behind, before])), [True, False])


def test_the_wireframe_leaves_out_mesh_edges_the_mesh_itself_hides(site: Scene) -> None:
    # Turn the mug so that its handle points away from the sensor: behind the body.
    cam = site.camera("rgbd")
    away = site.feature("mug.centroid").p_world - cam.position_world
    yaw = float(np.arctan2(away[1], away[0]))
    turned = site.with_values({"mug.yaw": yaw})
    mug_only = turned.without_object("table").without_object("blue_box")
    kept = visible_segments(mug_only, cam)
    every = visible_segments(mug_only, cam, hidden=False)
    depth = render_depth(scene_meshes(mug_only), cam).depth_m
    # The farthest surface seen within 2 px (nothing: inf) — a contour edge's own pixel may
    # show the wall in front of it at a grazing angle, a hidden edge's neighbours all do.
    depth = maximum_filter(np.where(depth > 0, depth, np.inf), size=5)
    mids = np.array([0.5 * (a + b) for _, a, b in kept])
    uv = np.round(cam.project_pixels(mids)).astype(int)
    z = cam.to_camera(mids)[:, 2]
    # Every edge drawn is at most 3 mm behind what the camera sees around it, and some the
    # handle has were left out.
    assert np.all(z <= depth[uv[:, 1], uv[:, 0]] + 3e-3)
    handle_far = [s for s in every if cam.to_camera(0.5 * (s[1] + s[2])[None])[0, 2] > z.max()]
    assert len(kept) < len(every) and handle_far
