"""Markerless calibration from model edges: rendered images of the real site, known answers."""

from __future__ import annotations

import os
import re

os.environ.setdefault("MUJOCO_GL", "egl")

from collections.abc import Collection, Mapping, Sequence
from dataclasses import replace

import cv2
import numpy as np
import pytest

from teletwin.calibrate import EdgeOptions, calibrate_edges, simulate_clicks
from teletwin.calibrate.edges import (
    _boxes,
    _CameraMounts,
    _compiled_pass,
    _EdgeTerm,
    _match,
    _Matched,
    _Projector,
    _Rig,
    _runs,
    _sample,
    _solve_pass,
    _stack_levels,
    correlation_inflation,
    image_pyramid,
    search_along_normals,
    tukey_weights,
)
from teletwin.calibrate.lm import numerical_jacobian
from teletwin.calibrate.model import PosedPoints
from teletwin.camera import Camera
from teletwin.clock import SimClock
from teletwin.errors import CalibrationError
from teletwin.geometry import SE3, SO3
from teletwin.missions.pose_error import LEVER_POSE, line_of_sight, pose_error
from teletwin.render import EdgeSamples, visible_edge_samples
from teletwin.scene import Geom, Scene, World, load_world
from teletwin.sim import SimSite

STEREO = ("left", "right")


