import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from teletwin.errors import PerceptionError
from teletwin.perception.hue import hue_in_range, hue_mask, rgb_to_hsl


def _random_image(seed: int, shape: tuple[int, int] = (120, 160)) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (*shape, 3), dtype=np.uint8)


def test_matches_opencv_hls_on_random_colours() -> None:
    img = _random_image(0)
    h, s, light = rgb_to_hsl(img)
    hls = cv2.cvtColor(img.astype(np.float32) / 255.0, cv2.COLOR_RGB2HLS)
    # OpenCV's float HLS is the same formula (h in degrees, l and s in [0, 1]); float32
    # rounding leaves ~1e-4 differences.
    grey = np.ptp(img, axis=2) == 0
    dh = np.abs(h - hls[..., 0])
    dh = np.minimum(dh, 360.0 - dh)  # 359.99° and 0° are the same hue
    assert np.max(dh[~grey]) < 1e-2
    assert np.allclose(light, hls[..., 1], atol=1e-5)
    assert np.allclose(s, hls[..., 2], atol=1e-5)


@given(st.tuples(*[st.integers(0, 255)] * 3))
@settings(max_examples=200, deadline=None)
def test_matches_opencv_on_any_single_colour(rgb: tuple[int, int, int]) -> None:
    px = np.array([[rgb]], dtype=np.uint8)
    h, s, light = rgb_to_hsl(px)
    ref = cv2.cvtColor(px.astype(np.float32) / 255.0, cv2.COLOR_RGB2HLS)[0, 0]
    if max(rgb) != min(rgb):
        dh = abs(float(h[0, 0]) - float(ref[0]))
        assert min(dh, 360 - dh) < 1e-2
    else:
        assert h[0, 0] == 0 and s[0, 0] == 0  # Zhu eq. 2 and 4: grey has h = s = 0
    assert float(light[0, 0]) == pytest.approx(float(ref[1]), abs=1e-5)
    assert float(s[0, 0]) == pytest.approx(float(ref[2]), abs=1e-5)


def test_primary_colours_have_their_textbook_hues() -> None:
    px = np.array([[[255, 0, 0], [0, 255, 0], [0, 0, 255], [255, 255, 0], [255, 0, 128]]])
    h, s, light = rgb_to_hsl(px.astype(np.uint8))
    assert np.allclose(h[0], [0, 120, 240, 60, 329.88], atol=0.01)
    assert np.allclose(s[0], 1.0) and np.allclose(light[0, :4], 0.5)


def test_range_wraps_through_zero() -> None:
    h = np.array([355.0, 5.0, 20.0, 180.0, 339.0])
    assert list(hue_in_range(h, 340.0, 20.0)) == [True, True, True, False, False]
    assert list(hue_in_range(h, 0.0, 20.0)) == [False, True, True, False, False]


@pytest.mark.parametrize(
    ("hue", "sat", "light"),
    [((340, 20), 0.5, (0.1, 0.9)), ((100, 140), 0.3, (0.0, 1.0)), ((0, 360), 0.02, (0.2, 0.5))],
)
def test_fast_mask_equals_the_equations_pixel_for_pixel(hue, sat, light) -> None:
    img = _random_image(3, (240, 320))
    h, s, ll = rgb_to_hsl(img)
    expected = hue_in_range(h, *hue) & (s >= sat) & (ll >= light[0]) & (ll <= light[1])
    got = hue_mask(img, hue_deg=hue, min_saturation=sat, lightness=light)
    assert got.dtype == bool and np.array_equal(got, expected)
    assert 0 < got.sum() < got.size  # the case is not trivial


def test_selects_the_red_ball(frame) -> None:
    m = hue_mask(frame.rgb, hue_deg=(340, 20), min_saturation=0.5)
    # The ball's pixels are selected (its darkest shading still has s ≈ 0.78) and nothing of
    # the grey-brown table (s ≈ 0.2) or of the green/blue/yellow clutter.
    assert np.mean(m[frame.ball_mask]) > 0.99
    assert np.count_nonzero(m & ~frame.ball_mask) < 0.01 * np.count_nonzero(frame.ball_mask)


def test_bad_ranges_raise() -> None:
    img = _random_image(1, (4, 4))
    with pytest.raises(PerceptionError, match="hue range"):
        hue_mask(img, hue_deg=(-5, 20))
    with pytest.raises(PerceptionError, match="lightness"):
        hue_mask(img, hue_deg=(0, 20), lightness=(0.8, 0.2))
    with pytest.raises(PerceptionError, match="last axis"):
        rgb_to_hsl(np.zeros((4, 4, 2), dtype=np.uint8))
