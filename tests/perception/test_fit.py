import numpy as np
import pytest

from teletwin.errors import FitError
from teletwin.perception.cloud import Cloud
from teletwin.perception.fit import fit_sphere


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
    with pytest.raises(FitError, match="degenerate"):
        fit_sphere(c, threshold_m=0.002, rng=np.random.default_rng(0))
