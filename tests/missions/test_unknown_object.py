"""Mission unknown-object: the registry's entry, the object's region in a compared frame, the
grasp from a surface, the reconstruction's error, and whole runs (slow)."""

from __future__ import annotations

import numpy as np
import pytest

from teletwin.master import detect_changes
from teletwin.missions import MissionSettings, get_mission, mission_names
from teletwin.missions.unknown_object import (
    grasp_geometry,
    object_region,
    reconstruction_error_mm,
)
from teletwin.perception import sample_surface
from teletwin.render import render_depth, scene_meshes
from teletwin.scene import closing_axis_world, unknown_object_world


def test_the_registry_runs_it_with_a_3_s_link_and_a_5_cm_lift_on_seeded_worlds() -> None:
    m = get_mission("unknown-object")
    assert "unknown-object" in mission_names()
    assert m.defaults.delay_s == 3.0
    assert m.judge.object_lift_m == 0.05 and m.judge.object_hold_s == 2.0
    assert m.judge.ball_lift_m is None and m.judge.lever_shut_rad is None
    assert [next(iter(m.world(s).unmodelled)) for s in (0, 1, 2)] == ["mug", "bottle", "bracket"]
    assert MissionSettings().live_update is True


def _true_vertices(seed: int) -> tuple[np.ndarray, str, object]:
    world = unknown_object_world(seed)
    name = next(iter(world.unmodelled))
    truth = world.true_scene()
    mesh = truth.objects[name].mesh
    assert mesh is not None
    return truth.T_world_object(name).apply(mesh.vertices_m), name, truth


def _true_surface(seed: int) -> tuple[np.ndarray, str, object]:
    """5,000 points on the true surface (every side: more than a reconstruction sees)."""
    world = unknown_object_world(seed)
    name = next(iter(world.unmodelled))
    truth = world.true_scene()
    mesh = truth.objects[name].mesh
    assert mesh is not None
    pts, _ = sample_surface(mesh.vertices_m, mesh.faces, 5000, np.random.default_rng(0))
    return truth.T_world_object(name).apply(pts), name, truth


def test_the_reconstruction_error_is_the_distance_to_the_true_surface() -> None:
    v, name, truth = _true_vertices(1)
    exact = reconstruction_error_mm(v, truth, name)  # type: ignore[arg-type]
    assert exact["mean_mm"] < 1e-6 and exact["p95_mm"] < 1e-6
    up = reconstruction_error_mm(v + np.array([0.0, 0.0, 0.001]), truth, name)  # type: ignore[arg-type]
    assert 0.05 < up["mean_mm"] <= 1.0 + 1e-6 and up["max_mm"] <= 1.0 + 1e-6


def test_a_bottle_is_grasped_by_its_neck_on_its_axis() -> None:
    v, name, truth = _true_surface(1)
    assert name == "bottle"
    g = grasp_geometry(v, truth, support_z_m=0.40)  # type: ignore[arg-type]
    axis = truth.T_world_object(name).translation()  # type: ignore[attr-defined]
    recipe = truth.objects[name].mesh.recipe  # type: ignore[attr-defined]
    assert g.circle
    assert np.linalg.norm(g.centre_world_m[:2] - axis[:2]) < 0.002
    # within 3.5 cm of the top, where the neck is: its diameter, not the body's
    assert g.centre_world_m[2] == pytest.approx(0.40 + recipe["height"] - 0.035, abs=0.002)
    assert g.width_m == pytest.approx(2 * recipe["neck_radius"], abs=0.002)


def test_a_bracket_is_grasped_by_its_upright_at_a_reachable_height() -> None:
    v, name, truth = _true_surface(2)
    assert name == "bracket"
    g = grasp_geometry(v, truth, support_z_m=0.40)  # type: ignore[arg-type]
    recipe = truth.objects[name].mesh.recipe  # type: ignore[attr-defined]
    assert not g.circle
    # on the upright: the surface points at the grasp height are within its half-diagonal
    band = v[np.abs(v[:, 2] - g.centre_world_m[2]) < 0.005]
    upright_centre = band[:, :2].mean(axis=0)
    assert np.linalg.norm(g.centre_world_m[:2] - upright_centre) < 0.003
    # the fingertips (2.5 cm below the TCP) stay ≥ 1.5 cm above the table
    assert g.centre_world_m[2] >= 0.40 + 0.04 - 1e-9
    # across the upright: no wider than its width and thickness allow, along the closing axis
    assert g.width_m <= np.hypot(recipe["width"], recipe["thickness"]) + 0.002
    y = closing_axis_world(truth.robot, g.centre_world_m)  # type: ignore[attr-defined]
    assert abs(y[2]) < 1e-9


def test_the_object_region_is_the_unmodelled_object_on_the_table() -> None:
    world = unknown_object_world(0)
    twin = world.scene
    camera = twin.camera("rgbd")
    frame = render_depth(scene_meshes(world.true_scene()), camera).depth_m
    report = detect_changes(frame, scene_meshes(twin), camera)
    region = object_region(report, frame, camera, twin)
    assert region is not None
    mask, support_z = region
    assert support_z == pytest.approx(0.40, abs=1e-9)
    truth = render_depth(scene_meshes(world.true_scene()), camera)
    mug = truth.object_mask("mug")
    # the mug's pixels are in the region, and the region is the mug's (grown by 4 px)
    assert (mask & mug).sum() >= 0.98 * mug.sum()
    assert mask.sum() <= 1.6 * mug.sum()


@pytest.mark.slow
def test_a_bottle_is_reconstructed_the_moved_box_noticed_and_the_bottle_lifted() -> None:
    m = get_mission("unknown-object")
    r = m.run(m.world(1), MissionSettings(seed=1))
    assert r["object"] == "bottle"
    assert r["reconstruction"]["mean_mm"] <= 2.0 and r["reconstruction"]["p95_mm"] <= 5.0
    assert r["frames_used"] == 4
    mv = r["moved_object"]
    assert mv["before_pose_error_mm"] >= 20.0  # the site moved it 2–4 cm
    assert mv["detected_in_frame"] == 1
    assert mv["pose_error_mm"] <= 2.0 and mv["pose_error_deg"] <= 1.0
    assert r["lift_mm"] >= 50.0 and r["held_s"] >= 2.0 and r["success"]


@pytest.mark.slow
def test_without_live_updating_the_twin_keeps_the_box_where_it_was() -> None:
    m = get_mission("unknown-object")
    r = m.run(m.world(1), MissionSettings(seed=1, live_update=False))
    mv = r["moved_object"]
    assert mv["detected_in_frame"] == 1  # still compared …
    assert mv["pose_error_mm"] == pytest.approx(
        mv["before_pose_error_mm"], abs=1e-6
    )  # … not applied
    assert r["frames_used"] == 3
