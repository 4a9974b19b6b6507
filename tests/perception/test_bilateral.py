import numpy as np
import pytest

from teletwin.errors import PerceptionError
from teletwin.perception.bilateral import bilateral_depth, bilateral_depth_roi


def _noisy_wall(seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return (1.0 + 0.002 * rng.standard_normal((60, 80))).astype(np.float32)


def test_smooths_a_flat_wall() -> None:
    d = _noisy_wall()
    out = bilateral_depth(d, diameter_px=5, sigma_depth_m=0.01, sigma_space_px=2.0)
    # A 5×5 window with σ_s = 2 px averages ~15 effective samples: noise falls by > 2.5×.
    assert np.std(out[5:-5, 5:-5]) < np.std(d) / 2.5


def test_holes_stay_holes_and_do_not_leak() -> None:
    d = _noisy_wall()
    d[20:30, 20:30] = 0.0
    d[5, 5] = np.nan
    out = bilateral_depth(d)
    assert out.dtype == np.float32 and np.all(np.isfinite(out))
    assert np.all(out[20:30, 20:30] == 0) and out[5, 5] == 0
    # Next to the hole the zeros carry no weight: the depth stays on the wall (±10 mm).
    ring = out[18:32, 18:32].copy()
    ring[2:12, 2:12] = 1.0
    assert np.all(np.abs(ring - 1.0) < 0.01)


def test_preserves_a_depth_step() -> None:
    d = np.full((40, 40), 1.0, dtype=np.float32)
    d[:, 20:] = 1.2
    out = bilateral_depth(d, sigma_depth_m=0.01)
    assert np.allclose(out[:, :20], 1.0, atol=1e-4) and np.allclose(out[:, 20:], 1.2, atol=1e-4)


def test_roi_equals_whole_image_inside_the_box() -> None:
    d = _noisy_wall(1)
    d[0:10, :] = 0.0
    mask = np.zeros(d.shape, dtype=bool)
    mask[12:30, 30:50] = True
    full = bilateral_depth(d)
    roi = bilateral_depth_roi(d, mask)
    assert np.array_equal(roi[12:30, 30:50], full[12:30, 30:50])
    assert np.array_equal(roi[40:, :20], d[40:, :20])  # outside the box: unfiltered


def test_all_invalid_input_is_returned_as_zeros() -> None:
    out = bilateral_depth(np.full((10, 10), np.nan, dtype=np.float32))
    assert np.all(out == 0)


def test_bad_parameters_raise() -> None:
    with pytest.raises(PerceptionError, match="odd"):
        bilateral_depth(np.ones((5, 5)), diameter_px=4)
    with pytest.raises(PerceptionError, match="sigmas"):
        bilateral_depth(np.ones((5, 5)), sigma_depth_m=0.0)
