import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from teletwin.errors import FitError
from teletwin.perception.cloud import depth_to_cloud
from teletwin.perception.sphere import fit_sphere_algebraic, refine_sphere, sphere_from_four

finite = st.floats(-2.0, 2.0, allow_nan=False)


@given(
    st.tuples(finite, finite, st.floats(0.3, 3.0)),
    st.floats(0.01, 0.5),
    st.integers(0, 2**31 - 1),
)
@settings(max_examples=100, deadline=None)
def test_four_exact_points_give_their_sphere(center, radius, seed) -> None:
    rng = np.random.default_rng(seed)
    v = rng.standard_normal((4, 3))
    p = np.asarray(center) + radius * v / np.linalg.norm(v, axis=1, keepdims=True)
    params, ok = sphere_from_four(p[None])
    if ok[0]:  # a random sample can be nearly coplanar; those are rejected, not wrong
        assert np.allclose(params[0, :3], center, atol=1e-7 * (1 + radius))
        assert params[0, 3] == pytest.approx(radius, rel=1e-6)


def test_coplanar_samples_and_radius_limits_are_rejected() -> None:
    flat = np.array([[[0, 0, 1], [0.1, 0, 1], [0, 0.1, 1], [0.1, 0.1, 1.0]]])
    assert not sphere_from_four(flat)[1][0]
    v = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [-1, 0, 0.0]])
    p = (0.05 * v + [0, 0, 1])[None]
    assert sphere_from_four(p)[1][0]
    assert not sphere_from_four(p, radius_max_m=0.04)[1][0]
    assert not sphere_from_four(p, radius_min_m=0.06)[1][0]


def test_algebraic_fit_is_exact_on_exact_points() -> None:
    rng = np.random.default_rng(0)
    v = rng.standard_normal((50, 3))
    p = np.array([0.2, 0.1, 0.9]) + 0.035 * v / np.linalg.norm(v, axis=1, keepdims=True)
    params = fit_sphere_algebraic(p)
    assert params is not None and np.allclose(params, [0.2, 0.1, 0.9, 0.035], atol=1e-12)


def _ball_points(frame, depth):
    cloud = depth_to_cloud(depth, frame.intrinsics, mask=frame.ball_mask)
    return cloud.points, cloud.sigma_z_m


def test_refinement_on_exact_depth_recovers_the_ball(clean_frame) -> None:
    f = clean_frame
    pts, sig = _ball_points(f, f.depth_true_m)
    start = np.array([*(f.ball_center_sensor + 0.002), 0.033])
    for noise in ("kinect-v1", "none"):
        ref = refine_sphere(pts, start, sigma_z_m=sig, noise=noise)
        # float32 depth carries ~0.05 µm rounding: the fit is exact to a micrometre.
        assert np.allclose(ref.params[:3], f.ball_center_sensor, atol=1e-6)
        assert ref.params[3] == pytest.approx(0.035, abs=1e-6)


def test_ray_aligned_fit_removes_the_small_radius_bias() -> None:
    # Same scene, 12 noise draws: the point-to-surface fit of Kinect noise along the rays is
    # biased small (≈ −0.2 mm in the benchmark); the ray-aligned σ-weighted fit is not.
    from teletwin.perception.synthetic import render_ball_scene

    rng = np.random.default_rng(11)
    err = {"kinect-v1": [], "none": []}
    for _ in range(12):
        f = render_ball_scene(rng, distance_m=0.9, n_clutter=0)
        pts, sig = _ball_points(f, f.depth_m)
        start = np.array([*f.ball_center_sensor, 0.035])
        for noise, e in err.items():
            e.append(refine_sphere(pts, start, sigma_z_m=sig, noise=noise).params[3] - 0.035)
    assert np.mean(err["none"]) < -0.1e-3
    assert abs(np.mean(err["kinect-v1"])) < 0.05e-3


def test_sigma_matches_the_scatter() -> None:
    # Reported σ of the radius should describe the spread over noise draws (within 2×).
    from teletwin.perception.synthetic import render_ball_scene

    rng = np.random.default_rng(12)
    radii, sigmas = [], []
    for _ in range(12):
        f = render_ball_scene(rng, distance_m=0.8, n_clutter=0)
        pts, sig = _ball_points(f, f.depth_m)
        ref = refine_sphere(pts, np.array([*f.ball_center_sensor, 0.035]), sigma_z_m=sig)
        radii.append(ref.params[3])
        sigmas.append(np.sqrt(ref.covariance[3, 3]))
    assert 0.5 < np.std(radii) / np.mean(sigmas) < 2.0


def test_too_few_points_is_a_typed_failure() -> None:
    with pytest.raises(FitError, match="3 points, need ≥ 4"):
        refine_sphere(np.ones((3, 3)), np.zeros(4), sigma_z_m=np.ones(3))