def degrade(image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The bench's camera: 20 % darker plus 10 grey levels (lighting), blur σ 0.7 px, noise
    σ 2 grey levels."""
    f = image.astype(np.float64) * 0.8 + 10.0
    f = cv2.GaussianBlur(f, (0, 0), 0.7)
    f += rng.normal(0.0, 2.0, f.shape)
    return np.clip(np.round(f), 0, 255).astype(np.uint8)


@pytest.fixture(scope="module")
def world() -> World:
    return load_world("smoke-lever")


@pytest.fixture(scope="module")
def images(world: World) -> dict[str, np.ndarray]:
    """The real site (the default world: lever 4.5 cm along, 1 cm across, 3° off) as seen."""
    clock = SimClock()
    site = SimSite(world, clock=clock, seed=0)
    try:
        clock.advance(0.5)
        site.step()
        rng = np.random.default_rng(0)
        return {c: degrade(site.render(c).rgb, rng) for c in STEREO}
    finally:
        site.close()


def _errors(nominal: Scene, truth: Scene, estimate: dict[str, float], cams: Sequence[str]):
    los = line_of_sight(nominal, cams, truth.T_world_object("lever").translation())
    return pose_error(nominal.with_values(estimate), truth, "lever", los)


def test_stereo_edges_recover_the_design_error(world: World, images) -> None:
    res = calibrate_edges(world.scene, images, LEVER_POSE, sampler=visible_edge_samples)
    e = _errors(world.scene, world.true_scene(), res.estimate, STEREO)
    # Measured 0.19 mm along, 0.03 mm across, 0.01° (the design error: 46 mm, 3°; 0.80 mm
    # along without the limb offsets); the bounds leave 2x for the noise draw.
    assert e.along_m < 0.5e-3 and e.across_m < 0.3e-3 and abs(np.degrees(e.yaw_rad)) < 0.15
    assert res.converged and res.trusted, res.problems
    assert res.rms_px_before > 3.0 and res.rms_px_after < 0.5
    # σ covers the error it reports on (within 3 sigma), and is not absurdly loose (< 5 mm).
    for p in res.parameters:
        err = abs(p.estimate - world.true_value(p.name))
        assert err < 3 * p.sigma, (p.name, err, p.sigma)
        assert p.sigma < (5e-3 if p.unit == "m" else np.deg2rad(1.0))


def test_one_camera_is_enough_for_the_lever(world: World, images) -> None:
    res = calibrate_edges(
        world.scene, {"left": images["left"]}, LEVER_POSE, sampler=visible_edge_samples
    )
    e = _errors(world.scene, world.true_scene(), res.estimate, ["left"])
    # Measured 0.76 mm along, 0.03 mm across, 0.03°.
    assert e.along_m < 2.5e-3 and e.across_m < 0.3e-3 and abs(np.degrees(e.yaw_rad)) < 0.15
    assert res.trusted, res.problems


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_the_papers_error_in_other_directions_is_inside_the_basin(world, images, sign) -> None:
    # The same size as the paper's error (4.5 cm along, 1 cm across, 3°), other signs.
    truth = world.true_scene()
    los = line_of_sight(world.scene, STEREO, truth.T_world_object("lever").translation())
    across = np.cross(los, [0.0, 0.0, 1.0])
    across /= np.linalg.norm(across)
    d = sign * 0.045 * los - sign * 0.010 * across
    nominal = truth.with_offsets(
        {"lever.position.x": d[0], "lever.position.y": d[1], "lever.position.z": d[2],
         "lever.yaw": np.deg2rad(-3.0 * sign)}
    )  # fmt: skip
    res = calibrate_edges(nominal, images, LEVER_POSE, sampler=visible_edge_samples)
    e = _errors(nominal, truth, res.estimate, STEREO)
    assert e.along_m < 2.0e-3 and e.across_m < 0.3e-3 and abs(np.degrees(e.yaw_rad)) < 0.15
    assert res.trusted


def test_a_lock_onto_other_edges_is_not_trusted(world: World, images) -> None:
    # 4.5 cm across the line of sight (22 px) is outside the basin: the fit ends on other
    # edges, and fewer than MIN_SUPPORT of the model's samples find an edge there.
    truth = world.true_scene()
    nominal = truth.with_offsets({"lever.position.z": 0.045, "lever.yaw": np.deg2rad(3.0)})
    res = calibrate_edges(nominal, images, LEVER_POSE, sampler=visible_edge_samples)
    e = _errors(nominal, truth, res.estimate, STEREO)
    assert e.across_m > 0.02  # measured 42 mm
    assert not res.trusted
    assert any("the model is not where it is drawn" in p for p in res.problems)


def _bench_seed_61(world: World) -> tuple[Scene, np.ndarray]:
    """bench_calibration_auto's seed 61 (the real lever, the left camera's image): the lever
    of the default world + N(0, 2 mm) per axis and N(0, 0.2°) yaw; the image with a gain,
    an offset, blur σ 0.7 px and noise σ 2 grey levels — the same draws as the bench's."""
    rng = np.random.default_rng([1, 61])
    errors = dict(world.errors)
    for n in LEVER_POSE[:3]:
        errors[n] = errors.get(n, 0.0) + float(rng.normal(0.0, 0.002))
    errors["lever.yaw"] = errors.get("lever.yaw", 0.0) + float(rng.normal(0.0, np.deg2rad(0.2)))
    real = World(scene=world.scene, errors=errors, source="smoke-lever+seed61")
    clock = SimClock()
    site = SimSite(real, clock=clock, seed=61)
    try:
        clock.advance(0.5)
        site.step()
        rng = np.random.default_rng([2, 61])
        gain, offset = rng.uniform(0.75, 0.95), rng.uniform(0.0, 15.0)
        f = cv2.GaussianBlur(site.render("left").rgb.astype(np.float64), (0, 0), 0.7)
        f = gain * f + offset + rng.normal(0.0, 2.0, f.shape)
    finally:
        site.close()
    return real.true_scene(), np.clip(np.rint(f), 0, 255).astype(np.uint8)


class _Drawn:
    """visible_edge_samples, recording the lever's pose each time the edges are drawn."""

    def __init__(self) -> None:
        self.at: list[np.ndarray] = []

    def __call__(
        self,
        scene: Scene,
        camera: Camera,
        *,
        objects: Collection[str],
        spacing_px: float,
        occluders: Sequence[Geom],
        moved: Mapping[str, SE3] | None = None,
    ) -> EdgeSamples:
        T = scene.T_world_object("lever")
        if moved and "lever" in moved:
            T = moved["lever"] @ T
        roll, pitch, yaw = (float(a) for a in T.rotation().as_rpy_radians())
        self.at.append(np.array([*T.translation(), roll, pitch, yaw]))
        return visible_edge_samples(
            scene, camera, objects=objects, spacing_px=spacing_px, occluders=occluders,
            moved=moved,
        )  # fmt: skip


