"""Mission unknown-object: the registry's entry, the object's region in a compared frame, the
grasp from a surface, the reconstruction's error, and whole runs (slow)."""

from __future__ import annotations

import numpy as np
import pytest

from teletwin.errors import MissionError
from teletwin.geometry import SE3, SO3
from teletwin.master import detect_changes
from teletwin.missions import MissionSettings, get_mission, mission_names
from teletwin.missions.unknown_object import (
    feel_gap_m,
    grasp_geometry,
    object_region,
    reconstruction_error_mm,
    unknown_feel_plan,
    unknown_grasp_plan,
)
from teletwin.perception import sample_surface
from teletwin.render import render_depth, scene_meshes
from teletwin.scene import closing_axis_world, procedural_mesh, unknown_object_world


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


def test_a_bottle_is_grasped_by_its_neck_on_its_axis_above_its_shoulder() -> None:
    v, name, truth = _true_surface(1)
    assert name == "bottle"
    g = grasp_geometry(v, truth, support_z_m=0.40)  # type: ignore[arg-type]
    axis = truth.T_world_object(name).translation()  # type: ignore[attr-defined]
    recipe = truth.objects[name].mesh.recipe  # type: ignore[attr-defined]
    assert g.circle and not g.vessel
    assert np.linalg.norm(g.centre_world_m[:2] - axis[:2]) < 0.002
    # its neck's diameter, not the body's
    assert g.width_m == pytest.approx(2 * recipe["neck_radius"], abs=0.002)
    # 3.5 cm below the top the fingertips (2.5 cm lower) would be on the shoulder: the pads
    # go up until their lower edges are on the neck (within 5 mm above where it starts),
    # the palm clearing the top by more than before
    neck_z = 0.40 + recipe["body_height"] + recipe["shoulder_height"]
    tips_z = g.centre_world_m[2] - truth.robot.finger_tip_m  # type: ignore[attr-defined]
    assert 0.40 + recipe["height"] - 0.035 - truth.robot.finger_tip_m < neck_z  # type: ignore[attr-defined]
    assert neck_z <= tips_z <= neck_z + 0.005
    assert g.centre_world_m[2] > 0.40 + recipe["height"] - 0.035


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


def _mug_on_the_table(handle_along_closing_axis: float, **dims: float) -> tuple[np.ndarray, object]:
    """Points on the outside of a mug at (0.55, 0.05) on the table (z = 0.40), its handle
    turned ``handle_along_closing_axis`` rad from the fingers' +y closing axis there (its
    inside, deep below the rim, is not what a reconstruction holds)."""
    twin = unknown_object_world(0).scene
    p = np.array([0.55, 0.05, 0.40])
    y = closing_axis_world(twin.robot, p)
    mesh = procedural_mesh("mug", dims)
    pts, _ = sample_surface(mesh.vertices_m, mesh.faces, 8000, np.random.default_rng(1))
    pts = pts[np.hypot(pts[:, 0], pts[:, 1]) > float(mesh.recipe["radius"]) - 0.001]
    yaw = float(np.arctan2(y[1], y[0])) + handle_along_closing_axis
    T = SE3.from_rotation_and_translation(SO3.from_z_radians(yaw), p)
    return T.apply(pts), twin


def test_a_mug_is_held_by_the_top_12_mm_of_its_wall_above_its_handle() -> None:
    # the handle (its top 16 mm below the rim) in the +y finger's way
    v, twin = _mug_on_the_table(0.0, radius=0.032, height=0.09, handle_low=0.02, handle_high=0.070)
    g = grasp_geometry(v, twin, support_z_m=0.40)  # type: ignore[arg-type]
    assert g.circle and g.vessel
    assert np.linalg.norm(g.centre_world_m[:2] - [0.55, 0.05]) < 0.002
    assert g.width_m == pytest.approx(0.064, abs=0.002)
    tips_z = g.centre_world_m[2] - twin.robot.finger_tip_m  # type: ignore[attr-defined]
    assert tips_z == pytest.approx(0.40 + 0.09 - 0.012, abs=0.001)  # the rim band
    assert tips_z >= 0.40 + 0.070 + 0.004 + 0.003  # ≥ 3 mm above the handle's top


