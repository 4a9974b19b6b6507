"""Visible edge samples: occlusion by other solids, back edges, pixels and normals."""

import numpy as np
import pytest

from teletwin.errors import RenderError
from teletwin.geometry import SE3, SO3
from teletwin.render import visible_edge_samples
from teletwin.render.edges import occluded
from teletwin.scene import Geom


@pytest.fixture
def two_boxes(make_scene):
    # A 10 cm cube 0.6 m from the camera hides a corner of a 40 cm cube at 1.5 m.
    return make_scene(
        {
            "front": {
                "kind": "box",
                "position": [0.6, 0.08, 0.58],
                "size": [0.1, 0.1, 0.1],
                "color": [0.8, 0.2, 0.2],
            },
            "back": {
                "kind": "box",
                "position": [1.5, 0.0, 0.5],
                "size": [0.4, 0.4, 0.4],
                "color": [0.2, 0.2, 0.8],
            },
        },
        camera_at=[0.0, 0.02, 0.52],
        look_at=[1.5, 0.0, 0.5],
        f_px=500.0,
    )


def _inside_front(scene, camera, pixels: np.ndarray) -> np.ndarray:
    corners = np.stack([f.p_world for n, f in scene.features().items() if n.startswith("front.")])
    uv = camera.project(corners).pixels
    lo, hi = uv.min(axis=0), uv.max(axis=0)
    return np.all((pixels > lo + 1.0) & (pixels < hi - 1.0), axis=1)


def test_an_object_in_front_hides_the_edges_behind_it(two_boxes) -> None:
    cam = two_boxes.camera("c")
    s = visible_edge_samples(two_boxes, cam, objects=["back"], spacing_px=2.0)
    unhidden = visible_edge_samples(two_boxes, cam, objects=["back"], spacing_px=2.0,
                                    occluders=[])  # fmt: skip
    # Without the front box as an occluder, some of the back box's samples lie where the
    # front box is drawn; with it, none do, and those are all that was removed.
    behind = _inside_front(two_boxes, cam, unhidden.pixel)
    assert behind.sum() >= 10
    assert not _inside_front(two_boxes, cam, s.pixel).any()
    assert len(s) == len(unhidden) - behind.sum()


def test_back_edges_are_not_sampled_and_samples_are_where_they_project(two_boxes) -> None:
    cam = two_boxes.camera("c")
    s = visible_edge_samples(two_boxes, cam, objects=["front"], spacing_px=3.0)
    # Seen from its -x, -y, -z side, the cube's three edges between faces turned away (two
    # of x, y, z at +5 cm) are hidden; of the other nine, the one seen end-on (the near
    # corner's x edge, 2 px long) is too short to sample away from its ends.
    p_box = s.p_world - np.array([0.6, 0.08, 0.58])
    at_plus = np.isclose(p_box, 0.05, atol=1e-9)
    assert len(s) > 40 and not np.any(at_plus.sum(axis=1) >= 2)
    assert len(np.unique(s.edge)) == 8
    np.testing.assert_allclose(s.pixel, cam.project(s.p_world).pixels, atol=1e-9)
    assert not occluded([g for g in two_boxes.geoms()], cam, s.p_world).any()
    np.testing.assert_allclose(np.linalg.norm(s.normal, axis=1), 1.0, atol=1e-12)
    # The normal is perpendicular to the projected edge: neighbours on one edge differ
    # along the edge only, and it points away from the box's projected centre.
    centre = cam.project(np.array([[0.6, 0.08, 0.58]])).pixels[0]
    for e in np.unique(s.edge):
        rows = np.flatnonzero(s.edge == e)
        if rows.size >= 2:
            d = s.pixel[rows[1]] - s.pixel[rows[0]]
            assert abs(d @ s.normal[rows[0]]) < 1e-6 * np.linalg.norm(d)
        assert (s.pixel[rows[0]] - centre) @ s.normal[rows[0]] > 0


def test_samples_keep_away_from_edge_ends_and_the_image_border(two_boxes) -> None:
    cam = two_boxes.camera("c")
    s = visible_edge_samples(two_boxes, cam, objects=["back"], spacing_px=2.0, end_margin_px=5)
    feats = two_boxes.features()
    corners = np.stack([f.p_world for n, f in feats.items() if n.startswith("back.")])
    uv = cam.project(corners).pixels
    d = np.linalg.norm(s.pixel[:, None, :] - uv[None, :, :], axis=2).min(axis=1)
    assert d.min() >= 5.0 - 1e-6


def test_bad_arguments_are_refused(two_boxes) -> None:
    cam = two_boxes.camera("c")
    with pytest.raises(RenderError, match="unknown object\\(s\\) \\['crate'\\]"):
        visible_edge_samples(two_boxes, cam, objects=["crate"])
    with pytest.raises(RenderError, match="spacing_px must be > 0"):
        visible_edge_samples(two_boxes, cam, spacing_px=0.0)


