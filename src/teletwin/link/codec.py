"""Safe binary encoding of link messages: msgpack maps, numpy arrays as (dtype, shape, bytes).

Never pickle: a message from the link is data, not code. Site states and commands, sent
every tick, have a fixed binary layout (:mod:`teletwin.link.fixed_wire`: a tag byte, a
version byte, numbers at fixed offsets); :func:`decode` tells it by its first byte, which
no msgpack map starts with, and refuses a map of those two kinds. The wire form of every
other message is a
msgpack map ``{"kind": …, "version": …, <field>: <value>, …}``; arrays travel as
``[dtype_str, shape, raw_bytes]`` with a whitelisted little-endian dtype, poses as 7 floats
``wxyz_xyz``. :func:`decode` checks the kind, the version, that exactly the expected fields
are present, and then builds the message, whose constructor validates every field; any
failure is a :class:`~teletwin.errors.MessageError` naming the field. :class:`Decoder` wraps
that for receive loops: it never raises, it counts drops by reason and logs them.

Array shapes are checked in exact integer arithmetic before numpy sees them: an element
count that overflows int64 (``[2**32, 2**32]`` wraps to 0 in numpy) is a ``bad_field``.

An RGB-D frame (version 2) carries compressed images instead of raw arrays
(:mod:`teletwin.link.compression`)::

    rgb:   [encoding, [H, W, 3], file_bytes]                  encoding "png" or "jpeg"
    depth: ["png", [H, W], dtype_str, steps_per_m, file_bytes]  16-bit grey PNG

The frame's ``rgb_encoding`` travels as the first item of ``rgb``. A declared image may not
decode to more than ``max_bytes`` (the bound on a raw message), and the file's own header
must declare the same size and pixel format: a small file that would decode to a huge image
is refused before it is decoded.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import fields
from typing import Any

import msgpack
import numpy as np

from teletwin.errors import GeometryError, LinkError, MessageError
from teletwin.geometry import SE3
from teletwin.link.compression import decode_depth, decode_rgb, encode_depth, encode_rgb
from teletwin.link.fixed_wire import FIXED_TAGS, decode_fixed, encode_command, encode_state
from teletwin.link.messages import CameraImage, Command, Event, Message, RgbdFrame, SiteState

__all__ = ["DEFAULT_MAX_MESSAGE_BYTES", "Decoder", "decode", "encode"]

DEFAULT_MAX_MESSAGE_BYTES = 64 * 1024 * 1024
"""Largest message :func:`decode` accepts, and the most a compressed image in it may decode
to (a raw 640×480 RGB-D frame is about 2.2 MB)."""

_LOG = logging.getLogger("teletwin.link")
_BYTES_LIKE = (bytes, bytearray, memoryview)

_CLASSES: dict[str, type[Any]] = {cls.kind: cls for cls in (CameraImage, RgbdFrame, Event)}
"""The kinds that travel as msgpack maps."""
_FIXED = {cls.kind: cls.version for cls in FIXED_TAGS.values()}
_DTYPES = {np.dtype(t).str: np.dtype(t) for t in (np.float64, np.float32, np.uint8, np.uint16)}
_QUATERNION_NORM_TOL = 1e-6
_MAX_ARRAY_BYTES = 2**62
"""Bound on an array's axes (zero axes left out) times its item size: inside numpy's
index range, which even an empty array must respect."""
_OFF_WIRE = {"rgbd_frame": frozenset({"rgb_encoding"})}
"""Fields that travel inside another field's wire form (``rgb_encoding`` inside ``rgb``)."""
_IMAGE_ENCODINGS = ("png", "jpeg")


def encode(msg: Message) -> bytes:
    """Encode a message: a state or command in its fixed layout, the others as msgpack.

    Raises:
        MessageError: if ``msg`` is not a link message (or a state with > 255 joints).
    """
    if type(msg) is SiteState:
        return encode_state(msg)
    if type(msg) is Command:
        return encode_command(msg)
    cls = type(msg)
    if cls not in _CLASSES.values():
        raise MessageError(
            f"encode: {cls.__name__} is not a link message; valid: "
            f"{sorted(c.__name__ for c in (*_CLASSES.values(), SiteState, Command))}",
            reason="unknown_kind",
        )
    wire: dict[str, Any] = {"kind": msg.kind, "version": msg.version}
    for name in _WIRE_NAMES[msg.kind]:
        wire[name] = _to_wire(name, getattr(msg, name))
    if isinstance(msg, RgbdFrame):
        wire.update(_rgbd_images_to_wire(msg))
    packed = msgpack.packb(wire, use_bin_type=True)
    assert isinstance(packed, bytes)  # packb returns bytes unless given an autoreset Packer
    return packed


