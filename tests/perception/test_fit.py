import re
import warnings

import numpy as np
import pytest

from teletwin.errors import FitError
from teletwin.perception.cloud import Cloud
from teletwin.perception.fit import fit_cylinder, fit_plane, fit_sphere


def _ball(rng, n=400, c=(0.05, -0.02, 0.8), r=0.035, noise=0.0005):
    v = rng.standard_normal((n, 3))
    v[:, 2] = -np.abs(v[:, 2])  # the half facing the sensor at the origin
    p = np.asarray(c) + r * v / np.linalg.norm(v, axis=1, keepdims=True)
    return p + noise * rng.standard_normal(p.shape)


def test_fits_a_noisy_ball_with_outliers() -> None:
    rng = np.random.default_rng(0)
    pts = np.vstack([_ball(rng), np.array([0.05, -0.02, 0.8]) + rng.uniform(-0.1, 0.1, (400, 3))])
    fit = fit_sphere(pts, threshold_m=0.002, rng=rng, noise="none")
    assert np.linalg.norm(fit.center_m - [0.05, -0.02, 0.8]) < 3e-4
    assert fit.radius_m == pytest.approx(0.035, abs=3e-4)
    assert fit.inliers[:400].mean() > 0.98 and fit.inliers[400:].mean() < 0.1
    assert fit.rms_m == pytest.approx(0.0005, rel=0.3)  # the noise put in, within 30 %
    assert np.all(fit.center_sigma_m > 0) and 0 < fit.radius_sigma_m < 1e-3
    d = fit.to_dict()
    assert d["model"] == "sphere" and d["inliers"] == fit.n_inliers and len(d["center"]) == 3


@pytest.mark.parametrize(
    ("points", "message"),
    [
        (np.zeros((0, 3)), "0 points"),
        (np.ones((3, 3)) * [1, 2, 3], "3 points, need ≥ 4"),
        (np.array([[0, 0, 1.0]] * 5 + [[np.nan, 0, 1]]), "1 of 6 points have NaN or inf"),
        (np.array([[0, 0, 1.0]] * 5 + [[np.inf, 0, 1]]), "NaN or inf"),
        (np.ones((4, 2)), "must be \\(N, 3\\)"),
    ],
)
def test_bad_input_gives_a_clear_failure(points, message) -> None:
    with pytest.raises(FitError, match=message):
        fit_sphere(points, threshold_m=0.002, rng=np.random.default_rng(0))


def test_points_on_a_plane_are_not_a_sphere() -> None:
    rng = np.random.default_rng(1)
    xy = rng.uniform(-0.1, 0.1, (500, 2))
    pts = np.column_stack([xy, 0.8 + 0.0005 * rng.standard_normal(500)])
    with pytest.raises(FitError, match="no sphere found"):
        fit_sphere(pts, threshold_m=0.002, rng=rng)
    exact = np.column_stack([xy, np.full(500, 0.8)])
    with pytest.raises(FitError, match="degenerate"):
        fit_sphere(exact, threshold_m=0.002, rng=rng)


def test_radius_limits_exclude_the_ball() -> None:
    rng = np.random.default_rng(2)
    with pytest.raises(FitError, match="no sphere found"):
        fit_sphere(_ball(rng), threshold_m=0.002, rng=rng, radius_min_m=0.05, radius_max_m=0.1)
    with pytest.raises(FitError, match="radius limits"):
        fit_sphere(_ball(rng), threshold_m=0.002, rng=rng, radius_min_m=0.1, radius_max_m=0.05)


def test_duplicate_points_are_a_degenerate_failure() -> None:
    c = Cloud.from_points(np.tile([0.0, 0.0, 1.0], (10, 1)))
    with pytest.raises(FitError, match="the 10 points span 0 m, less than twice the threshold"):
        fit_sphere(c, threshold_m=0.002, rng=np.random.default_rng(0))
    two = Cloud.from_points(np.repeat([[0.0, 0.0, 1.0], [0.0, 0.1, 1.0]], 5, axis=0))
    with pytest.raises(FitError, match="degenerate"):  # every sample repeats a point
        fit_sphere(two, threshold_m=0.002, rng=np.random.default_rng(0))


def _uniform_noise(n=3000, seed=0):
    """Points with no surface: uniform in a 1 m cube 1.5 m ahead of the sensor."""
    return np.random.default_rng(seed).uniform(-0.5, 0.5, (n, 3)) + np.array([0.0, 0.0, 1.5])


@pytest.mark.parametrize("fit", [fit_sphere, fit_plane, fit_cylinder])
@pytest.mark.parametrize("n", [300, 3000])
def test_uniform_noise_is_no_shape(fit, n: int) -> None:
    # Before: a plane of 39 of 3,000 chance inliers was returned as found. The best of the
    # RANSAC hypotheses collects 55–67 of 3,000 (14–16 of 300) by chance against 21–50 (1–8)
    # in the band beside the threshold: below 1.5 × the chance count for the best of M models.
    pts = _uniform_noise(n)
    name = fit.__name__.removeprefix("fit_")
    with pytest.raises(FitError, match=rf"no {name} found") as exc:
        fit(pts, threshold_m=0.005, rng=np.random.default_rng(1))
    if n == 3000:  # (on 300 the sphere's refinement gives up first: too few points agree)
        assert re.search(rf"the best {name} has .* random {name}s gets that many .*"
                         r"--min-support 1\.5 × chance", str(exc.value))  # fmt: skip
        lowered = fit(pts, threshold_m=0.005, rng=np.random.default_rng(1), min_support=0.0)
        assert 0 < lowered.n_inliers < 0.05 * n  # what the old code reported as a shape


