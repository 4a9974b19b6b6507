import numpy as np
import pytest

from teletwin.errors import FitError
from teletwin.perception.fit import fit_plane
from teletwin.perception.plane import plane_from_three, refine_plane


def test_three_points_give_their_plane_and_collinear_ones_are_rejected() -> None:
    p = np.array([[[0, 0, 1.0], [1, 0, 1], [0, 1, 1]], [[0, 0, 0], [1, 1, 1], [2, 2, 2.0]]])
    params, ok = plane_from_three(p)
    assert ok[0] and not ok[1]
    assert np.allclose(np.abs(params[0]), [0, 0, 1, 1])


def test_fits_a_tilted_table_among_outliers() -> None:
    rng = np.random.default_rng(0)
    n = np.array([0.0, -0.5, -1.0]) / np.sqrt(1.25)
    d = 0.9
    xy = rng.uniform(-0.3, 0.3, (600, 2))
    z = (-d - n[0] * xy[:, 0] - n[1] * xy[:, 1]) / n[2]
    pts = np.column_stack([xy, z]) + 0.001 * rng.standard_normal((600, 3))
    pts = np.vstack([pts, rng.uniform(-0.3, 0.3, (400, 3)) + np.array([0, 0, 0.9])])
    fit = fit_plane(pts, threshold_m=0.004, rng=rng)
    # The normal faces the sensor at the origin, so n·0 + d > 0.
    assert fit.d_m > 0 and np.allclose(fit.normal, n, atol=5e-3)
    assert fit.d_m == pytest.approx(d, abs=1e-3)
    assert fit.inliers[:600].mean() > 0.99 and fit.rms_m == pytest.approx(0.001, rel=0.3)
    assert np.all(fit.normal_sigma < 5e-3) and 0 < fit.d_sigma_m < 1e-3
    assert fit.to_dict()["model"] == "plane"


def test_plane_failures_are_typed() -> None:
    with pytest.raises(FitError, match="2 points, need ≥ 3"):
        fit_plane(np.ones((2, 3)), threshold_m=0.01, rng=np.random.default_rng())
    line = np.outer(np.linspace(0, 1, 20), [1.0, 2.0, 3.0])
    with pytest.raises(FitError, match="collinear"):
        refine_plane(line)
    with pytest.raises(FitError, match="degenerate"):
        fit_plane(line, threshold_m=0.01, rng=np.random.default_rng())


def test_normal_distance_weight_as_pcl_normal_plane() -> None:
    # A table at z = 1 m: 300 points with normals (0, 0, -1), 100 whose normals are 60° off
    # (an edge, a blur). PCL's SampleConsensusModelNormalPlane score w·θ + (1 − w)·|d| with
    # w = 0.1 puts those at ≥ 0.105 > the 0.02 threshold; unweighted all 400 are inliers.
    rng = np.random.default_rng(2)
    pts = np.column_stack([rng.uniform(-0.5, 0.5, (400, 2)), np.ones(400)])
    nrm = np.tile([0.0, 0.0, -1.0], (400, 1))
    nrm[300:] = [np.sin(np.radians(60)), 0.0, -np.cos(np.radians(60))]
    kw = {"threshold_m": 0.02, "rng": np.random.default_rng(0), "normals": nrm}
    assert fit_plane(pts, **kw).n_inliers == 400
    w = fit_plane(pts, normal_distance_weight=0.1, **kw)
    assert w.n_inliers == 300 and not w.inliers[300:].any()
    assert w.d_m == pytest.approx(1.0, abs=1e-9) and np.allclose(w.normal, [0, 0, -1])
    # Without normals a weight makes the fit estimate them (PCA of neighbours): all agree here.
    est = fit_plane(pts, threshold_m=0.02, rng=np.random.default_rng(0), normal_distance_weight=0.1)
    assert est.n_inliers == 400


@pytest.mark.parametrize("weight", [0.0, 0.1])
def test_scores_costs_and_refit_are_the_numpy_formulas(weight: float) -> None:
    # Compiled scores against n·p + d and PCL's w·acos|n·m| + (1 − w)·|n·p + d| in NumPy,
    # one-pass MSAC costs against msac_cost of them, and the refit (moments from indices)
    # against refine_plane of the gathered points.
    from teletwin.perception.plane import PlaneModel
    from teletwin.perception.ransac import msac_cost

    rng = np.random.default_rng(4)
    pts = np.column_stack([rng.uniform(-0.5, 0.5, (500, 2)), 1.0 + 0.01 * rng.standard_normal(500)])
    nrm = np.array([0.0, 0.0, -1.0]) + 0.15 * rng.standard_normal((500, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    n = np.array([0.0, 0.0, -1.0]) + 0.05 * rng.standard_normal((6, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    params = np.column_stack([n, 1.0 + 0.01 * rng.standard_normal(6)])
    d = params[:, :3] @ pts.T + params[:, 3:]
    theta = np.arccos(np.clip(np.abs(params[:, :3] @ nrm.T), 0, 1))
    want = d if weight == 0 else weight * theta + (1 - weight) * np.abs(d)
    model = PlaneModel(pts, nrm, normal_weight=weight)
    assert np.allclose(model.residuals(params, None), want, rtol=0, atol=1e-13)
    t = 0.02
    assert 0.05 < np.mean(np.abs(want) >= t) < 0.95
    assert np.allclose(model.costs(params, None, t), msac_cost(want, t), rtol=1e-12, atol=0)
    idx = np.flatnonzero(np.abs(want[0]) < t)
    refit = model.refit(params[0], idx)
    assert refit is not None
    assert np.allclose(refit, refine_plane(pts[idx]).params, rtol=0, atol=1e-12)


def test_the_scores_acos_is_within_one_ulp_of_the_c_librarys() -> None:
    from teletwin.perception._compiled import acos01

    rng = np.random.default_rng(4)
    x = np.concatenate([rng.uniform(0.0, 1.0, 20_000), 1.0 - rng.uniform(0.0, 1e-6, 5_000)])
    got = np.array([acos01(v) for v in x])
    want = np.arccos(x)
    assert np.max(np.abs(got - want) / np.spacing(want)) <= 1.0
    assert acos01(0.0) == np.pi / 2 and acos01(1.0) == 0.0 and acos01(1.0 + 1e-15) == 0.0
    assert np.isnan(acos01(np.nan))