def test_a_fixed_point_of_stale_edges_is_not_trusted(world: World) -> None:
    # Seed 61 of the bench, left camera alone, the fast schedule (edges drawn again only
    # after the model moved 2 px): its passes came to rest on re-projected samples of the
    # model's edges as they were several passes before, 4.7 mm and 4.0° from the truth, and
    # that was reported trusted (residual scale 0.81; the good fits 0.29-0.35). The finest
    # level now stops only after a pass on edges drawn at the estimate moved it by less
    # than its sigma: there the fit walks on to the true edges (measured 0.6 mm, 0.02°).
    truth, image = _bench_seed_61(world)
    drawn = _Drawn()
    res = calibrate_edges(
        world.scene, {"left": image}, LEVER_POSE, sampler=drawn, options=EdgeOptions()
    )
    e = _errors(world.scene, truth, res.estimate, ["left"])
    wrong = np.hypot(e.along_m, e.across_m) > 2e-3 or abs(np.degrees(e.yaw_rad)) > 0.5
    assert not (res.trusted and wrong), (e, res.solver)
    assert e.along_m < 1.5e-3 and abs(np.degrees(e.yaw_rad)) < 0.3
    # The estimate reported is within its sigma of where the edges were last drawn.
    if res.converged:
        last: dict[str, float] = dict(zip(LEVER_POSE, drawn.at[-1].tolist(), strict=True))
        for p in res.parameters:
            assert abs(p.estimate - last[p.name]) < p.sigma, (p.name, p.estimate, last)


def test_one_camera_alone_draws_its_edges_at_every_pass(world: World) -> None:
    # With one camera the default schedule is ONE_CAMERA_OPTIONS: each pass draws the
    # visible edges at its estimate and converges its LM (77 % of the bench's seeds
    # trusted, none wrong; the fast schedule 60 %). Seed 61: trusted and right.
    truth, image = _bench_seed_61(world)
    drawn = _Drawn()
    res = calibrate_edges(world.scene, {"left": image}, LEVER_POSE, sampler=drawn)
    e = _errors(world.scene, truth, res.estimate, ["left"])
    assert res.trusted, res.problems
    assert e.along_m < 1.5e-3 and e.across_m < 0.3e-3 and abs(np.degrees(e.yaw_rad)) < 0.3
    # One drawing per pass (a level's first pass uses the level's own, at its start).
    assert len(drawn.at) == res.starts[0].iterations


def test_clicks_join_the_edges(world: World, images) -> None:
    # A clicked point with its own sigma enters the same problem: clicks alone on two
    # features leave the pose undetermined; with the edges it is as good as edges alone.
    clicks = simulate_clicks(
        world.true_scene(), cameras=["left"], features="lever.handle_tip", sigma_px=0.5,
        rng=np.random.default_rng(3),
    )  # fmt: skip
    res = calibrate_edges(
        world.scene, images, LEVER_POSE, sampler=visible_edge_samples, points=clicks.points
    )
    e = _errors(world.scene, world.true_scene(), res.estimate, STEREO)
    assert e.along_m < 2.0e-3 and e.across_m < 0.3e-3
    assert len(res.points) == 1 and res.points[0].normalised < 4.0


def test_a_camera_mount_error_from_the_whole_models_edges() -> None:
    # The left camera 6 mm higher and turned 0.34° in yaw, 0.23° in pitch; the objects
    # where the design data says. Its mount is measured against every object's edges.
    base = load_world("smoke-lever")
    errors = {
        "camera.left.yaw": 0.006,
        "camera.left.pitch": -0.004,
        "camera.left.position.z": 0.006,
    }
    world = World(scene=base.scene, errors=errors)
    clock = SimClock()
    site = SimSite(world, clock=clock, seed=0)
    try:
        clock.advance(0.5)
        site.step()
        image = degrade(site.render("left").rgb, np.random.default_rng(0))
    finally:
        site.close()
    est = [f"camera.left.{k}" for k in ("position.x", "position.y", "position.z", "roll",
                                         "pitch", "yaw")]  # fmt: skip
    r = calibrate_edges(world.scene, {"left": image}, est, sampler=visible_edge_samples)
    assert r.trusted, r.problems
    e = np.array([r.estimate[n] - world.true_value(n) for n in est])
    sig = np.array([r.sigma[n] for n in est])
    # Measured: position 0.18 / 0.31 / 0.47 mm, angles 0.09 / 0.30 / 0.27 mrad, each < 2 σ.
    assert np.linalg.norm(e[:3]) < 1.5e-3 and np.abs(e[3:]).max() < 1e-3, e
    assert np.all(np.abs(e) < 3 * sig), (e, sig)


