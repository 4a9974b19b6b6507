"""Compressed images on the wire: colour as PNG (lossless) or JPEG, depth as 16-bit PNG.

Depth travels as unsigned 16-bit steps of a fixed unit, ``steps_per_m`` steps a metre:

* float32 metres in 0.1 mm steps (10,000 a metre, up to 6.5535 m), or in 1 mm steps when the
  frame holds a depth beyond that (up to 65.535 m). Rounding to the nearest step errs by at
  most half a step, 0.05 mm (σ = 0.1 mm / √12 = 0.029 mm): 40 times below the Kinect's best
  σ_z, 1.2 mm at 0.4 m (Nguyen et al. 2012, :func:`teletwin.camera.sigma_z_m`), so the
  quantisation adds nothing a consumer can see; at 1 mm steps the bound is 0.5 mm against
  σ_z ≥ 73 mm beyond 6.5 m. Invalid depth (0) stays 0, and a valid depth below half a step
  becomes one step rather than invalid.
* uint16 millimetres as they are (1,000 steps a metre): bit-exact.

PNG is written with zlib level 1 and no row filter: on the simulated Kinect's frames that is
both the fastest and the smallest setting (the depth noise defeats the filters, the rendered
colour does not need them).

Decoding checks the file's own header (PNG IHDR, JPEG SOF) against the shape and pixel format
the message declares *before* OpenCV allocates anything: a few-kilobyte PNG that declares
100,000 × 100,000 pixels (a decompression bomb) is refused undecoded. Errors are
:class:`~teletwin.errors.MessageError` with reason ``"bad_field"`` and the field named.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np
import numpy.typing as npt

from teletwin.errors import MessageError

__all__ = [
    "DEPTH_STEPS_PER_M",
    "ColourEncoding",
    "ImageHeader",
    "decode_depth",
    "decode_rgb",
    "encode_depth",
    "encode_rgb",
    "image_header",
]

ColourEncoding = Literal["png", "jpeg"]

DEPTH_STEPS_PER_M: tuple[int, ...] = (10_000, 1_000)
"""Depth units on the wire, steps a metre: 0.1 mm (float32 up to 6.5535 m), 1 mm."""

_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
_JPEG_MAGIC = b"\xff\xd8\xff"
_UINT16_MAX = 65_535
_JPEG_QUALITY = 90
_PNG_PARAMS = [cv2.IMWRITE_PNG_COMPRESSION, 1]
if hasattr(cv2, "IMWRITE_PNG_FILTER"):  # OpenCV >= 4.11
    _PNG_PARAMS += [cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_NONE]
# PNG colour types (PNG spec §11.2.2): 0 grey, 2 RGB; JPEG start-of-frame markers: C0–CF but
# DHT (C4), JPG (C8) and DAC (CC).
_PNG_CHANNELS = {0: 1, 2: 3}
_JPEG_SOF = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}


@dataclass(frozen=True)
class ImageHeader:
    """What an image file declares about itself, read without decoding it.

    Attributes:
        format: ``"png"`` or ``"jpeg"``.
        height_px, width_px: image size.
        channels: 1 (grey) or 3 (colour); other PNG colour types are not accepted here.
        bit_depth: bits per sample (8 or 16).
    """

    format: ColourEncoding
    height_px: int
    width_px: int
    channels: int
    bit_depth: int


def encode_rgb(
    rgb: npt.NDArray[np.uint8], encoding: ColourEncoding, *, field: str = "rgb"
) -> bytes:
    """Compress (H, W, 3) uint8 RGB as a PNG or JPEG (quality 90) file.

    Raises:
        MessageError: if OpenCV cannot encode it.
    """
    bgr = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR)
    if encoding == "png":
        ok, buf = cv2.imencode(".png", bgr, _PNG_PARAMS)
    else:
        ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, _JPEG_QUALITY])
    if not ok:
        raise _bad(field, f"OpenCV could not encode {rgb.shape} pixels as {encoding}")
    return buf.tobytes()


def decode_rgb(
    data: bytes, encoding: ColourEncoding, shape: tuple[int, int, int], *, field: str = "rgb"
) -> npt.NDArray[np.uint8]:
    """(H, W, 3) uint8 RGB from a PNG or JPEG file that must declare ``shape``, read-only.

    Raises:
        MessageError: if the file is not an 8-bit colour ``encoding`` file of that size, or
            does not decode.
    """
    header = image_header(data, field=field)
    want = ImageHeader(encoding, shape[0], shape[1], 3, 8)
    if header != want:
        raise _bad(
            field, f"file declares {_describe(header)}; the message declares {_describe(want)}"
        )
    bgr = _imdecode(data, cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION, field, encoding)
    if bgr.shape != shape or bgr.dtype != np.uint8:
        raise _bad(field, f"decoded to {bgr.shape} {bgr.dtype}, expected {shape} uint8")
    rgb = np.asarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), dtype=np.uint8)
    rgb.flags.writeable = False
    return rgb


def encode_depth(
    depth: npt.NDArray[np.float32] | npt.NDArray[np.uint16], *, field: str = "depth"
) -> tuple[int, bytes]:
    """``(steps_per_m, png)``: (H, W) depth as a 16-bit grey PNG (see the module docstring).

    Args:
        depth: float32 metres (>= 0, <= 65.535) or uint16 millimetres; 0 = invalid.

    Raises:
        MessageError: if a float32 depth exceeds 65.535 m or OpenCV cannot encode it.
    """
    if depth.dtype == np.uint16:
        steps_per_m, steps = 1_000, np.ascontiguousarray(depth)
    else:
        # The steps round to at most 65,535 (the 0.25 margin is float32's rounding of the
        # product, < 0.004 there, so rint never reaches 65,536).
        top_m = float(depth.max(initial=0.0))
        steps_per_m = next((s for s in DEPTH_STEPS_PER_M if top_m * s <= _UINT16_MAX + 0.25), 0)
        if steps_per_m == 0:
            raise _bad(field, f"has a depth of {top_m:g} m; the wire carries at most 65.535 m")
        scaled = np.rint(depth * np.float32(steps_per_m))
        # A valid depth under half a step stays valid: one step, not 0 (= invalid).
        scaled[(scaled == 0) & (depth > 0)] = 1
        steps = scaled.astype(np.uint16)
    ok, buf = cv2.imencode(".png", steps, _PNG_PARAMS)
    if not ok:
        raise _bad(field, f"OpenCV could not encode {depth.shape} depth as a 16-bit PNG")
    return steps_per_m, buf.tobytes()


def decode_depth(
    data: bytes,
    *,
    steps_per_m: int,
    dtype: np.dtype,
    shape: tuple[int, int],
    field: str = "depth",
) -> npt.NDArray[np.float32] | npt.NDArray[np.uint16]:
    """(H, W) depth from a 16-bit grey PNG of ``steps_per_m`` steps a metre, read-only.

    Args:
        data: the PNG file.
        steps_per_m: one of :data:`DEPTH_STEPS_PER_M`; uint16 depth needs 1,000 (millimetres).
        dtype: float32 (metres, returned as steps / steps_per_m) or uint16 (the steps).
        shape: (H, W) the message declares.

    Raises:
        MessageError: if the unit or file does not fit, or the file does not decode.
    """
    if dtype == np.uint16 and steps_per_m != 1_000:
        raise _bad(field, f"uint16 depth is in millimetres (1000 steps/m), got {steps_per_m!r}")
    if dtype != np.uint16 and steps_per_m not in DEPTH_STEPS_PER_M:
        raise _bad(field, f"has {steps_per_m!r} steps/m; valid: {list(DEPTH_STEPS_PER_M)}")
    header = image_header(data, field=field)
    want = ImageHeader("png", shape[0], shape[1], 1, 16)
    if header != want:
        raise _bad(
            field, f"file declares {_describe(header)}; the message declares {_describe(want)}"
        )
    steps = _imdecode(data, cv2.IMREAD_UNCHANGED, field, "png")
    if steps.shape != shape or steps.dtype != np.uint16:
        raise _bad(field, f"decoded to {steps.shape} {steps.dtype}, expected {shape} uint16")
    if dtype == np.uint16:
        out: np.ndarray = steps
    else:
        out = np.divide(steps, np.float32(steps_per_m), dtype=np.float32)
    out.flags.writeable = False
    return out


def image_header(data: bytes, *, field: str = "data") -> ImageHeader:
    """The size and pixel format a PNG or JPEG file declares, without decoding it.

    Raises:
        MessageError: if ``data`` is neither, or its header is cut short or unsupported.
    """
    if data.startswith(_PNG_MAGIC):
        return _png_header(data, field)
    if data.startswith(_JPEG_MAGIC):
        return _jpeg_header(data, field)
    raise _bad(field, "is neither a PNG nor a JPEG file (bad magic bytes)")


def _png_header(data: bytes, field: str) -> ImageHeader:
    # PNG spec §5.6: IHDR comes first: length, "IHDR", width, height, bit depth, colour type.
    if len(data) < 8 + 8 + 13 or data[12:16] != b"IHDR":
        raise _bad(field, "is a PNG file without an IHDR header")
    width, height, bit_depth, colour_type = struct.unpack(">IIBB", data[16:26])
    channels = _PNG_CHANNELS.get(colour_type)
    if channels is None or width == 0 or height == 0:
        raise _bad(
            field,
            f"is a PNG of colour type {colour_type}, {width}×{height}; need grey (0) or RGB (2), "
            "non-empty",
        )
    return ImageHeader("png", height, width, channels, bit_depth)


def _jpeg_header(data: bytes, field: str) -> ImageHeader:
    # ITU T.81 §B.1: segments FF xx [length(2) payload]; the frame header (SOFn) holds
    # precision, height, width, components; scanning stops at start-of-scan (DA).
    i, n = 2, len(data)
    while i + 4 <= n:
        if data[i] != 0xFF:
            raise _bad(field, f"is a JPEG file with a bad segment at byte {i}")
        marker = data[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if 0xD0 <= marker <= 0xD7 or marker == 0x01:  # no length
            i += 2
            continue
        (length,) = struct.unpack(">H", data[i + 2 : i + 4])
        if marker in _JPEG_SOF:
            if length < 8 or i + 10 > n:
                raise _bad(field, "is a JPEG file with a cut frame header")
            precision, height, width, components = struct.unpack(">BHHB", data[i + 4 : i + 10])
            if height == 0 or width == 0 or components not in (1, 3):
                raise _bad(
                    field,
                    f"is a JPEG of {width}×{height}, {components} components; "
                    "need a declared size and 1 or 3 components",
                )
            return ImageHeader("jpeg", height, width, components, precision)
        if marker == 0xDA or length < 2:
            break
        i += 2 + length
    raise _bad(field, "is a JPEG file without a frame header before its image data")


def _imdecode(data: bytes, flags: int, field: str, encoding: str) -> np.ndarray:
    try:
        img = cv2.imdecode(np.frombuffer(data, np.uint8), flags)
    except cv2.error as exc:
        raise _bad(field, f"does not decode as {encoding}: {exc}") from exc
    if img is None:
        raise _bad(field, f"does not decode as {encoding}")
    return img


def _describe(h: ImageHeader) -> str:
    kind = "colour" if h.channels == 3 else "grey"
    return f"{h.format} {h.height_px}×{h.width_px} {kind} {h.bit_depth}-bit"


def _bad(field: str, what: str) -> MessageError:
    return MessageError(f"rgbd_frame field {field!r} {what}", reason="bad_field", field=field)
