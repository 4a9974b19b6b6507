"""Compressed images on the wire: depth steps, colour files, headers read before decoding."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from teletwin.errors import MessageError
from teletwin.link.compression import (
    ImageHeader,
    decode_depth,
    decode_rgb,
    encode_depth,
    encode_rgb,
    image_header,
)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(0.5, 6.5))
def test_float_depth_round_trips_within_half_a_step_and_zero_stays_zero(seed, top_m):
    rng = np.random.default_rng(seed)
    depth = rng.uniform(0.0, top_m, (7, 9)).astype(np.float32)
    depth[rng.random((7, 9)) < 0.3] = 0.0
    steps_per_m, png = encode_depth(depth)
    assert steps_per_m == 10_000
    back = decode_depth(png, steps_per_m=steps_per_m, dtype=np.dtype(np.float32), shape=(7, 9))
    assert back.dtype == np.float32 and not back.flags.writeable
    tol = 0.5e-4 + 2 * np.spacing(np.float32(top_m))  # half a step + float32 rounding
    err = np.abs(back.astype(np.float64) - depth)
    # A valid depth under half a step becomes one step, not 0 (invalid): ≤ 1 step there.
    tiny = (depth > 0) & (depth < 0.5e-4)
    assert float(np.max(err[~tiny], initial=0.0)) <= tol
    assert np.all(back[tiny] == np.float32(1e-4))
    np.testing.assert_array_equal(back == 0, depth == 0)


def test_depth_units_switch_to_millimetres_beyond_6_5535_m_and_tiny_depth_stays_valid():
    assert encode_depth(np.array([[6.5535]], np.float32))[0] == 10_000
    assert encode_depth(np.array([[6.5536]], np.float32))[0] == 1_000
    steps_per_m, png = encode_depth(np.array([[1e-6, 0.0, 65.535]], np.float32))
    back = decode_depth(png, steps_per_m=steps_per_m, dtype=np.dtype(np.float32), shape=(1, 3))
    np.testing.assert_allclose(back, [[1e-3, 0.0, 65.535]], rtol=1e-7)  # 1 µm → 1 step
    with pytest.raises(MessageError, match=r"at most 65\.535 m"):
        encode_depth(np.array([[70.0]], np.float32))


def test_millimetre_depth_is_bit_exact():
    mm = np.arange(0, 65536, 4369, dtype=np.uint16).reshape(2, 8)
    steps_per_m, png = encode_depth(mm)
    assert steps_per_m == 1_000
    back = decode_depth(png, steps_per_m=1_000, dtype=np.dtype(np.uint16), shape=(2, 8))
    np.testing.assert_array_equal(back, mm)
    with pytest.raises(MessageError, match="millimetres"):
        decode_depth(png, steps_per_m=10_000, dtype=np.dtype(np.uint16), shape=(2, 8))


def test_png_colour_is_lossless_and_headers_are_read_without_decoding():
    rgb = np.random.default_rng(0).integers(0, 256, (5, 7, 3)).astype(np.uint8)
    png = encode_rgb(rgb, "png")
    assert image_header(png) == ImageHeader("png", 5, 7, 3, 8)
    np.testing.assert_array_equal(decode_rgb(png, "png", (5, 7, 3)), rgb)
    jpeg = encode_rgb(rgb, "jpeg")
    assert image_header(jpeg) == ImageHeader("jpeg", 5, 7, 3, 8)
    assert decode_rgb(jpeg, "jpeg", (5, 7, 3)).shape == (5, 7, 3)
    _, depth_png = encode_depth(np.ones((5, 7), np.float32))
    assert image_header(depth_png) == ImageHeader("png", 5, 7, 1, 16)


def test_a_progressive_jpeg_with_segments_before_its_frame_header_is_read():
    rgb = np.zeros((33, 17, 3), np.uint8)
    ok, buf = cv2.imencode(".jpg", rgb, [cv2.IMWRITE_JPEG_PROGRESSIVE, 1])
    assert ok
    data = buf.tobytes()
    app = b"\xff\xe1" + (18).to_bytes(2, "big") + b"Exif\x00\x00" + bytes(10)  # an APP1
    data = data[:2] + app + data[2:]
    assert image_header(data) == ImageHeader("jpeg", 33, 17, 3, 8)


@pytest.mark.parametrize(
    ("data", "match"),
    [
        (b"", "bad magic"),
        (b"GIF89a" + bytes(30), "bad magic"),
        (b"\x89PNG\r\n\x1a\n" + bytes(8), "without an IHDR"),
        (b"\x89PNG\r\n\x1a\n\x00\x00\x00\x0dIHDR" + bytes(13), "colour type 0, 0×0"),
        (b"\x89PNG\r\n\x1a\n\x00\x00\x00\x0dIHDR" + bytes(8) + b"\x08\x06" + bytes(3), "type 6"),
        (b"\xff\xd8\xff\xda\x00\x02", "without a frame header"),
        (b"\xff\xd8\xff\xc0\x00\x11\x08\x00\x00\x00\x10\x03" + bytes(9), "0 components|16×0"),
        (b"\xff\xd8\xff\xc0\x00\x11\x08\x00\x10", "cut frame header"),
        (b"\xff\xd8\xff\xe0\x00\x10" + bytes(14) + bytes(4), "bad segment"),
    ],
)
def test_bad_headers_are_bad_fields(data, match):
    with pytest.raises(MessageError, match=match) as info:
        image_header(data, field="rgb")
    assert (info.value.reason, info.value.field) == ("bad_field", "rgb")


def test_a_file_that_declares_another_size_or_format_is_refused_before_decoding():
    png = encode_rgb(np.zeros((4, 4, 3), np.uint8), "png")
    with pytest.raises(MessageError, match="file declares png 4×4 colour 8-bit"):
        decode_rgb(png, "png", (4, 5, 3))
    with pytest.raises(MessageError, match="file declares png"):
        decode_rgb(png, "jpeg", (4, 4, 3))
    _, depth_png = encode_depth(np.ones((4, 4), np.float32))
    with pytest.raises(MessageError, match="grey 16-bit"):
        decode_rgb(depth_png, "png", (4, 4, 3))
    with pytest.raises(MessageError, match="does not decode"):
        decode_rgb(png[:-20], "png", (4, 4, 3))  # cut inside its image data