def test_a_robot_base_parameter_needs_points(world: World, images) -> None:
    # The robot is not drawn by the model's edges (its links are the markers' part).
    with pytest.raises(CalibrationError, match=r"'robot\.base\.yaw' is not a pose parameter"):
        calibrate_edges(
            world.scene, images, [*LEVER_POSE, "robot.base.yaw"], sampler=visible_edge_samples
        )


def test_a_shape_parameter_needs_points(world: World, images) -> None:
    with pytest.raises(CalibrationError, match=r"'lever\.length' is not a pose parameter"):
        calibrate_edges(
            world.scene, images, [*LEVER_POSE, "lever.length"], sampler=visible_edge_samples
        )


@pytest.mark.parametrize(
    ("images_of", "says"),
    [
        ({"middle": np.zeros((480, 640, 3), np.uint8)}, "unknown camera 'middle'"),
        ({"left": np.zeros((240, 320, 3), np.uint8)}, "expected 480x640 uint8"),
        ({}, "no images given"),
    ],
)
def test_bad_images_are_refused(world: World, images_of, says) -> None:
    with pytest.raises(CalibrationError, match=says):
        calibrate_edges(world.scene, images_of, LEVER_POSE, sampler=visible_edge_samples)


def test_no_edge_in_a_blank_image_is_an_error(world: World) -> None:
    blank = {"left": np.full((480, 640, 3), 90, np.uint8)}
    with pytest.raises(CalibrationError, match="no edge of \\['lever'\\] found"):
        calibrate_edges(world.scene, blank, LEVER_POSE, sampler=visible_edge_samples)


# ----------------------------------------------------------------------------- pieces
def _step_image(edges_x: Sequence[tuple[float, float]], rows: slice = slice(None)) -> np.ndarray:
    """Grey 100x100 image, 50 grey; each (x, jump) adds ``jump`` right of x (anti-aliased)."""
    x = np.arange(100, dtype=np.float64)
    img = np.full((100, 100), 50.0)
    for x0, jump in edges_x:
        img[rows] += jump * np.clip(x - x0 + 0.5, 0.0, 1.0)[None, :]
    return cv2.GaussianBlur(img, (0, 0), 0.8).astype(np.float32)


def test_search_finds_a_step_to_a_tenth_of_a_pixel() -> None:
    grey = _step_image([(52.3, 80.0)])
    pixel = np.array([[50.0, y] for y in range(30, 70, 4)])
    normal = np.tile([1.0, 0.0], (len(pixel), 1))
    offset, ok = search_along_normals(
        grey, pixel, normal, np.zeros(len(pixel), dtype=np.intp), search_px=4, min_gradient=4.0
    )
    assert ok.all()
    np.testing.assert_allclose(offset, 2.3, atol=0.1)


def test_search_keeps_the_polarity_of_the_edge() -> None:
    # Dark → bright at x = 52.3 in every row; in rows 60+ a stronger bright → dark edge at
    # x = 48.6 lies nearer to the drawn edge. The group's vote (most rows see the rising
    # edge) keeps those rows on the rising edge instead of the stronger falling one.
    grey = _step_image([(52.3, 60.0)])
    grey[60:] = _step_image([(52.3, 60.0), (48.6, -120.0)])[60:]
    pixel = np.array([[50.0, y] for y in range(20, 70, 4)])
    normal = np.tile([1.0, 0.0], (len(pixel), 1))
    offset, ok = search_along_normals(
        grey, pixel, normal, np.zeros(len(pixel), dtype=np.intp), search_px=4, min_gradient=4.0
    )
    assert ok.all()
    np.testing.assert_allclose(offset, 2.3, atol=0.15)