def test_a_handle_near_the_rim_lifts_the_fingertips_above_it_or_leaves_no_grasp() -> None:
    # its top 8 mm below the rim, in the −y finger's way: the fingertips go 3 mm above it
    v, twin = _mug_on_the_table(np.pi, radius=0.032, height=0.09, handle_high=0.078)
    g = grasp_geometry(v, twin, support_z_m=0.40)  # type: ignore[arg-type]
    tips_z = g.centre_world_m[2] - twin.robot.finger_tip_m  # type: ignore[attr-defined]
    assert tips_z == pytest.approx(0.40 + 0.078 + 0.004 + 0.003, abs=0.001)
    # turned across the fingers' way, the same handle does not matter
    v, twin = _mug_on_the_table(np.pi / 2, radius=0.032, height=0.09, handle_high=0.078)
    g = grasp_geometry(v, twin, support_z_m=0.40)  # type: ignore[arg-type]
    tips_z = g.centre_world_m[2] - twin.robot.finger_tip_m  # type: ignore[attr-defined]
    assert tips_z == pytest.approx(0.40 + 0.09 - 0.012, abs=0.001)
    # its top 2 mm below the rim: no rim to hold
    v, twin = _mug_on_the_table(0.0, radius=0.032, height=0.09, handle_high=0.084)
    with pytest.raises(MissionError, match="below the rim"):
        grasp_geometry(v, twin, support_z_m=0.40)  # type: ignore[arg-type]


def test_a_body_wider_than_the_open_gripper_is_not_grasped() -> None:
    # 2 × 44 mm = 88 mm across: the gripper opens 95 mm, 5 mm clear each side is 85 mm
    v, twin = _mug_on_the_table(np.pi / 2, radius=0.044, height=0.09, handle_width=0.014)
    with pytest.raises(MissionError, match="wide along the closing axis"):
        grasp_geometry(v, twin, support_z_m=0.40)  # type: ignore[arg-type]


def test_a_bracket_is_squeezed_to_its_sheet_and_lifted_by_how_far_it_may_hang() -> None:
    # seed 14: the upright's sheet is turned 70° from the closing axis (its normal 20°)
    v, name, truth = _true_surface(14)
    g = grasp_geometry(v, truth, support_z_m=0.40)  # type: ignore[arg-type]
    recipe = truth.objects[name].mesh.recipe  # type: ignore[attr-defined]
    assert not g.circle and not g.vessel
    assert g.narrowest_m <= recipe["thickness"] + 0.001 < g.width_m
    # its foot's far end: ≈ the foot's length from the upright, at the table
    height = g.centre_world_m[2] - 0.40
    reach = np.hypot(recipe["length"], height)
    assert g.hang_drop_m == pytest.approx(reach - height, abs=0.006)
    start = (np.array([0.3, 0.0, 0.6]), np.pi / 2, 0.05)
    plan = unknown_grasp_plan(truth, g, start=start)  # type: ignore[arg-type]
    wps = {w.label: w for w in plan.waypoints}
    # closed, held by the 2.5 N cap (it may turn on when lifted: the pads follow it)
    assert wps["grasp object"].gripper_m == 0.0 and wps["hold object"].gripper_m == 0.0
    assert wps["grasp object"].grip_force_n == pytest.approx(2.5)
    # felt (6 mm): the same closed grip, from where the feel left the hand
    at = (g.centre_world_m, np.pi / 2, 0.0)
    felt = unknown_grasp_plan(truth, g, start=at, felt_width_m=0.006, felt_force_n=2.5)  # type: ignore[arg-type]
    assert felt.waypoints[0].label == "grasp object"
    assert all(w.gripper_m == 0.0 and w.grip_force_n == 2.5 for w in felt.waypoints)
    rise = wps["lift object"].p_world[2] - wps["grasp object"].p_world[2]
    assert rise == pytest.approx(0.065 + g.hang_drop_m, abs=1e-9)
    assert wps["lift object"].duration_s == pytest.approx(1.5 * rise / 0.065)


def test_a_bracket_along_the_closing_axis_is_held_by_its_ends() -> None:
    # seed 2: the sheet turned 18° from the closing axis: the pads meet its two ends
    v, name, truth = _true_surface(2)
    g = grasp_geometry(v, truth, support_z_m=0.40)  # type: ignore[arg-type]
    recipe = truth.objects[name].mesh.recipe  # type: ignore[attr-defined]
    assert g.narrowest_m == g.width_m
    assert g.width_m == pytest.approx(
        recipe["width"] * np.cos(np.radians(18)) + recipe["thickness"] * np.sin(np.radians(18)),
        abs=0.004,
    )
    start = (np.array([0.3, 0.0, 0.6]), np.pi / 2, 0.05)
    plan = unknown_grasp_plan(truth, g, start=start)  # type: ignore[arg-type]
    squeeze = {w.label: w for w in plan.waypoints}["grasp object"].gripper_m
    # 6 N through 3000 N/m and 2000 N/m per side, and 1 cm for the unseen far face
    assert squeeze == pytest.approx(g.width_m - 2 * (6 / 3000 + 6 / 2000) - 0.01, abs=1e-9)


