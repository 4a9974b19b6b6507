"""The calibration solve: exact recovery, covariance, mis-clicks, observability, bad input."""

import numpy as np
import pytest

from teletwin.calibrate import Correspondence, calibrate, simulate_clicks
from teletwin.errors import CalibrationError
from teletwin.scene import load_world

POSE = ("lever.position.x", "lever.position.y", "lever.position.z", "lever.yaw")


def _clicks(sigma: float, seed: int = 0, cameras: tuple[str, ...] = ("left", "right")):
    w = load_world("smoke-lever")
    corr = simulate_clicks(
        w.true_scene(),
        cameras=list(cameras),
        features="lever.*",
        sigma_px=max(sigma, 0.5),
        click_sigma_px=sigma,
        rng=np.random.default_rng(seed),
    )
    return w, corr


def test_recovers_a_known_error_exactly_without_noise() -> None:
    w, corr = _clicks(0.0)
    r = calibrate(w.scene, corr.points, POSE, rng=np.random.default_rng(0))
    for name in POSE:
        # Noise-free clicks: the estimate is the truth to solver precision (µm / µrad).
        assert r.estimate[name] == pytest.approx(w.true_value(name), abs=1e-6), name
    assert r.rms_px_after < 1e-4
    assert r.rms_px_before > 3.0  # the paper's error shows as several pixels
    assert r.converged and r.outliers == ()


def test_noisy_estimate_and_sigma_are_consistent() -> None:
    errs, sigmas = [], []
    for seed in range(12):
        w, corr = _clicks(0.5, seed)
        r = calibrate(w.scene, corr.points, POSE, rng=np.random.default_rng(seed))
        errs.append([r.estimate[n] - w.true_value(n) for n in POSE])
        sigmas.append([r.sigma[n] for n in POSE])
    errs_a, sig = np.array(errs), np.median(np.array(sigmas), axis=0)
    # Normalised errors should look like N(0, 1): with 12 seeds × 4 parameters the RMS of
    # e/σ lies in [0.5, 1.6] with high probability; a wrong covariance is off by far more.
    z = errs_a / sig
    assert 0.5 < np.sqrt(np.mean(z**2)) < 1.6
    # Stereo: position error within a few mm.
    assert np.abs(errs_a[:, :3]).max() < 0.006


def test_gross_misclick_is_flagged_and_left_out() -> None:
    w, corr = _clicks(0.5, seed=3)
    pts = list(corr.points)
    bad = 5
    u, v = pts[bad].pixel
    pts[bad] = Correspondence(pts[bad].camera, pts[bad].feature, (u + 30.0, v), 0.5)
    clean = calibrate(w.scene, corr.points, POSE, rng=np.random.default_rng(1))
    dirty = calibrate(w.scene, pts, POSE, rng=np.random.default_rng(1))
    assert dirty.outliers == (bad,)
    assert dirty.points[bad].outlier and dirty.points[bad].normalised > 20
    for n in POSE:
        clean_err = abs(clean.estimate[n] - w.true_value(n))
        dirty_err = abs(dirty.estimate[n] - w.true_value(n))
        assert dirty_err <= 2 * clean_err + 3 * clean.sigma[n], n


def test_mono_box_depth_and_size_are_unobservable_together(make_scene) -> None:
    # One camera looking at a box: moving it away while scaling it up looks the same.
    scene = make_scene(
        {
            "crate": {
                "kind": "box",
                "position": [1.0, 0.1, 0.4],
                "rpy": [0, 0, 0.5],
                "size": [0.2, 0.3, 0.25],
            }
        },
        camera_at=[0.0, 0.0, 0.9],
        look_at=[1.0, 0.1, 0.4],
    )
    est = [
        "crate.position.x",
        "crate.position.y",
        "crate.position.z",
        "crate.size.x",
        "crate.size.y",
        "crate.size.z",
    ]
    corr = simulate_clicks(
        scene,
        cameras=["c"],
        features="crate.*",
        sigma_px=0.5,
        click_sigma_px=0.0,
        rng=np.random.default_rng(0),
    )
    r = calibrate(scene, corr.points, est, rng=np.random.default_rng(0), starts=2)
    assert len(r.unobservable) == 1
    u = r.unobservable[0]
    # The combination is "move along the ray from the camera and grow": mostly depth (x,
    # z: the camera is above) and the three sizes; y (nearly across the ray) barely takes part.
    assert (
        {"crate.position.x", "crate.position.z", "crate.size.x", "crate.size.y", "crate.size.z"}
        <= set(u.weights)
        <= set(est)
    )
    assert "cannot be told apart" in u.text
    # No fake small sigma: every parameter in the combination is reported unobservable.
    assert all(np.isinf(r.sigma[n]) for n in u.weights)
    # Fixing the size makes the depth observable again.
    r2 = calibrate(scene, corr.points, est[:3], rng=np.random.default_rng(0), starts=2)
    assert r2.unobservable == () and all(np.isfinite(list(r2.sigma.values())))


def test_too_few_points_says_how_many_more() -> None:
    w, corr = _clicks(0.5)
    with pytest.raises(
        CalibrationError,
        match=r"1 points give 2 residuals for 4 parameters; "
        r"click at least 1 more",
    ):
        calibrate(w.scene, corr.points[:1], POSE, rng=np.random.default_rng(0))


def test_unknown_feature_lists_nearest_names() -> None:
    w, _ = _clicks(0.5)
    pts = [Correspondence("left", "lever.handle_top", (300.0, 200.0), 0.5)] * 3
    with pytest.raises(
        CalibrationError,
        match=r"unknown feature 'lever.handle_top'; nearest "
        r"valid names: \['lever.handle_tip'",
    ):
        calibrate(w.scene, pts, POSE, rng=np.random.default_rng(0))


def test_off_image_and_unknown_camera_and_parameter() -> None:
    w, corr = _clicks(0.5)
    pts = list(corr.points)
    pts[2] = Correspondence(pts[2].camera, pts[2].feature, (700.0, 10.0), 0.5)
    with pytest.raises(CalibrationError, match=r"points\[2\] .* outside the 640x480 image"):
        calibrate(w.scene, pts, POSE, rng=np.random.default_rng(0))
    pts[2] = Correspondence("middle", pts[2].feature, (100.0, 10.0), 0.5)
    with pytest.raises(
        CalibrationError, match=r"unknown camera 'middle'; valid: \['left', 'right'\]"
    ):
        calibrate(w.scene, pts, POSE, rng=np.random.default_rng(0))
    with pytest.raises(CalibrationError, match=r"nearest valid names: \['lever.yaw'"):
        calibrate(w.scene, corr.points, ["lever.yawn"], rng=np.random.default_rng(0))


def test_feature_behind_camera_is_named(make_scene) -> None:
    scene = make_scene(
        {"crate": {"kind": "box", "position": [1.0, 0.0, 0.5], "size": [0.2, 0.2, 0.2]}},
        camera_at=[2.0, 0.0, 0.5],
        look_at=[3.0, 0.0, 0.5],
    )
    pts = [Correspondence("c", "crate.corner_pxpypz", (300.0, 200.0), 0.5)] * 4
    with pytest.raises(
        CalibrationError, match=r"behind their camera.*points\[0\] \(c crate.corner_pxpypz\)"
    ):
        calibrate(scene, pts, ["crate.position.x"], rng=np.random.default_rng(0))