def decode(data: bytes, *, max_bytes: int = DEFAULT_MAX_MESSAGE_BYTES) -> Message:
    """Decode and validate bytes from the link (a fixed-layout state or command, or a
    msgpack map).

    Args:
        data: the bytes received.
        max_bytes: larger inputs are rejected before parsing.

    Raises:
        MessageError: with ``reason`` and ``field`` set, if anything is malformed. Nothing
            else: should a field check itself fail on some input, that is reported as a
            ``MessageError`` with reason ``"malformed"`` too, since a peer's bytes must
            never crash the receiver (DESIGN §10).
    """
    try:
        if type(data) is bytes and 0 < len(data) <= max_bytes and data[0] in FIXED_TAGS:
            return decode_fixed(data)  # a state or a command, every tick: the short way
        return _decode(data, max_bytes)
    except MessageError:
        raise
    except Exception as exc:
        raise MessageError(
            f"decode: malformed message ({type(exc).__name__}: {exc})"[:500], reason="malformed"
        ) from exc


def _decode(data: bytes, max_bytes: int) -> Message:
    if not isinstance(data, _BYTES_LIKE):
        raise MessageError(f"decode: expected bytes, got {type(data).__name__}", reason="not_bytes")
    if len(data) > max_bytes:
        raise MessageError(
            f"decode: message of {len(data)} bytes exceeds max_bytes={max_bytes}",
            reason="too_large",
        )
    if data and data[0] in FIXED_TAGS:
        return decode_fixed(data)
    try:
        wire = msgpack.unpackb(data, raw=False, strict_map_key=True)
    except (ValueError, TypeError, OverflowError, msgpack.UnpackException) as exc:
        raise MessageError(
            f"decode: not a msgpack message ({type(exc).__name__}: {exc})", reason="not_msgpack"
        ) from exc
    if not isinstance(wire, dict):
        raise MessageError(
            f"decode: top level must be a map, got {type(wire).__name__}", reason="not_a_map"
        )
    kind = wire.pop("kind", None)
    cls = _CLASSES.get(kind) if isinstance(kind, str) else None
    if cls is None:
        if kind in _FIXED:  # how a state or command travelled before its fixed layout
            raise MessageError(
                f"decode: a {kind} as a msgpack map (version {wire.get('version')!r}) is not "
                f"supported; valid: its fixed layout, version {_FIXED[kind]}",
                reason="bad_version",
                field="version",
            )
        raise MessageError(
            f"decode: unknown kind {kind!r}; valid: {sorted([*_CLASSES, *_FIXED])}",
            reason="unknown_kind",
            field="kind",
        )
    version = wire.pop("version", None)
    if version != cls.version:
        raise MessageError(
            f"decode: {kind} version {version!r} is not supported; valid: {cls.version}",
            reason="bad_version",
            field="version",
        )
    names = _WIRE_NAMES[kind]
    if wire.keys() != names.keys():
        missing = [n for n in names if n not in wire]
        if missing:
            raise MessageError(
                f"decode: {kind} is missing field(s) {missing}",
                reason="missing_field",
                field=missing[0],
            )
        extra = sorted(str(k) for k in wire if k not in names)
        raise MessageError(
            f"decode: {kind} has unknown field(s) {extra}; valid: {list(names)}",
            reason="unknown_field",
            field=extra[0],
        )
    if cls is RgbdFrame:
        images = _rgbd_images_from_wire(wire.pop("rgb"), wire.pop("depth"), max_bytes)
        kwargs = {n: _from_wire(kind, n, wire[n]) for n in names if n in wire} | images
    else:
        kwargs = {
            n: (value if (convert := names[n]) is None else convert(kind, n, value))
            for n, value in wire.items()
        }
    try:
        return cls(**kwargs)
    except MessageError:
        raise
    except (TypeError, ValueError) as exc:
        raise MessageError(f"decode: {kind}: {exc}", reason="bad_field") from exc


