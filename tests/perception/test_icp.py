"""perception.icp: a known box re-posed from Kinect points, with known answers.

Frames: a 10 × 8 × 8 cm box on a table at 0.9 m, z-buffered (teletwin.render.render_depth)
and passed through the Kinect v1 noise model; the box's own pixels are back-projected (the
segmentation is the render's), subsampled to 2,000 points. The start pose is the truth
moved by 1.5–2 cm and 5°, as a twin whose object was pushed would be.
"""

from __future__ import annotations

import numpy as np
import pytest

from teletwin.camera import Camera, Intrinsics, add_kinect_noise, look_at
from teletwin.errors import FitError, PerceptionError
from teletwin.geometry import SE3, SO3
from teletwin.perception.icp import IcpOptions, icp_point_to_plane, sample_surface
from teletwin.render import Mesh, render_depth

K = Intrinsics(580.0, 580.0, 319.5, 239.5, 640, 480)
CAMERA = Camera("kinect", K, look_at([0.55, -0.45, 0.55], [0.0, 0.0, 0.03]))


def _box(size: tuple[float, float, float]) -> tuple[np.ndarray, np.ndarray]:
    h = 0.5 * np.asarray(size)
    v = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    f = [(a, b, c) for a, b, c, d in quads] + [(a, c, d) for a, b, c, d in quads]
    return v, np.asarray(f, dtype=np.int32)


BOX_V, BOX_F = _box((0.10, 0.08, 0.08))
TABLE_V, TABLE_F = _box((1.2, 1.2, 0.02))
TABLE = Mesh("table", "table", TABLE_V - np.array([0.0, 0.0, 0.01]), TABLE_F, (1, 1, 1, 1))
MODEL_P, MODEL_N = sample_surface(BOX_V, BOX_F, 8000, np.random.default_rng(0))


def _points(T_true: SE3, rng: np.random.Generator, *, noise: bool = True) -> np.ndarray:
    crate = Mesh("crate", "crate", T_true.apply(BOX_V), BOX_F, (1, 1, 1, 1))
    r = render_depth([TABLE, crate], CAMERA)
    d = add_kinect_noise(r.depth_m, rng) if noise else r.depth_m
    vv, uu = np.nonzero((r.mesh_index == 1) & (d > 0))
    pick = rng.choice(len(vv), size=min(2000, len(vv)), replace=False)
    uv = np.stack([uu[pick], vv[pick]], axis=1).astype(np.float64)
    return CAMERA.back_project(uv, d[vv[pick], uu[pick]])


def _truth(rng: np.random.Generator) -> SE3:
    return SE3.from_rotation_and_translation(
        SO3.from_z_radians(rng.uniform(-1.0, 1.0)),
        [rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05), 0.04],
    )


def _start(T_true: SE3, rng: np.random.Generator) -> SE3:
    d = rng.normal(size=3)
    d = 0.02 * d / np.linalg.norm(d)
    return SE3.from_rotation_and_translation(SO3.from_z_radians(np.radians(5.0)), d) @ T_true


def _errors(T: SE3, T_true: SE3) -> tuple[float, float]:
    dt = float(np.linalg.norm(T.translation() - T_true.translation()))
    dr = float(np.linalg.norm((T.rotation() @ T_true.rotation().inverse()).log()))
    return dt, np.degrees(dr)


def test_noisy_box_is_reposed_within_two_mm_and_one_degree() -> None:
    worst_t = worst_r = 0.0
    for seed in range(6):
        rng = np.random.default_rng(seed)
        T_true = _truth(rng)
        res = icp_point_to_plane(MODEL_P, MODEL_N, _points(T_true, rng), _start(T_true, rng))
        dt, dr = _errors(res.T_world_object, T_true)
        worst_t, worst_r = max(worst_t, dt), max(worst_r, dr)
        assert res.converged
        # The residual's robust scale is the sensor's σ_z at 0.9 m (≈ 1.8 mm with quantisation).
        assert 0.8e-3 < res.scale_m < 2.5e-3
    # The goal is 2 mm / 1°; measured worst over these seeds: 1.1 mm, 0.1°.
    assert worst_t < 2e-3 and worst_r < 1.0


