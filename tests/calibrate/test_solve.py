"""The calibration solve: exact recovery, covariance, mis-clicks, observability, bad input."""

import json

import numpy as np
import pytest

from teletwin.calibrate import (
    MAX_RESIDUAL_SCALE,
    MAX_STARTS,
    PRIOR_LIMIT_SIGMA,
    CalibrationResult,
    Correspondence,
    calibrate,
    simulate_clicks,
)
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


def test_clicks_all_at_one_pixel_are_refused() -> None:
    # All 17 clicks at one pixel "converged" with the lever 54 km away.
    w, corr = _clicks(0.5)
    pts = [Correspondence(p.camera, p.feature, (300.0, 200.0), 0.5) for p in corr.points]
    with pytest.raises(
        CalibrationError,
        match=r"points of camera 'left': 8 clicks on 8 different features all lie within 1 px "
        r"of \[300.0, 200.0\]",
    ):
        calibrate(w.scene, pts, POSE, rng=np.random.default_rng(0))


def test_clicks_in_a_small_blob_are_not_trusted() -> None:
    # Spread by 3 px, the clicks pass the one-pixel check; the fit runs off to kilometres
    # and every parameter is then thousands of prior sigma from its nominal value.
    w, corr = _clicks(0.5)
    rng = np.random.default_rng(1)
    pts = [
        Correspondence(p.camera, p.feature, tuple(rng.normal([300.0, 200.0], 3.0)), 0.5)
        for p in corr.points
    ]
    r = calibrate(w.scene, pts, POSE, rng=np.random.default_rng(0))
    assert not r.trusted
    by_name = {p.name: p for p in r.parameters}
    assert by_name["lever.position.x"].status == "outside_prior"
    assert abs(by_name["lever.position.x"].prior_z) > PRIOR_LIMIT_SIGMA
    assert any(
        "lever.position.x: the estimate is" in p and "prior sigma (50 mm)" in p for p in r.problems
    )
    assert r.to_json()["trusted"] is False
    assert r.to_json()["parameters"]["lever.position.x"]["status"] == "outside_prior"


def test_a_good_calibration_is_trusted() -> None:
    w, corr = _clicks(0.5)
    r = calibrate(w.scene, corr.points, POSE, rng=np.random.default_rng(0))
    assert r.trusted and r.problems == ()
    assert all(p.status == "ok" and p.why == "" for p in r.parameters)
    # The paper's 4.5 cm error is 0.9 prior sigma (50 mm) along x: well within 5 sigma.
    assert {p.name: round(p.prior_z, 1) for p in r.parameters}["lever.position.x"] == 0.8


def test_an_unobserved_parameter_stays_at_its_nominal_value() -> None:
    # No fan point is clicked: fan.position.x changes nothing, and used to be left wherever
    # the best random start put it (+18 mm with seed 0).
    w, corr = _clicks(0.5)
    est = (*POSE, "fan.position.x")
    for seed in range(3):
        r = calibrate(w.scene, corr.points, est, rng=np.random.default_rng(seed), starts=8)
        fan = {p.name: p for p in r.parameters}["fan.position.x"]
        assert fan.estimate == w.scene.value("fan.position.x")  # exactly, not to 1e-6
        assert np.isinf(fan.sigma) and fan.status == "undetermined"
        assert "fan.position.x: the clicked points cannot determine it" in " ".join(r.problems)
        # The observable parameters are estimated as without the fan.
        alone = calibrate(w.scene, corr.points, POSE, rng=np.random.default_rng(seed))
        for n in POSE:
            assert r.estimate[n] == pytest.approx(alone.estimate[n], abs=1e-6), n


def test_an_unobservable_combination_is_moved_back_to_the_prior(make_scene) -> None:
    # Mono camera and a box: depth and size trade off. Of the equally good estimates the
    # one nearest the design values (in prior sigma) is reported, whatever the start.
    scene = make_scene(
        {"crate": {"kind": "box", "position": [1.0, 0.1, 0.4], "size": [0.2, 0.3, 0.25]}},
        camera_at=[0.0, 0.0, 0.9],
        look_at=[1.0, 0.1, 0.4],
    )
    truth = scene.with_offsets({"crate.position.x": 0.01, "crate.size.y": 0.003})
    corr = simulate_clicks(
        truth,
        cameras=["c"],
        features="crate.*",
        sigma_px=0.5,
        click_sigma_px=0.0,
        rng=np.random.default_rng(0),
    )
    est = [
        "crate.position.x",
        "crate.position.y",
        "crate.position.z",
        "crate.size.x",
        "crate.size.y",
        "crate.size.z",
    ]
    rng = np.random.default_rng(0)
    a = calibrate(scene, corr.points, est, rng=rng, starts=1)
    assert len(a.unobservable) == 1 and a.rms_px_after < 1e-3
    # Start 3 prior sigma along the unobservable direction: it fits just as well, and
    # used to be reported as the estimate.
    sigma = np.array([scene.parameters[n].sigma for n in est])
    v = np.array([a.unobservable[0].weights.get(n, 0.0) for n in est])
    x0 = np.array([scene.value(n) for n in est])
    b = calibrate(scene, corr.points, est, rng=rng, starts=1, x_init=x0 + 3.0 * sigma * v)
    assert b.rms_px_after < 1e-3
    for n in est:
        assert b.estimate[n] == pytest.approx(a.estimate[n], abs=1e-5), n
    # The reported estimate has no component along the unobservable direction.
    delta = (np.array([a.estimate[n] for n in est]) - x0) / sigma
    assert abs(delta @ v) < 0.01 * np.linalg.norm(delta) + 1e-6


