"""master.change: Kinect frames of a changed site against the twin, with known answers.

The twin: a table top (z = 0), a box "crate" and a box "block". The site's frame is the
*true* world z-buffered from the same camera (render_depth) through the Kinect v1 noise model
(add_kinect_noise, seeded). Each test changes the true world in one known way.
"""

from __future__ import annotations

import numpy as np
import pytest

from teletwin.camera import Camera, Intrinsics, add_kinect_noise, look_at, sigma_z_total_m
from teletwin.errors import MasterError
from teletwin.master.change import (
    Capsule,
    ChangeOptions,
    compare_depth,
    detect_changes,
    robot_capsules,
)
from teletwin.render import Mesh, render_depth
from teletwin.scene import forward_kinematics, load_world

K = Intrinsics(580.0, 580.0, 319.5, 239.5, 640, 480)
CAMERA = Camera("kinect", K, look_at([0.55, -0.45, 0.55], [0.0, 0.0, 0.03]))  # 0.9 m away


def _box(name: str, centre: tuple[float, float, float], size: tuple[float, float, float]) -> Mesh:
    h = 0.5 * np.asarray(size)
    v = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    f = [(a, b, c) for a, b, c, d in quads] + [(a, c, d) for a, b, c, d in quads]
    return Mesh(name, name, v + np.asarray(centre), np.asarray(f, dtype=np.int32), (1, 1, 1, 1))


TABLE = _box("table", (0.0, 0.0, -0.01), (1.2, 1.2, 0.02))
CRATE_AT = (0.05, 0.02, 0.04)
CRATE = _box("crate", CRATE_AT, (0.10, 0.08, 0.08))
BLOCK = _box("block", (-0.12, 0.12, 0.03), (0.06, 0.06, 0.06))
TWIN = [TABLE, CRATE, BLOCK]


def _frame(world: list[Mesh], seed: int) -> np.ndarray:
    return add_kinect_noise(render_depth(world, CAMERA).depth_m, np.random.default_rng(seed))


def test_sensor_noise_alone_is_no_change() -> None:
    twin = render_depth(TWIN, CAMERA)
    for seed in range(5):
        report = compare_depth(_frame(TWIN, seed), twin, CAMERA)
        assert report.findings == ()
        # 4σ per side on ~250k compared pixels: a few dozen stray pixels at most, and
        # never a component of 40.
        assert (report.closer | report.farther).sum() < 1e-3 * report.compared.sum()
        assert report.compared.sum() > 200_000


def test_a_moved_object_is_found_where_it_went() -> None:
    moved_to = (CRATE_AT[0] + 0.06, CRATE_AT[1] - 0.04, CRATE_AT[2])
    world = [TABLE, _box("crate", moved_to, (0.10, 0.08, 0.08)), BLOCK]
    report = detect_changes(_frame(world, 1), TWIN, CAMERA)
    assert [(f.kind, f.object) for f in report.findings] == [("moved", "crate")]
    # The component is the part of the crate's new place the twin cannot explain (the part
    # outside its old silhouette): its centre lies within the moved crate's extent.
    found = report.findings[0].position_world_m
    assert np.all(np.abs(found - np.asarray(moved_to)) <= np.array([0.05, 0.04, 0.04]) + 0.005)
    assert "crate moved" in str(report.findings[0])


def test_a_removed_object_is_missing() -> None:
    report = detect_changes(_frame([TABLE, CRATE], 2), TWIN, CAMERA)
    assert [(f.kind, f.object) for f in report.findings] == [("missing", "block")]
    # Expected position: the median of the block's visible surface, inside its 6 cm cube.
    np.testing.assert_allclose(report.findings[0].position_world_m, (-0.12, 0.12, 0.03), atol=0.035)


def test_something_new_is_unmodelled_at_its_place() -> None:
    newcomer = _box("bottle", (0.15, -0.15, 0.05), (0.05, 0.05, 0.10))
    report = detect_changes(_frame([*TWIN, newcomer], 3), TWIN, CAMERA)
    assert [f.kind for f in report.findings] == ["unmodelled"]
    f = report.findings[0]
    # The median of its visible surface lies in (or on) the 5 × 5 × 10 cm box.
    assert np.all(np.abs(f.position_world_m - np.array([0.15, -0.15, 0.05])) <= [0.03, 0.03, 0.055])
    assert f.n_pixels > 500 and report.labels[report.labels == f.label].size == f.n_pixels
    assert str(f).startswith("something unmodelled at (0.1")


def test_residual_map_is_the_measured_minus_twin_depth() -> None:
    twin = render_depth(TWIN, CAMERA)
    measured = np.where(twin.depth_m > 0, twin.depth_m + 0.02, 0.0)  # everything 2 cm farther
    report = compare_depth(measured, twin, CAMERA)
    c = report.compared & (twin.depth_m > 0)
    np.testing.assert_allclose(report.residual_m[c], 0.02, atol=1e-12)
    assert np.all(report.residual_m[~report.compared] == 0.0)
    # Farther exactly where 2 cm > 4σ, σ = sqrt(σ_z,total(z)² + (2 mm)²): 2.7 mm at 0.9 m
    # (the crate: flagged), more than 5 mm beyond about 1.6 m (the table's far corner: not).
    sigma = np.sqrt(sigma_z_total_m(twin.depth_m[c]) ** 2 + 0.002**2)
    np.testing.assert_array_equal(report.farther[c], 4.0 * sigma < 0.02)
    assert report.farther[c & twin.object_mask("crate")].all()
    assert {f.kind for f in report.findings} == {"missing"}