def test_search_reports_no_edge_beyond_its_range_or_too_weak() -> None:
    far = _step_image([(58.0, 80.0)])  # 8 px away, range 4
    weak = _step_image([(52.0, 3.0)])
    pixel = np.array([[50.0, 50.0]])
    normal = np.array([[1.0, 0.0]])
    for grey in (far, weak):
        _, ok = search_along_normals(
            grey, pixel, normal, np.zeros(1, dtype=np.intp), search_px=4, min_gradient=4.0
        )
        assert not ok[0]


def test_one_search_over_stacked_images_finds_what_each_image_alone_does() -> None:
    # Two cameras' images of different widths, one cut to a box, searched in one stack:
    # the same offsets as searching each (cut) image alone, at both levels, near borders.
    rng = np.random.default_rng(2)
    images = {
        "a": np.clip(rng.normal(100, 40, (60, 80)), 0, 255).astype(np.uint8),
        "b": np.clip(rng.normal(100, 40, (60, 70)), 0, 255).astype(np.uint8),
    }
    boxes = {"a": (0, 0, 80, 60), "b": (10, 4, 70, 60)}  # b: x0, y0 multiples of 2
    stacks = _stack_levels(images, boxes, 2, blur_sigma_px=0.5, pad_px=8)
    n = 40
    for level, (grey, origin) in enumerate(stacks):
        scale = 2.0**level
        for c, cam in enumerate(images):
            x0, y0, x1, y1 = boxes[cam]
            alone = image_pyramid(images[cam][y0:y1, x0:x1], 2, blur_sigma_px=0.5)[level]
            # Pixels (full resolution) inside the box, some 2 px from its border.
            px = np.column_stack([rng.uniform(x0 + 2, x1 - 3, n), rng.uniform(y0 + 2, y1 - 3, n)])
            normal = rng.normal(size=(n, 2))
            normal /= np.linalg.norm(normal, axis=1, keepdims=True)
            group = np.arange(n) // 4
            at = (px + 0.5) / scale - 0.5
            got = search_along_normals(grey, at + origin[c], normal, group, search_px=3,
                                       min_gradient=4.0)  # fmt: skip
            want = search_along_normals(alone, at - np.array([x0, y0]) / scale, normal, group,
                                        search_px=3, min_gradient=4.0)  # fmt: skip
            np.testing.assert_array_equal(got[1], want[1])
            np.testing.assert_allclose(got[0], want[0], atol=1e-4)


def test_tukey_weights_vanish_beyond_the_cutoff() -> None:
    r = np.array([0.0, 1.0, -1.0, 2.0, -2.0, 100.0])
    w, scale = tukey_weights(r, floor=0.1)
    assert scale == pytest.approx(1.4826 * 1.5)  # MAD of |r| = median(0,1,1,2,2,100) = 1.5
    assert w[0] == 1.0 and w[-1] == 0.0
    assert w[1] == pytest.approx((1 - (1 / (4.685 * scale)) ** 2) ** 2)


def test_correlation_inflation_of_independent_and_of_correlated_residuals() -> None:
    rng = np.random.default_rng(0)
    cluster = np.repeat(np.arange(50), 40)
    iid = rng.normal(size=2000)
    assert correlation_inflation(iid, np.ones(2000), cluster) == pytest.approx(1.0, abs=0.1)
    ar = np.empty(2000)  # AR(1), rho = 0.6 → inflation 4
    ar[0] = rng.normal()
    for i in range(1, 2000):
        ar[i] = 0.6 * ar[i - 1] + 0.8 * rng.normal()
    assert correlation_inflation(ar, np.ones(2000), cluster) == pytest.approx(4.0, rel=0.2)