def test_thirty_percent_outliers_do_not_move_the_answer() -> None:
    rng = np.random.default_rng(11)
    T_true = _truth(rng)
    pts = _points(T_true, rng)
    # Clutter around the box: uniform in a 24 cm cube about its centre, kept > 1 cm off it.
    junk = T_true.translation() + rng.uniform(-0.12, 0.12, size=(3 * len(pts), 3))
    local = T_true.inverse().apply(junk)
    outside = np.any(np.abs(local) > np.array([0.05, 0.04, 0.04]) + 0.01, axis=1)
    junk = junk[outside][: int(len(pts) * 0.3 / 0.7)]
    res = icp_point_to_plane(MODEL_P, MODEL_N, np.vstack([pts, junk]), _start(T_true, rng))
    dt, dr = _errors(res.T_world_object, T_true)
    assert dt < 2e-3 and dr < 1.0


def test_exact_points_of_three_faces_give_the_pose() -> None:
    # Yaw 0 from this camera shows three faces (+x, −y, top: ~650 points each), so every
    # direction is held by a face. Only the model's sampling (8,000 points, ~2.5 mm apart:
    # points near an edge pair with the other face) and float rounding remain.
    rng = np.random.default_rng(4)
    T_true = SE3.from_translation([0.01, -0.02, 0.04])
    res = icp_point_to_plane(
        MODEL_P, MODEL_N, _points(T_true, rng, noise=False), _start(T_true, rng)
    )
    dt, dr = _errors(res.T_world_object, T_true)
    assert dt < 0.3e-3 and dr < 0.05
    assert res.converged and np.all(np.isfinite(res.covariance))


def test_a_lone_plane_leaves_its_slide_unconstrained() -> None:
    # Points of one face only (a 20 cm square at z = 0): x, y and the spin about z are free.
    sq_v = np.array([[-0.1, -0.1, 0.0], [0.1, -0.1, 0.0], [0.1, 0.1, 0.0], [-0.1, 0.1, 0.0]])
    sq_f = np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int32)
    rng = np.random.default_rng(2)
    mp, mn = sample_surface(sq_v, sq_f, 4000, rng)
    pts = np.column_stack([rng.uniform(-0.08, 0.08, (500, 2)), rng.normal(0, 1e-3, 500)])
    try:
        res = icp_point_to_plane(mp, mn, pts, SE3.from_translation([0.0, 0.0, 0.004]))
    except FitError:
        return  # singular normal equations: also a truthful answer
    # Constrained: z to ~1 mm / √500; unconstrained: x, y with σ orders of magnitude larger.
    assert res.sigma_translation_m[2] < 1e-4
    assert min(res.sigma_translation_m[:2]) > 100 * res.sigma_translation_m[2]


def test_sample_surface_is_uniform_by_area_with_outward_normals() -> None:
    p, n = sample_surface(BOX_V, BOX_F, 40_000, np.random.default_rng(1))
    assert np.all(np.einsum("ij,ij->i", p, n) > 0)  # the box is centred at the origin
    # Faces ±x are 8 × 8 cm, ±y 10 × 8, ±z 10 × 8: shares 64/(2·64 + 4·80) each for ±x.
    share_x = np.mean(np.abs(n[:, 0]) > 0.5)
    assert share_x == pytest.approx(128 / 448, abs=0.01)


def test_bad_inputs_are_refused() -> None:
    with pytest.raises(PerceptionError, match=r"\(M, 3\)"):
        icp_point_to_plane(MODEL_P, MODEL_N[:10], MODEL_P, SE3.identity())
    with pytest.raises(PerceptionError, match="finite"):
        icp_point_to_plane(MODEL_P, MODEL_N, np.full((5, 3), np.nan), SE3.identity())
    far = MODEL_P[:100] + np.array([1.0, 0.0, 0.0])
    with pytest.raises(FitError, match="within"):
        icp_point_to_plane(MODEL_P, MODEL_N, far, SE3.identity())
    with pytest.raises(PerceptionError, match="min_correspondence_m"):
        IcpOptions(min_correspondence_m=0.1, max_correspondence_m=0.01)
    with pytest.raises(PerceptionError, match="no area"):
        sample_surface(np.zeros((3, 3)), np.array([[0, 1, 2]]), 10, np.random.default_rng(0))