def test_edges_of_the_twin_image_are_not_compared() -> None:
    twin = render_depth(TWIN, CAMERA)
    report = compare_depth(twin.depth_m, twin, CAMERA, options=ChangeOptions(edge_px=2))
    crate = twin.object_mask("crate")
    # The crate's silhouette ring is left out; its inside is compared.
    ring = crate & ~report.compared
    assert 0 < ring.sum() < 0.3 * crate.sum()
    assert report.findings == ()


def test_bad_inputs_are_refused() -> None:
    twin = render_depth(TWIN, CAMERA)
    with pytest.raises(MasterError, match="must agree"):
        compare_depth(np.zeros((10, 10)), twin, CAMERA)
    with pytest.raises(MasterError, match="NaN"):
        compare_depth(np.full((480, 640), np.nan), twin, CAMERA)
    with pytest.raises(MasterError, match="k_sigma"):
        ChangeOptions(k_sigma=0.0)
    with pytest.raises(MasterError, match="min_fraction"):
        ChangeOptions(min_fraction=1.5)


def test_moves_of_three_centimetres_are_found_in_every_seed() -> None:
    # The issue asks for detection in the first frame after the move in ≥ 99 % of seeds; here
    # 12 seeds, a 3 cm move in a random horizontal direction each: all found, as the crate.
    for seed in range(12):
        rng = np.random.default_rng(100 + seed)
        a = rng.uniform(0, 2 * np.pi)
        to = (CRATE_AT[0] + 0.03 * np.cos(a), CRATE_AT[1] + 0.03 * np.sin(a), CRATE_AT[2])
        world = [TABLE, _box("crate", to, (0.10, 0.08, 0.08)), BLOCK]
        report = detect_changes(_frame(world, seed), TWIN, CAMERA)
        assert [(f.kind, f.object) for f in report.findings] == [("moved", "crate")], seed


# The twin's meshes leave out the floor and the arm; the site's frame shows both.
SMALL_TABLE = _box("table", (0.0, 0.0, -0.01), (0.4, 0.4, 0.02))
FLOOR_Z_M = -0.6
FLOOR = _box("floor", (0.0, 0.0, FLOOR_Z_M - 0.05), (8.0, 8.0, 0.1))
COLUMN = _box("column", (-0.15, -0.15, 0.15), (0.08, 0.08, 0.3))  # an arm's upright link


def test_the_floor_is_unmodelled_until_the_twin_is_given_it() -> None:
    twin = [SMALL_TABLE, CRATE]
    frame = _frame([*twin, FLOOR], 4)
    without = detect_changes(frame, twin, CAMERA)
    assert without.of_kind("unmodelled")  # the floor around the small table
    assert all(abs(f.position_world_m[2] - FLOOR_Z_M) < 0.02 for f in without.findings)
    report = detect_changes(frame, twin, CAMERA, floor_z_m=FLOOR_Z_M)
    assert report.findings == ()
    # The floor is compared, not skipped: it is most of the image.
    assert report.compared.sum() > 150_000
    # A newcomer on the floor is still found.
    crate2 = _box("bottle", (-0.4, -0.1, FLOOR_Z_M + 0.05), (0.05, 0.05, 0.10))
    found = detect_changes(_frame([*twin, FLOOR, crate2], 5), twin, CAMERA, floor_z_m=FLOOR_Z_M)
    assert [f.kind for f in found.findings] == ["unmodelled"]
    np.testing.assert_allclose(found.findings[0].position_world_m, (-0.4, -0.1, -0.55), atol=0.04)


def test_readings_on_the_arm_are_not_compared() -> None:
    frame = _frame([*TWIN, COLUMN], 6)
    without = detect_changes(frame, TWIN, CAMERA).findings
    assert without and all(f.kind == "unmodelled" for f in without)
    for f in without:  # the column's visible parts (the block splits its silhouette)
        assert np.all(np.abs(f.position_world_m - [-0.15, -0.15, 0.15]) <= [0.05, 0.05, 0.16])
    arm = (Capsule((-0.15, -0.15, 0.0), (-0.15, -0.15, 0.3), 0.08),)
    report = detect_changes(frame, TWIN, CAMERA, robot=arm)
    assert report.findings == ()
    # Only readings inside the capsule are left out: the crate behind it is still compared.
    assert report.compared[render_depth([CRATE], CAMERA).depth_m > 0].mean() > 0.8


def test_the_arms_capsules_run_along_its_links() -> None:
    spec = load_world("unknown-object").scene.robot
    q = np.array([0.3, 0.4, 0.9, -0.2])
    caps = robot_capsules(spec, q)
    frames = forward_kinematics(spec, q).as_matrix()[:, :3, 3]
    assert len(caps) == 4
    np.testing.assert_allclose(caps[0].a_world_m, spec.base_matrix[:3, 3])
    for c, a, b in zip(caps[1:], frames[1:4], frames[2:5], strict=True):
        np.testing.assert_allclose(c.a_world_m, a)
        np.testing.assert_allclose(c.b_world_m, b)
    # Points on each link's axis are inside; a point 0.3 m off the forearm is not.
    mid = 0.5 * (frames[2] + frames[3])
    assert caps[2].contains(mid[None])[0]
    off = mid + np.array([0.0, 0.0, 0.3])
    assert not any(c.contains(off[None])[0] for c in caps)