def test_edge_jacobian_matches_central_differences(world: World) -> None:
    # Point-to-line residuals of samples on the lever and the fan box in both cameras, all
    # six pose parameters of the lever and the box's position: analytic against numeric.
    scene = world.scene
    names = [*LEVER_POSE[:3], "lever.roll", "lever.pitch", "lever.yaw", "box.position.x"]
    rng = np.random.default_rng(1)
    n = 40
    frames = ["lever"] * 30 + ["box"] * 10
    cams = ["left", "right"] * 20
    normal = rng.normal(size=(n, 2))
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    rig = _Rig.of(scene, names, ["left", "right"], {"lever", "box"})
    posed = _Projector(
        rig, rng.uniform(-0.1, 0.1, (n, 3)),
        np.array([rig.frames.index(f) for f in frames]),
        np.array([("left", "right").index(c) for c in cams]),
    )  # fmt: skip
    m = _Matched(np.arange(n), rng.uniform(100, 400, (n, 2)), normal, np.arange(n) // 5, 0.5, n)
    term = _EdgeTerm(posed, m, _CameraMounts(scene, names))
    x = np.array([scene.value(nm) for nm in names]) + rng.normal(0.0, 0.02, len(names))
    J = term.jacobian(x)
    J_num = numerical_jacobian(
        term.residuals, x, term.residuals(x), step=np.full(len(names), 1e-6), central=True
    )
    assert np.abs(J - J_num).max() < 1e-6 * np.abs(J_num).max()
    assert np.all(J[30:, :6] == 0.0) and np.all(J[:30, 6] == 0.0)  # each moves its own


def test_edge_options_are_checked() -> None:
    with pytest.raises(CalibrationError, match="search_px must be"):
        EdgeOptions(search_px=())
    with pytest.raises(CalibrationError, match="spacing_px > 0"):
        EdgeOptions(spacing_px=0.0)


def test_compiled_projection_is_posed_points(world: World) -> None:
    # The edge term's compiled projection (pixels and ∂pixel/∂x of points on two frame
    # objects in two cameras, a camera's pose replaced) against the measurement model's
    # numpy one, PosedPoints: the same maths, so equal to rounding.
    scene = world.scene
    names = [*LEVER_POSE[:3], "lever.roll", "lever.pitch", "lever.yaw", "box.position.x"]
    rng = np.random.default_rng(3)
    n = 50
    frames = ["lever"] * 30 + ["box"] * 20
    cams = ["left", "right"] * 25
    local = rng.uniform(-0.1, 0.1, (n, 3))
    rig = _Rig.of(scene, names, ["left", "right"], {"lever", "box"})
    ours = _Projector(
        rig, local, np.array([rig.frames.index(f) for f in frames]),
        np.array([("left", "right").index(c) for c in cams]),
    )  # fmt: skip
    theirs = PosedPoints(scene, names, frames, local, cams)
    x = np.array([scene.value(nm) for nm in names]) + rng.normal(0.0, 0.02, len(names))
    T = scene.camera("right").T_world_camera
    R = T.rotation().as_matrix() @ SO3.from_rpy_radians(0.01, -0.02, 0.03).as_matrix()
    cams_x = {"right": (R.T, -(R.T @ (T.translation() + 0.01)))}  # moved 1 cm and ~2°
    for c in (None, cams_x):
        uv, J = ours.evaluate(x, jacobian=True, cams=c)
        uv_ref, J_ref = theirs.evaluate(x, jacobian=True, cams=c)
        assert J is not None and J_ref is not None
        assert np.abs(uv - uv_ref).max() < 1e-9
        assert np.abs(J - J_ref).max() < 1e-9 * np.abs(J_ref).max()
        tip, _ = ours.evaluate(x, jacobian=False, local=local + 1e-3, cams=c)
        tip_ref, _ = theirs.evaluate(x, jacobian=False, local=local + 1e-3, cams=c)
        assert np.abs(tip - tip_ref).max() < 1e-9


def test_the_compiled_pass_is_the_python_pass(world: World, images) -> None:
    # A pass without clicks or camera mounts is one compiled call (match, residuals, Tukey
    # weights, the LM's steps); with clicks it is _match, _EdgeTerm, tukey_weights and
    # levenberg_marquardt. Both on the same samples and images, from the design data, at
    # each pyramid level, for a pass's two LM steps and run to convergence: the same
    # matches, weights and steps, so the same estimate, iterations, evaluations and stop.
    scene = world.scene
    names = list(LEVER_POSE)
    cameras = list(STEREO)
    opts = EdgeOptions()
    frames_of = {"lever": "lever"}
    occluders = [g for g in scene.geoms() if g.object != "lever"]
    rig = _Rig.of(scene, names, cameras, {"lever"})
    x = np.array([scene.value(nm) for nm in names])
    prior = np.array([scene.parameters[nm].sigma for nm in names])
    mounts = _CameraMounts(scene, names)
    levels = len(opts.search_px)
    for level in range(levels):
        s = _sample(scene, rig, x, names, cameras, level, {"lever"}, frames_of,
                    visible_edge_samples, opts, occluders, True)  # fmt: skip
        stack = _stack_levels(images, _boxes(s, images, levels), levels,
                              blur_sigma_px=opts.blur_sigma_px, pad_px=8)[level]  # fmt: skip
        for iterations in (2, 100):
            o = replace(opts, lm_iterations=iterations)
            term, w, scale, got = _compiled_pass(s, x, stack, level, o, x, prior, mounts, None)
            matched = _match(s, x, None, stack, level, o)
            ref_term = _EdgeTerm(s.posed, matched, mounts)
            w_ref, scale_ref = tukey_weights(ref_term.residuals(x), floor=0.1)
            ref = _solve_pass(ref_term, None, x, np.sqrt(w_ref), x, prior, iterations)
            assert len(matched.rows) > 30
            np.testing.assert_array_equal(term.m.rows, matched.rows)
            np.testing.assert_allclose(term.m.found, matched.found, rtol=0, atol=1e-9)
            np.testing.assert_allclose(w, w_ref, rtol=0, atol=1e-9)
            assert scale == pytest.approx(scale_ref, rel=1e-12)
            np.testing.assert_allclose(got.x, ref.x, rtol=0, atol=1e-11)
            assert (got.iterations, got.evaluations, got.reason, got.converged) == (
                ref.iterations, ref.evaluations, ref.reason, ref.converged,
            )  # fmt: skip
            assert got.cost == pytest.approx(ref.cost, rel=1e-9)
            np.testing.assert_allclose(term.jacobian(x), ref_term.jacobian(x), atol=1e-9)


def test_runs_number_consecutive_equal_values() -> None:
    # The samples' edge and stretch ids: equal values are consecutive (one edge's samples
    # follow each other), not necessarily sorted.
    np.testing.assert_array_equal(_runs(np.array([3, 3, 7, 7, 7, 2, 9])), [0, 0, 1, 1, 1, 2, 3])
    assert _runs(np.zeros(0, dtype=np.intp)).size == 0


def test_two_cameras_estimate_the_limbs_outward_offset(world: World, images) -> None:
    # The rendered handle's limbs lie outside the model's cylinder in the image (shading
    # darkens a limb, which moves the gradient's peak outward): at the estimate the left
    # camera found them 0.25 px out, the right 0.16 px, the box's edges 0.02 px in (bench
    # seeds 0-11). With two cameras each camera's limb offset is estimated with the pose
    # (EdgeOptions.limb_offset_px); without it the pose took up the wider handle as a
    # nearer lever (measured 0.80 mm along here; with the offsets, +0.21 and +0.16 px,
    # 0.19 mm).
    res = calibrate_edges(world.scene, images, LEVER_POSE, sampler=visible_edge_samples)
    fixed = calibrate_edges(
        world.scene, images, LEVER_POSE, sampler=visible_edge_samples,
        options=EdgeOptions(limb_offset_px=0.0),
    )  # fmt: skip
    truth = world.true_scene()
    e, e_fixed = (_errors(world.scene, truth, r.estimate, STEREO) for r in (res, fixed))
    offsets = [float(v) for v in re.findall(r"(?:left|right) ([+-][0-9.]+) px", res.solver)]
    assert len(offsets) == 2 and all(0.05 < v < 0.5 for v in offsets), res.solver
    assert "limb offsets" not in fixed.solver
    assert res.trusted and fixed.trusted
    assert e.along_m < 0.5 * e_fixed.along_m