def test_a_real_ball_among_uniform_noise_keeps_its_support() -> None:
    rng = np.random.default_rng(4)
    pts = np.vstack([_ball(rng, n=300, c=(0.0, 0.0, 1.5)), _uniform_noise(2700, seed=5)])
    fit = fit_sphere(pts, threshold_m=0.002, rng=rng, noise="none")
    assert fit.radius_m == pytest.approx(0.035, abs=5e-4) and fit.inliers[:300].mean() > 0.95


def test_as_many_points_as_parameters_is_undetermined_not_exact() -> None:
    # Before: 4 points gave rms 8.6e-17 and σ ≈ 1e-15, an "exact" sphere; 4 points fix the
    # sphere whatever the noise, so their residual says nothing of σ.
    rng = np.random.default_rng(6)
    fit = fit_sphere(_ball(rng, n=4, noise=0.0), threshold_m=0.001, rng=rng, noise="none")
    assert not fit.determined and np.all(np.isinf(fit.center_sigma_m))
    assert np.isinf(fit.radius_sigma_m) and np.all(np.isinf(np.diag(fit.covariance)))
    assert fit.warnings == (
        "undetermined: the fit kept 4 points for the sphere's 4 parameters, so it passes "
        "through them exactly; σ is infinite (it needs ≥ 5 points)",
    )
    d = fit.to_dict()
    assert d["sigma"] == {"center": [None, None, None], "radius": None}  # JSON null, not 1e-15
    plane = fit_plane(np.array([[0, 0, 1.0], [1, 0, 1], [0, 1, 1]]), threshold_m=1e-3, rng=rng)
    assert np.isinf(plane.d_sigma_m) and np.all(np.isinf(plane.normal_sigma))
    assert "plane's 3 parameters" in plane.warnings[0]
    more = fit_sphere(_ball(rng, n=12, noise=1e-4), threshold_m=0.001, rng=rng, noise="none")
    assert more.determined and more.warnings == () and 0 < more.radius_sigma_m < 1e-3


def test_a_large_cloud_is_fitted_on_a_seeded_subsample_and_counted_on_all() -> None:
    rng = np.random.default_rng(7)
    pts = np.vstack([_ball(rng, n=60_000), np.array([0.05, -0.02, 0.8]) + rng.uniform(
        -0.1, 0.1, (20_000, 3))])  # fmt: skip
    kw = {"threshold_m": 0.002, "noise": "none", "max_points": 5_000}
    fit = fit_sphere(pts, rng=np.random.default_rng(8), **kw)
    again = fit_sphere(pts, rng=np.random.default_rng(8), **kw)
    assert fit.n_fitted == 5_000 and fit.n_points == 80_000
    assert fit.to_dict()["points"] == {"total": 80_000, "fitted": 5_000}
    assert np.array_equal(fit.center_m, again.center_m)  # seeded: the same subsample
    # The inliers are those of the whole cloud (not of the 5,000): all but a few of the 60,000.
    assert fit.inliers.shape == (80_000,) and fit.inliers[:60_000].mean() > 0.99
    assert fit.radius_m == pytest.approx(0.035, abs=3e-4)
    whole = fit_sphere(pts[:4000], rng=np.random.default_rng(8), **kw)
    assert whole.n_fitted == 4000  # at or below max_points nothing is dropped


@pytest.mark.parametrize(
    ("kw", "message"),
    [
        ({"max_points": 3}, "max_points must be ≥ 10"),
        ({"min_support": -1.0}, "min_support must be a finite number ≥ 0"),
        ({"min_support": float("nan")}, "min_support must be a finite number ≥ 0"),
    ],
)
def test_bad_options_are_fit_errors(kw, message) -> None:
    with pytest.raises(FitError, match=message):
        fit_sphere(_ball(np.random.default_rng(0)), threshold_m=0.002, rng=np.random.default_rng(0),
                   **kw)  # fmt: skip


def test_a_cloud_smaller_than_the_inlier_band_is_no_measurement() -> None:
    tiny = np.random.default_rng(9).normal(size=(100, 3)) * 1e-4  # spans ~0.6 mm
    with pytest.raises(FitError, match=r"span 0\.000\d+ m, less than twice the threshold"):
        fit_plane(tiny, threshold_m=0.005, rng=np.random.default_rng(0))


def test_a_point_at_the_sensor_origin_does_not_break_the_ray_fit() -> None:
    # Some drivers write "no return" as (0, 0, 0): it has no ray; the refinement leaves it out
    # (before, its NaN ray direction made the refinement diverge).
    rng = np.random.default_rng(10)
    pts = np.vstack([_ball(rng), np.zeros((1, 3))])
    fit = fit_sphere(pts, threshold_m=0.002, rng=rng)
    assert fit.radius_m == pytest.approx(0.035, abs=3e-4) and not fit.inliers[-1]


def test_extreme_coordinates_fail_cleanly_without_numpy_warnings() -> None:
    big = np.random.default_rng(11).choice([-1.0, 1.0], (50, 3)) * 3.4e38
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # an overflow warning would be a second stderr line
        for fit in (fit_sphere, fit_plane, fit_cylinder):
            with pytest.raises(FitError):
                fit(big, threshold_m=0.005, rng=np.random.default_rng(0))
