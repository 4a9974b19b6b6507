"""The next best point: predicted σ reduction, and it is the point that helps most."""

import numpy as np
import pytest

from teletwin.calibrate import Correspondence, calibrate, next_best_point, simulate_clicks
from teletwin.scene import load_world

POSE = ("lever.position.x", "lever.position.y", "lever.position.z", "lever.yaw")


def _mono_clicks():
    w = load_world("smoke-lever")
    corr = simulate_clicks(
        w.true_scene(),
        cameras=["left"],
        features="lever.base_corner*",
        sigma_px=0.5,
        rng=np.random.default_rng(0),
    )
    return w, corr


def test_one_camera_asks_for_a_point_in_the_other() -> None:
    w, corr = _mono_clicks()
    r = calibrate(w.scene, corr.points, POSE, rng=np.random.default_rng(0))
    best = next_best_point(w.scene, corr.points, r)
    assert best is not None
    # Mono: depth along the line of sight is weak; a point of the right camera's view of
    # the lever adds the baseline. The largest σ relative to the prior is the target.
    assert best.camera == "right" and best.feature.startswith("lever.")
    assert best.sigma_after < best.sigma_before and best.gain_nats > 0
    rel = {n: r.sigma[n] / w.scene.parameters[n].sigma for n in POSE}
    assert best.target == max(rel, key=rel.__getitem__)
    assert best.target in best.text() and best.feature in best.text()


def test_predicted_reduction_matches_a_real_recalibration() -> None:
    w, corr = _mono_clicks()
    r = calibrate(w.scene, corr.points, POSE, rng=np.random.default_rng(0))
    best = next_best_point(w.scene, corr.points, r)
    assert best is not None
    truth = w.true_scene()
    cam = truth.camera(best.camera)
    uv = cam.project(truth.feature(best.feature).p_world[None]).pixels[0]
    more = [*corr.points, Correspondence(best.camera, best.feature, (uv[0], uv[1]), 0.5)]
    r2 = calibrate(w.scene, more, POSE, rng=np.random.default_rng(0))

    # The real solve's σ scales with its own residual scale s; on the current s and with
    # the design prior (σ 0.1 rad, 15× the posterior: < 1 % here) it is the prediction.
    def geometric(res, name):
        return res.sigma[name] / res.residual_scale

    t = best.target
    assert geometric(r2, t) * r.residual_scale == pytest.approx(best.sigma_after, rel=0.05)
    assert geometric(r2, t) < 0.9 * geometric(r, t)  # the point really helps
    # No other single candidate of the left camera does better.
    others = []
    for f in ("lever.base_corner_mxmypz", "lever.base_corner_pxmypz"):
        p = truth.camera("left").project(truth.feature(f).p_world[None]).pixels[0]
        r3 = calibrate(
            w.scene, [*corr.points, Correspondence("left", f, (p[0], p[1]), 0.5)], POSE,
            rng=np.random.default_rng(0),
        )  # fmt: skip
        others.append(geometric(r3, t))
    # Within the 1 % the design prior can shift the choice (one left corner is as good).
    assert geometric(r2, t) < 1.01 * min(others)


def test_points_must_be_the_results() -> None:
    w, corr = _mono_clicks()
    r = calibrate(w.scene, corr.points, POSE, rng=np.random.default_rng(0))
    from teletwin.errors import CalibrationError

    with pytest.raises(CalibrationError, match="pass its points"):
        next_best_point(w.scene, corr.points[:-1], r)


def test_a_result_without_points_takes_its_information_from_its_covariance() -> None:
    # An image-only fit (model edges) has no points to differentiate: its covariance is the
    # images' information. The same clicks' result, its points dropped, must name the same
    # point with the same σ (the covariance is (JᵀWJ/s²)⁻¹ of those very points).
    import dataclasses

    w, corr = _mono_clicks()
    r = calibrate(w.scene, corr.points, POSE, rng=np.random.default_rng(0))
    with_points = next_best_point(w.scene, corr.points, r, sigma_px=0.5)
    alone = next_best_point(
        w.scene, (), dataclasses.replace(r, points=(), outliers=()), sigma_px=0.5
    )
    assert with_points is not None and alone is not None
    assert (alone.camera, alone.feature, alone.target) == (
        with_points.camera,
        with_points.feature,
        with_points.target,
    )
    assert alone.sigma_before == pytest.approx(with_points.sigma_before, rel=1e-3)
    assert alone.sigma_after == pytest.approx(with_points.sigma_after, rel=1e-3)