def test_starts_are_bounded() -> None:
    w, corr = _clicks(0.5)
    for starts in (0, MAX_STARTS + 1, 1_000_000):
        with pytest.raises(CalibrationError, match=rf"starts must be from 1 to 100, got {starts}"):
            calibrate(w.scene, corr.points, POSE, rng=np.random.default_rng(0), starts=starts)


def test_clicks_far_from_any_fit_are_reported() -> None:
    # sigma_px claims 0.05 px for clicks scattered by 2 px: the fit is 40× off.
    w, corr = _clicks(2.0, seed=4)
    pts = [Correspondence(p.camera, p.feature, p.pixel, 0.05) for p in corr.points]
    r = calibrate(w.scene, pts, POSE, rng=np.random.default_rng(0), robust=False)
    assert r.residual_scale > MAX_RESIDUAL_SCALE and not r.trusted
    assert any("their stated sigma_px from the fitted model" in p for p in r.problems)


def _equal_results(a, b) -> None:
    assert a.parameters == b.parameters
    assert a.points == b.points and a.starts == b.starts
    assert (a.outliers, a.unobservable, a.converged, a.solver) == (
        b.outliers,
        b.unobservable,
        b.converged,
        b.solver,
    )
    assert (a.rms_px_before, a.rms_px_after, a.residual_scale, a.evaluations) == (
        b.rms_px_before,
        b.rms_px_after,
        b.residual_scale,
        b.evaluations,
    )
    np.testing.assert_array_equal(a.covariance, b.covariance)
    assert (a.trusted, a.problems) == (b.trusted, b.problems)


@pytest.mark.parametrize("case", ["trusted, a mis-click", "not trusted"])
def test_a_result_reads_back_from_its_json_exactly(case: str) -> None:
    w, corr = _clicks(0.5, seed=3)
    pts = list(corr.points)
    u, v = pts[5].pixel
    pts[5] = Correspondence(pts[5].camera, pts[5].feature, (u + 30.0, v), 0.5)
    if case == "not trusted":  # the clicks in a blob: outside the prior, with its reasons
        rng = np.random.default_rng(1)
        pts = [
            Correspondence(p.camera, p.feature, tuple(rng.normal([300.0, 200.0], 3.0)), 0.5)
            for p in corr.points
        ]
    r = calibrate(w.scene, pts, POSE, rng=np.random.default_rng(1))
    assert r.trusted == (case != "not trusted")
    back = CalibrationResult.from_json(json.loads(json.dumps(r.to_json())))
    _equal_results(back, r)
    assert back.covariance.shape == (4, 4) and np.isfinite(back.covariance).all()


def test_reading_a_result_that_is_not_one_says_so() -> None:
    w, corr = _clicks(0.5)
    data = calibrate(w.scene, corr.points, POSE, rng=np.random.default_rng(0)).to_json()
    with pytest.raises(CalibrationError, match="KeyError: 'rms_px_after'"):
        CalibrationResult.from_json({k: v for k, v in data.items() if k != "rms_px_after"})
    data["parameters"]["lever.yaw"]["status"] = "fine"
    with pytest.raises(CalibrationError, match="not 'fine'"):
        CalibrationResult.from_json(data)


def test_the_compiled_pose_path_gives_the_python_paths_result(monkeypatch) -> None:
    # A pose-only calibrate runs its starts and polish compiled; with the compiled path
    # switched off (pose_problem → None) the Python loop must give the same result.
    from teletwin.calibrate.model import MeasurementModel

    w, corr = _clicks(1.0, seed=4)
    points = list(corr.points)
    p = points[2]
    points[2] = Correspondence(p.camera, p.feature, (p.pixel[0] + 35.0, p.pixel[1]), p.sigma_px)
    fast = calibrate(w.scene, points, POSE, starts=6, rng=np.random.default_rng(1))
    monkeypatch.setattr(MeasurementModel, "pose_problem", lambda self: None)
    slow = calibrate(w.scene, points, POSE, starts=6, rng=np.random.default_rng(1))
    assert fast.outliers == slow.outliers == (2,)
    for name in POSE:
        assert fast.estimate[name] == pytest.approx(slow.estimate[name], abs=1e-9), name
        assert fast.sigma[name] == pytest.approx(slow.sigma[name], rel=1e-6), name
    assert [s.iterations for s in fast.starts] == [s.iterations for s in slow.starts]
    assert fast.converged and slow.converged
