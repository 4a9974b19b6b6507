import numpy as np
import pytest

from teletwin.camera.kinect import (
    add_kinect_noise,
    quantisation_step_m,
    sigma_z_m,
    sigma_z_total_m,
)
from teletwin.errors import CameraError


def test_sigma_z_matches_nguyen_at_known_depths() -> None:
    # Nguyen 2012: 1.2 mm at 0.4 m (the minimum), 0.0012 + 0.0019·0.36 = 1.884 mm at 1 m.
    assert sigma_z_m(0.4) == pytest.approx(0.0012)
    assert sigma_z_m(1.0) == pytest.approx(0.001884)
    assert sigma_z_m(np.array([0.4, 1.0])).shape == (2,)


def test_quantisation_step_grows_with_z_squared() -> None:
    # One 1/8 px disparity step at 1 m with f b = 580·0.075 = 43.5 px·m is 1/348 m ≈ 2.87 mm.
    assert quantisation_step_m(1.0) == pytest.approx(1.0 / 348.0)
    assert quantisation_step_m(2.0) == pytest.approx(4.0 / 348.0)


def test_noise_statistics_on_a_flat_wall() -> None:
    rng = np.random.default_rng(0)
    depth = np.full((200, 200), 1.0, dtype=np.float32)
    noisy = add_kinect_noise(depth, rng)
    assert noisy.dtype == np.float32 and noisy.shape == depth.shape
    err = noisy.astype(np.float64) - 1.0
    # 40 000 samples: the std estimate is good to ~1 %, allow 5 % for the quantisation model.
    assert np.std(err) == pytest.approx(float(sigma_z_total_m(1.0)), rel=0.05)
    assert abs(np.mean(err)) < 5e-5  # unbiased to well under the 2.9 mm step
    # Every value is f b / (k/8) for an integer k: the disparity is quantised.
    k = 43.5 / noisy.astype(np.float64) * 8
    assert np.allclose(k, np.round(k), atol=1e-3)


def test_invalid_and_out_of_range_pixels_become_zero() -> None:
    rng = np.random.default_rng(1)
    depth = np.array([[0.0, np.nan, 0.3, 1.0, 5.0, np.inf]], dtype=np.float32)
    out = add_kinect_noise(depth, rng)
    assert np.all(np.isfinite(out))
    assert list(out[0, [0, 1, 2, 4, 5]]) == [0, 0, 0, 0, 0]
    assert out[0, 3] > 0


def test_bad_arguments_raise() -> None:
    with pytest.raises(CameraError, match="must be"):
        add_kinect_noise(np.ones(5), np.random.default_rng())
    with pytest.raises(CameraError, match="min_m"):
        add_kinect_noise(np.ones((2, 2)), np.random.default_rng(), min_m=3.0, max_m=1.0)
