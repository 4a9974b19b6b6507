"""Rendered cameras match the scene's pinhole model; RGB-D noise; smoke; GL errors."""

from __future__ import annotations

import numpy as np
import pytest

from teletwin.camera import look_at
from teletwin.camera.kinect import sigma_z_m
from teletwin.clock import SimClock
from teletwin.errors import RenderError, SimError
from teletwin.scene import load_world, parse_scene
from teletwin.sim import THICK_SMOKE_BETA_PER_M, SimSite
from teletwin.sim.mjcf import fovy_deg

INTR = {"fx": 525.0, "fy": 525.0, "cx": 319.5, "cy": 239.5, "width": 640, "height": 480}
EYE, TARGET = np.array([1.6, -1.2, 1.6]), np.array([1.8, -1.0, 0.8])  # away from the robot
_PIXELS = np.array([[320.0, 240.0], [90.3, 70.6], [560.8, 410.2], [500.5, 95.1]])
_DEPTHS = np.array([0.9, 1.1, 0.8, 1.3])


def test_rendered_markers_land_where_the_camera_model_projects_them() -> None:
    from teletwin.camera import Camera, Intrinsics

    probe = Camera("c", Intrinsics(525.0, 525.0, 319.5, 239.5, 640, 480), look_at(EYE, TARGET))
    MARKERS = probe.back_project(_PIXELS, _DEPTHS).tolist()  # spread over the whole image
    objects = {
        f"m{i}": {"kind": "sphere", "position": p, "radius": 0.012, "color": [1, 1, 1]}
        for i, p in enumerate(MARKERS)
    }
    cam = {"intrinsics": INTR, "position": EYE.tolist(), "look_at": TARGET.tolist()}
    scene = parse_scene({"name": "markers", "objects": objects, "cameras": {"c": cam}})
    site = SimSite(scene, clock=SimClock())
    seg = site.segmentation("c")
    camera = scene.camera("c")
    for i, p in enumerate(MARKERS):
        vs, us = np.nonzero(seg == site.geom_id(f"m{i}"))
        assert us.size > 30, f"marker m{i} not seen"
        centroid = np.array([us.mean(), vs.mean()])
        expected = camera.project(np.array([p])).pixels[0]
        # Issue: <= 0.5 px. A sphere's image centroid sits within (r/d)^2 * |u - c| of the
        # projected centre (< 0.05 px here), so the bound tests the camera model itself.
        assert np.linalg.norm(centroid - expected) <= 0.5, (i, centroid, expected)


def _wall_site(distance_m: float) -> SimSite:
    wall = {"kind": "box", "position": [2.5 + distance_m + 0.05, 0.0, 1.0], "size": [0.1, 3, 2]}
    eye = [2.5, 0.0, 1.0]
    cam = {"intrinsics": INTR, "position": eye, "look_at": [4.0, 0.0, 1.0]}
    scene = parse_scene({"name": "wall", "objects": {"wall": wall}, "cameras": {"rgbd": cam}})
    assert np.allclose(look_at(eye, [4.0, 0, 1.0]).rotation().as_matrix()[:, 2], [1, 0, 0])
    return SimSite(scene, clock=SimClock(), seed=3)


@pytest.mark.parametrize("distance_m", [0.8, 1.5])
def test_depth_noise_on_a_flat_wall_matches_nguyen(distance_m: float) -> None:
    site = _wall_site(distance_m)
    frame = site.rgbd()
    patch = frame.depth_m[140:340, 220:420].astype(np.float64)
    assert np.all(patch > 0)  # flat wall in range: no drop-outs
    sigma = float(np.std(patch - distance_m))
    # Issue: within 20 % of sigma_z(z) (quantisation included in the simulated noise).
    assert sigma == pytest.approx(float(sigma_z_m(distance_m)), rel=0.20)
    assert abs(float(np.mean(patch)) - distance_m) < 0.5 * sigma  # unbiased


def test_depth_drops_out_at_edges_out_of_range_and_more_in_smoke() -> None:
    site = SimSite(load_world("space-ball"), clock=SimClock(), seed=1)
    valid = []
    for beta in (0.0, 0.5, 1.5):
        site.set_smoke(beta)
        valid.append(float(np.mean(site.rgbd().depth_m > 0)))
    assert valid[0] > 0.8
    assert valid[0] > valid[1] > valid[2]  # drop-outs grow with density
    site.set_smoke(0.0)
    true = site.true_depth("rgbd")
    depth = site.rgbd().depth_m
    assert np.all(depth[true > 4.0] == 0)  # beyond the 4 m range: no return
    ball = site.segmentation("rgbd") == site.geom_id("ball")
    edge = ball & ~np.roll(ball, 3, axis=1)  # the ball's silhouette (left edge band)
    assert np.mean(depth[edge] == 0) > 0.3


def test_same_seed_same_frames() -> None:
    a, b = _wall_site(1.0).rgbd(), _wall_site(1.0).rgbd()
    np.testing.assert_array_equal(a.depth_m, b.depth_m)
    np.testing.assert_array_equal(a.rgb, b.rgb)


def test_thick_smoke_hides_the_lever() -> None:
    world = load_world("smoke-lever")
    site = SimSite(world, clock=SimClock())
    true = world.true_scene()
    corners = np.array([f.p_world for n, f in true.features().items() if n.startswith("lever.")])
    uv = true.camera("left").project(corners).pixels
    u0, v0 = np.floor(uv.min(axis=0)).astype(int)
    u1, v1 = np.ceil(uv.max(axis=0)).astype(int)

    seg = site.segmentation("left")[v0:v1, u0:u1]
    lever = np.isin(seg, [site.geom_id("lever.base"), site.geom_id("lever.handle")])
    assert lever.sum() > 200 and (~lever).sum() > 200

    def contrast(beta: float) -> float:
        # Lever against its surroundings in the lever's bounding box (per-channel means, so
        # the uint8 rounding averages out instead of setting a floor).
        rgb = site.render("left", smoke_beta_per_m=beta).rgb[v0:v1, u0:u1].astype(float)
        return float(np.linalg.norm(rgb[lever].mean(axis=0) - rgb[~lever].mean(axis=0)))

    clear = contrast(0.0)
    assert clear > 30.0  # the red lever stands out in clear air
    # Issue: at the mission's thick smoke, contrast below 2 % of clear air.
    assert contrast(THICK_SMOKE_BETA_PER_M) < 0.02 * clear


def test_unsupported_camera_intrinsics_are_named() -> None:
    scene = load_world("smoke-lever").scene
    cam = scene.camera("left")
    from dataclasses import replace

    off = replace(cam, intrinsics=replace(cam.intrinsics, cx=300.0))
    with pytest.raises(SimError, match="principal point"):
        fovy_deg(off)
    assert fovy_deg(cam) == pytest.approx(np.degrees(2 * np.arctan(240 / 525)))


def test_no_gl_context_raises_render_error_naming_the_fix(monkeypatch) -> None:
    from teletwin.sim._mj import mujoco

    site = SimSite(load_world("space-ball"), clock=SimClock())

    def broken(*args, **kwargs):
        raise RuntimeError("eglInitialize failed")

    monkeypatch.setattr(mujoco, "Renderer", broken)
    with pytest.raises(RenderError, match="MUJOCO_GL=egl"):
        site.render("left")
    with pytest.raises(RenderError, match="valid"):
        site.render("nope")