class Decoder:
    """Decode messages in a receive loop: a bad message is dropped, counted and logged.

    Drops are logged at WARNING on the 1st, 10th, 100th … drop of each reason so that a
    flood of garbage cannot flood the log; every drop is counted in :attr:`dropped`.
    """

    def __init__(self, *, max_bytes: int = DEFAULT_MAX_MESSAGE_BYTES, name: str = "link") -> None:
        self._max_bytes = max_bytes
        self._name = name
        self.accepted = 0
        self.dropped: dict[str, int] = {}

    def __call__(self, data: bytes) -> Message | None:
        """The decoded message, or None if it was dropped."""
        try:
            msg = decode(data, max_bytes=self._max_bytes)
        except LinkError as exc:
            reason = exc.reason if isinstance(exc, MessageError) else "link_error"
            n = self.dropped.get(reason, 0) + 1
            self.dropped[reason] = n
            if _is_power_of_ten(n):
                _LOG.warning("%s: dropped message #%d for %s: %s", self._name, n, reason, exc)
            return None
        self.accepted += 1
        return msg

    @property
    def dropped_total(self) -> int:
        """Number of messages dropped, all reasons."""
        return sum(self.dropped.values())


# --------------------------------------------------------------------------- wire forms
def _to_wire(name: str, value: Any) -> Any:
    if isinstance(value, SE3):
        return value.wxyz_xyz.tolist()
    if isinstance(value, np.ndarray):
        arr = np.ascontiguousarray(value)
        return [arr.dtype.str, list(arr.shape), arr.tobytes()]
    if name == "data" and not isinstance(value, bytes):
        return dict(value)
    return value


def _from_wire(kind: str, name: str, value: Any) -> Any:
    convert = _CONVERTERS.get(name)
    return value if convert is None else convert(kind, name, value)


def _pose_from_wire(kind: str, name: str, value: Any) -> SE3:
    # type() rather than isinstance: msgpack gives exactly these, and a bool is no number.
    if type(value) is not list or len(value) != 7:
        raise _bad_field(kind, name, "must be a list of 7 numbers wxyz_xyz")
    if not all(type(v) is float or type(v) is int for v in value):
        raise _bad_field(kind, name, "must contain only numbers")
    # A sender sends unit quaternions; anything far off is corruption, not rounding.
    # (NaN passes this test and inf fails it; SE3 refuses either, below.)
    w, x, y, z = value[:4]
    norm = math.sqrt(float(w * w + x * x + y * y + z * z))
    if abs(norm - 1.0) > _QUATERNION_NORM_TOL:
        raise _bad_field(
            kind, name, f"quaternion norm is {norm!r}; must be 1 within {_QUATERNION_NORM_TOL}"
        )
    try:
        return SE3(np.array(value, dtype=np.float64))
    except GeometryError as exc:
        raise _bad_field(kind, name, f"is not a valid pose: {exc}") from exc


def _array_or_none_from_wire(kind: str, name: str, value: Any) -> np.ndarray | None:
    return None if value is None else _array_from_wire(kind, name, value)


def _array_from_wire(kind: str, name: str, value: Any) -> np.ndarray:
    if not (type(value) is list and len(value) == 3):
        raise _bad_field(kind, name, "must be an array triple [dtype, shape, bytes]")
    dtype_str, shape, raw = value
    dtype = _DTYPES.get(dtype_str) if type(dtype_str) is str else None
    if dtype is None:
        raise _bad_field(kind, name, f"has dtype {dtype_str!r}; valid: {sorted(_DTYPES)}")
    if not (
        type(shape) is list and len(shape) <= 3 and all(type(n) is int and n >= 0 for n in shape)
    ):
        raise _bad_field(
            kind, name, f"has shape {shape!r}; must be a list of at most 3 integers >= 0"
        )
    if type(raw) is not bytes:
        raise _bad_field(kind, name, "array data must be bytes")
    # Exact integer arithmetic: numpy's int64 product wraps ([2**32, 2**32] → 0 elements),
    # and numpy refuses even an empty array whose other axes multiply past its index range.
    expected = dtype.itemsize * math.prod(shape)
    if (expected or dtype.itemsize * math.prod(n for n in shape if n)) > _MAX_ARRAY_BYTES:
        raise _bad_field(
            kind, name, f"has shape {shape!r}; its axes multiply past {_MAX_ARRAY_BYTES} bytes"
        )
    if len(raw) != expected:
        raise _bad_field(
            kind, name, f"has {len(raw)} data bytes; shape {shape} of {dtype} needs {expected}"
        )
    try:
        arr = np.frombuffer(raw, dtype=dtype).reshape(shape)
    except ValueError as exc:  # numpy's own limits, should any remain
        raise _bad_field(kind, name, f"has shape {shape!r} that numpy cannot hold: {exc}") from exc
    return arr  # read-only view of the received bytes: no copy, cannot be mutated


def _rgbd_images_to_wire(frame: RgbdFrame) -> dict[str, Any]:
    steps_per_m, depth_png = encode_depth(frame.depth)
    return {
        "rgb": [
            frame.rgb_encoding,
            list(frame.rgb.shape),
            encode_rgb(frame.rgb, frame.rgb_encoding),
        ],
        "depth": ["png", list(frame.depth.shape), frame.depth.dtype.str, steps_per_m, depth_png],
    }


