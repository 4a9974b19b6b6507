"""The measurement model f(p, x): its numerical Jacobian against the analytic one."""

import numpy as np
import pytest

from teletwin.calibrate import MeasurementModel, numerical_jacobian, simulate_clicks
from teletwin.scene import load_world

POSE = ["lever.position.x", "lever.position.y", "lever.position.z", "lever.yaw"]


def _model() -> MeasurementModel:
    w = load_world("smoke-lever")
    corr = simulate_clicks(
        w.true_scene(),
        cameras=["left", "right"],
        features="lever.*",
        sigma_px=0.5,
        rng=np.random.default_rng(0),
    )
    return MeasurementModel(w.scene, corr.points, POSE)


def _analytic_jacobian(m: MeasurementModel, x: np.ndarray) -> np.ndarray:
    """∂r/∂x for position and yaw of the lever, no distortion (the scene has none).

    r = (y − f)/σ, f = π(R_cw p_w + t_cw), p_w = Rz(yaw)… p_local + t:
    ∂p_w/∂t = I, ∂p_w/∂yaw = ẑ × (p_w − t).
    """
    p_c = m.camera_points(x)
    rows = []
    t = x[:3]
    for i, pt in enumerate(m.points):
        cam = m.scene.cameras[pt.camera]
        R_cw = cam.T_camera_world.rotation().as_matrix()
        X, Y, Z = p_c[i]
        fx, fy = cam.intrinsics.fx, cam.intrinsics.fy
        d_pi = np.array([[fx / Z, 0, -fx * X / Z**2], [0, fy / Z, -fy * Y / Z**2]])
        p_w = cam.T_world_camera.apply(p_c[i])
        d_pw = np.column_stack([np.eye(3), np.cross([0.0, 0.0, 1.0], p_w - t)])
        rows.append(-(d_pi @ R_cw @ d_pw) / pt.sigma_px)
    return np.vstack(rows)


def test_numerical_jacobian_matches_analytic() -> None:
    m = _model()
    x = m.x0 + np.array([0.01, -0.02, 0.005, 0.03])
    r0 = m.whitened(x)
    J_num = numerical_jacobian(m.whitened, x, r0, step=np.full(4, 1e-7))
    J_cen = numerical_jacobian(m.whitened, x, r0, step=np.full(4, 1e-6), central=True)
    J_ana = _analytic_jacobian(m, x)
    scale = np.abs(J_ana).max()
    # Forward differences at 1e-7: truncation ~ h·f'' ≈ 1e-7 relative, round-off ~ 1e-7.
    assert np.abs(J_num - J_ana).max() / scale < 1e-5
    assert np.abs(J_cen - J_ana).max() / scale < 1e-7


def test_predict_equals_camera_projection_of_features() -> None:
    m = _model()
    scene = m.scene
    pred = m.predict(m.x0)
    for i, p in enumerate(m.points):
        f = scene.feature(p.feature)
        expected = scene.cameras[p.camera].project(f.p_world[None]).pixels[0]
        np.testing.assert_allclose(pred[i], expected, atol=1e-9)


def test_shape_parameters_are_estimable() -> None:
    # The handle length is a shape parameter: changing it moves the tip, not the root.
    w = load_world("smoke-lever")
    corr = simulate_clicks(
        w.scene,
        cameras=["left"],
        features="lever.handle_*",
        sigma_px=0.5,
        rng=np.random.default_rng(0),
    )
    m = MeasurementModel(w.scene, corr.points, ["lever.length"])
    base = m.predict(m.x0)
    longer = m.predict(m.x0 + 0.05)
    moved = np.linalg.norm(longer - base, axis=1)
    names = [p.feature for p in m.points]
    assert moved[names.index("lever.handle_root")] == pytest.approx(0.0, abs=1e-9)
    assert moved[names.index("lever.handle_tip")] > 10.0  # 5 cm at ~1 m ≈ 25 px


def test_model_jacobian_matches_central_differences_with_distortion() -> None:
    # All six pose parameters and a shape parameter (lever.length: differenced), through
    # a lens with every OpenCV distortion term, at a point away from the nominal values.
    from dataclasses import replace

    w = load_world("smoke-lever")
    dist = np.array([-0.21, 0.08, 0.002, -0.001, -0.01])
    cams = {
        n: replace(c, intrinsics=replace(c.intrinsics, distortion=dist))
        for n, c in w.scene.cameras.items()
    }
    scene = replace(w.scene, cameras=cams, _cache={})
    corr = simulate_clicks(
        scene, cameras=["left", "right"], features="lever.*", sigma_px=0.5,
        rng=np.random.default_rng(0),
    )  # fmt: skip
    names = [*POSE[:3], "lever.roll", "lever.pitch", "lever.yaw", "lever.length"]
    m = MeasurementModel(scene, corr.points, names)
    x = m.x0 + np.array([0.01, -0.02, 0.005, 0.02, -0.03, 0.03, 0.01])
    r, J = m.whitened_and_jacobian(x)
    np.testing.assert_allclose(r, m.whitened(x), rtol=0, atol=1e-9)
    J_cen = numerical_jacobian(m.whitened, x, r, step=np.full(len(names), 1e-6), central=True)
    scale = np.abs(J_cen).max()
    # Pose columns are analytic: central differences at 1e-6 agree to ~1e-9 relative.
    assert np.abs(J[:, :6] - J_cen[:, :6]).max() / scale < 1e-7
    # The shape column is a forward difference at 1e-7: truncation ~1e-7 relative.
    assert np.abs(J[:, 6] - J_cen[:, 6]).max() / scale < 1e-5
    assert np.abs(J[:, 6]).max() > 1.0  # the tip moves with the length: not a zero column


def test_jacobian_of_an_unobserved_object_is_exactly_zero() -> None:
    m = _model()
    m2 = MeasurementModel(m.scene, m.points, [*POSE, "fan.position.x"])
    J = m2.jacobian(m2.x0)
    assert np.all(J[:, 4] == 0.0)
    np.testing.assert_allclose(J[:, :4], m.jacobian(m.x0), rtol=0, atol=1e-12)