def test_each_sample_carries_its_edges_direction(two_boxes) -> None:
    cam = two_boxes.camera("c")
    s = visible_edge_samples(two_boxes, cam, objects=["back"], spacing_px=2.0)
    np.testing.assert_allclose(np.linalg.norm(s.direction_world, axis=1), 1.0, atol=1e-12)
    # Consecutive samples of one edge lie along its direction (a box's edges are straight).
    for e in np.unique(s.edge):
        rows = np.flatnonzero(s.edge == e)
        if rows.size >= 2:
            d = s.p_world[rows[1]] - s.p_world[rows[0]]
            d /= np.linalg.norm(d)
            assert abs(abs(d @ s.direction_world[rows[0]]) - 1.0) < 1e-9


def _solid(shape: str, centre: np.ndarray, size, rotation: SO3 | None = None) -> Geom:
    T = SE3.from_rotation_and_translation(rotation or SO3.identity(), centre)
    return Geom(f"{shape}_0", "solid", "p", shape, T, tuple(size), (1.0, 1.0, 1.0, 1.0))  # type: ignore[arg-type]


def test_ray_casts_enter_each_solid_where_it_is(two_boxes) -> None:
    # Solids centred 1 m along a ray from the camera: a point is hidden when the ray enters
    # a solid more than max(1 mm, 0.1 % of its range) before it. Expected entries: a box
    # (half 5 cm) 1 − 0.05 / d_x (its x faces first), a vertical cylinder of radius 4 cm
    # 1 − 0.04 / |d_xy| (its side), the same along x 1 − 0.1 / d_x (its cap, 20 cm long),
    # a sphere of radius 5 cm 0.95.
    cam = two_boxes.camera("c")
    c = cam.position_world
    d = np.array([1.5, 0.0, 0.5]) - c
    d /= np.linalg.norm(d)
    along_x = SO3.from_y_radians(np.pi / 2)  # the cylinder's z axis turned onto x
    cases = [
        (_solid("box", c + d, (0.1, 0.1, 0.1)), 1 - 0.05 / d[0]),
        (_solid("cylinder", c + d, (0.04, 0.04, 0.2)), 1 - 0.04 / np.hypot(d[0], d[1])),
        (_solid("cylinder", c + d, (0.04, 0.04, 0.2), along_x), 1 - 0.1 / d[0]),
        (_solid("sphere", c + d, (0.05, 0.05, 0.05)), 0.95),
    ]
    for geom, entry in cases:
        t = entry + np.array([-0.01, 0.0005, 0.003, 0.5])  # before, on, behind, far behind
        hidden = occluded([geom], cam, c + t[:, None] * d)
        assert hidden.tolist() == [False, False, True, True], (geom.shape, entry, hidden)
    # A ray parallel to two of a box's faces: hidden when it passes between them, not when
    # it passes 1 cm beside them.
    x = np.array([1.0, 0.0, 0.0])
    inside = _solid("box", c + x, (0.1, 0.1, 0.1))
    beside = _solid("box", c + x + [0.0, 0.06, 0.0], (0.1, 0.1, 0.1))
    p = c + np.array([[0.94, 0, 0], [0.96, 0, 0], [1.5, 0, 0]])
    assert occluded([inside], cam, p).tolist() == [False, True, True]
    assert not occluded([beside], cam, p).any()


def test_a_moved_object_is_sampled_as_in_a_scene_moved_there(two_boxes) -> None:
    # visible_edge_samples(scene, moved={obj: T}) draws obj where T puts it — the same
    # samples as on the scene with obj's values there, which is expanded again (the
    # front box still hides a corner of the back one: occlusion uses the moved solid too).
    cam = two_boxes.camera("c")
    moved_scene = two_boxes.with_values(
        {"back.position.x": 1.52, "back.position.y": 0.03, "back.yaw": 0.2}
    )
    T = moved_scene.T_world_object("back") @ two_boxes.T_world_object("back").inverse()
    ref = visible_edge_samples(moved_scene, cam, objects=["back"], spacing_px=2.0)
    got = visible_edge_samples(two_boxes, cam, objects=["back"], spacing_px=2.0, moved={"back": T})
    unhidden = visible_edge_samples(
        moved_scene, cam, objects=["back"], spacing_px=2.0, occluders=[]
    )
    assert len(ref) > 100 and len(got) == len(ref)
    assert _inside_front(moved_scene, cam, unhidden.pixel).sum() >= 10
    assert len(unhidden) - len(ref) >= 10
    np.testing.assert_array_equal(got.edge, ref.edge)
    for a, b in ((got.p_world, ref.p_world), (got.pixel, ref.pixel), (got.normal, ref.normal),
                 (got.direction_world, ref.direction_world)):  # fmt: skip
        np.testing.assert_allclose(a, b, atol=1e-9)