def _rgbd_images_from_wire(rgb: Any, depth: Any, max_bytes: int) -> dict[str, Any]:
    """``rgb``, ``rgb_encoding`` and ``depth`` of an RGB-D frame; every declaration is
    checked before anything is decoded."""
    bad_rgb, bad_depth = _field_error("rgbd_frame", "rgb"), _field_error("rgbd_frame", "depth")
    if not (isinstance(rgb, list) and len(rgb) == 3):
        raise bad_rgb("must be an image triple [encoding, [H, W, 3], file bytes]")
    encoding, rgb_shape, rgb_file = rgb
    if encoding not in _IMAGE_ENCODINGS:
        raise bad_rgb(f"has encoding {encoding!r}; valid: {list(_IMAGE_ENCODINGS)}")
    _check_image_shape(bad_rgb, rgb_shape, 3, 3, max_bytes)
    if rgb_shape[2] != 3:
        raise bad_rgb(f"has shape {rgb_shape!r}; must be [H, W, 3]")
    if not isinstance(rgb_file, bytes):
        raise bad_rgb("image data must be bytes")
    if not (isinstance(depth, list) and len(depth) == 5):
        raise bad_depth('must be ["png", [H, W], dtype, steps_per_m, file bytes]')
    depth_format, depth_shape, dtype_str, steps_per_m, depth_file = depth
    if depth_format != "png":
        raise bad_depth(f"has format {depth_format!r}; valid: ['png']")
    dtype = _DTYPES.get(dtype_str) if isinstance(dtype_str, str) else None
    if dtype is None or dtype not in (np.dtype(np.float32), np.dtype(np.uint16)):
        raise bad_depth(f"has dtype {dtype_str!r}; valid: ['<f4', '<u2']")
    _check_image_shape(bad_depth, depth_shape, 2, 4, max_bytes)
    if depth_shape != rgb_shape[:2]:
        raise bad_depth(f"has shape {depth_shape!r}; the rgb is {rgb_shape[:2]!r}")
    if isinstance(steps_per_m, bool) or not isinstance(steps_per_m, int):
        raise bad_depth(f"has steps_per_m {steps_per_m!r}; must be an integer")
    if not isinstance(depth_file, bytes):
        raise bad_depth("image data must be bytes")
    return {
        "rgb": decode_rgb(rgb_file, encoding, tuple(rgb_shape)),
        "rgb_encoding": encoding,
        "depth": decode_depth(
            depth_file, steps_per_m=steps_per_m, dtype=dtype, shape=tuple(depth_shape)
        ),
    }


def _check_image_shape(
    bad: Callable[[str], MessageError],
    shape: Any,
    ndim: int,
    decoded_item_bytes: int,
    max_bytes: int,
) -> None:
    if not (
        isinstance(shape, list)
        and len(shape) == ndim
        and all(isinstance(n, int) and not isinstance(n, bool) and n > 0 for n in shape)
    ):
        raise bad(f"has shape {shape!r}; must be {ndim} integers > 0")
    decoded = shape[0] * shape[1] * decoded_item_bytes
    if decoded > max_bytes:
        raise bad(
            f"declares {shape[0]}×{shape[1]} pixels, {decoded} bytes decoded; at most {max_bytes}"
        )


def _bad_field(kind: str, name: str, what: str) -> MessageError:
    return MessageError(f"decode: {kind} field {name!r} {what}", reason="bad_field", field=name)


def _field_error(kind: str, name: str) -> Callable[[str], MessageError]:
    def make(what: str) -> MessageError:
        return _bad_field(kind, name, what)

    return make


def _is_power_of_ten(n: int) -> bool:
    while n % 10 == 0:
        n //= 10
    return n == 1


_CONVERTERS: dict[str, Callable[[str, str, Any], Any]] = {
    "T_world_sensor": _pose_from_wire,
    "pixels": _array_or_none_from_wire,
    "rgb": _array_from_wire,
    "depth": _array_from_wire,
    "K": _array_from_wire,
}
"""How a field's wire form becomes its value; fields not here travel as they are."""

_WIRE_NAMES: dict[str, dict[str, Callable[[str, str, Any], Any] | None]] = {
    kind: {
        f.name: _CONVERTERS.get(f.name)
        for f in fields(cls)
        if f.name not in _OFF_WIRE.get(kind, frozenset())
    }
    for kind, cls in _CLASSES.items()
}
"""Each kind's wire fields in order, with their converters: built once, not per message."""