def test_a_round_body_is_felt_gently_then_squeezed_from_the_felt_width() -> None:
    # a 64 mm mug's rim: the twin saw 64 mm; K_series 1200 N/m (3000 in series with 2000)
    v, twin = _mug_on_the_table(np.pi / 2, radius=0.032, height=0.09)
    g = grasp_geometry(v, twin, support_z_m=0.40)  # type: ignore[arg-type]
    gap = feel_gap_m(twin, g)  # type: ignore[arg-type]
    # 1 N takes 2 · 1/1200 m of overlap, and 5 mm more: both pads reach their 1 N cap
    assert gap == pytest.approx(g.width_m - 2 / 1200 - 0.005, abs=1e-12)
    start = (np.array([0.3, 0.0, 0.6]), np.pi / 2, 0.05)
    feel = unknown_feel_plan(twin, g, start=start, gap_m=gap)  # type: ignore[arg-type]
    assert [w.label for w in feel.waypoints] == ["approach object", "descend", "feel object"]
    assert feel.waypoints[-1].gripper_m == gap and feel.waypoints[-1].grip_force_n == 1.0
    # the gripper felt 66 mm (the far side wider than the seen one mirrored)
    at = (g.centre_world_m, np.pi / 2, gap)
    plan = unknown_grasp_plan(twin, g, start=at, felt_width_m=0.066)  # type: ignore[arg-type]
    wps = {w.label: w for w in plan.waypoints}
    assert "approach object" not in wps and "descend" not in wps  # the hand is there
    # take up: where the site's servo (2000 N/m) holds 1 N uncapped on the felt width,
    # so raising the cap moves nothing; then 6 N through 3000 and 2000 N/m per side
    take_up = wps["take up"].gripper_m
    assert take_up == pytest.approx(0.066 - 2 * (1 / 3000 + 1 / 2000), abs=1e-12)
    opening = 0.066 - 2 * 1.0 / 3000  # the site's pads 1/3 mm into the mug at 1 N
    assert 2000 * (opening - take_up) / 2 == pytest.approx(1.0, abs=1e-9)
    assert wps["take up"].grip_force_n == 1.0
    assert wps["grasp object"].gripper_m == pytest.approx(0.066 - 0.010, abs=1e-12)
    assert wps["grasp object"].grip_force_n == pytest.approx(15.0)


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
    # held by its neck above the shoulder, felt before the squeeze: the gripper's width is
    # the neck's (±1 mm), and the virtual force follows the site's within 5 % of 20 N
    recipe = m.world(1).unmodelled["bottle"].mesh.recipe  # type: ignore[union-attr]
    assert r["felt"]["at_cap"]
    assert r["felt"]["width_m"] == pytest.approx(2 * recipe["neck_radius"], abs=0.001)
    assert r["force"]["error_max_pct_fs"] <= 5.0


@pytest.mark.slow
def test_a_mug_whose_hidden_side_is_wider_is_felt_and_its_force_follows_the_site() -> None:
    # seed 3: the mesh's rim, mirrored, is 59 mm across the pads; the far side (unseen, with
    # the handle's root) makes it 63 mm. Squeezed from the seen width the twin felt 6.4 N
    # where the site measured 8.5 N (10.9 % F.S.).
    m = get_mission("unknown-object")
    r = m.run(m.world(3), MissionSettings(seed=3))
    assert r["object"] == "mug" and r["success"]
    felt = r["felt"]
    assert felt["at_cap"] and felt["force_n"] == 1.0
    assert felt["width_m"] - r["grasp"]["width_mm"] / 1000 >= 0.003  # wider than seen
    assert r["force"]["error_max_pct_fs"] <= 5.0
    # the felt width is a model update under the hand; at the 1 N cap nothing moves
    mu = r["force"]["model_update"]
    assert mu["updates_in_contact"] == 1 and mu["max_rate_n_per_s"] <= mu["bound_n_per_s"]


@pytest.mark.slow
@pytest.mark.parametrize(
    ("seed", "shape"),
    [(0, "mug"), (11, "bracket")],  # the handle hidden behind the mug; the sheet turned 46°
)
def test_a_mug_by_its_rim_and_a_turned_bracket_by_its_sheet_are_lifted(
    recorded_run, seed: int, shape: str
) -> None:
    m = get_mission("unknown-object")
    if seed == 0:  # the recorded run test_replay replays (run_missions), made once for both
        r = recorded_run(["unknown-object"], 0)[1]["unknown-object"]
    else:
        r = m.run(m.world(seed), MissionSettings(seed=seed))
    assert r["object"] == shape
    g = r["grasp"]
    if shape == "mug":  # the pads' lower edges 12 mm below the rim, the TCP above it
        assert g["vessel"] and g["centre_world_m"][2] == pytest.approx(g["top_z_m"] + 0.013)
    else:  # squeezed to the sheet (≤ 5 mm seen of its 5.1 mm), felt at 2.5 N once turned
        assert g["narrowest_mm"] <= 5.5 < g["width_mm"]
        assert r["felt"]["force_n"] == 2.5
        assert r["felt"]["width_m"] == pytest.approx(0.0051, abs=0.001)
    assert r["force"]["error_max_pct_fs"] <= 5.0
    assert r["peak_finger_force_n"] <= 20.0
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
