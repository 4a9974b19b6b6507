"""Typed, versioned link messages: site state, camera images, RGB-D frames, commands, events.

Every message is a frozen dataclass with a ``kind`` tag and a ``version`` (class constants),
a sequence number ``seq`` (per sender and kind, increasing) and the time ``t_s`` it was
produced on the sender's clock. Construction validates every field (shapes, dtypes, finite
numbers) and freezes arrays read-only, so a message that exists is a valid message; the wire
encoding lives in :mod:`teletwin.link.codec`. (States and commands decoded from their fixed
layout, :mod:`teletwin.link.fixed_wire`, are assembled without running these checks again:
that decoder makes the same ones, and its tests hold it to these constructors' verdicts.)
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, ClassVar, Literal

import numpy as np
import numpy.typing as npt

from teletwin.errors import MessageError
from teletwin.geometry import SE3
from teletwin.pickling import FrozenPickle

__all__ = [
    "CameraImage",
    "Command",
    "Event",
    "Message",
    "RgbdFrame",
    "Scalar",
    "SiteState",
]

Scalar = bool | int | float | str
"""Values allowed in ``SiteState.task_state`` and ``Event.data``."""

_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
_JPEG_MAGIC = b"\xff\xd8\xff"
_INT_LIMIT = 2**63  # msgpack carries signed 64-bit integers
_MAX_DEPTH_M = 65.535  # 65,535 steps of 1 mm: the most a 16-bit depth PNG carries


@dataclass(frozen=True, eq=False)
class SiteState(FrozenPickle):
    """The site's measured state (site → master), sampled at site time ``t_s``.

    Attributes:
        seq: sequence number, >= 0.
        t_s: site time of the measurement, seconds.
        q_rad: (n,) float64 joint positions, rad.
        qd_rad_per_s: (n,) float64 joint velocities, rad/s.
        T_world_ee: measured end-effector (gripper) pose in the world frame.
        gripper_opening_m: distance between the fingers, m, >= 0.
        finger_force_n: (2,) float64 measured normal force on each finger, N.
        wrist_wrench_n_nm: (6,) float64 wrist F/T reading ``(fx, fy, fz, tx, ty, tz)`` in the
            sensor frame, N and N·m.
        task_state: task flags and values by name (``{"lever.angle_rad": 0.3, "fan.on": True}``).
        executed_command_seq: seq of the command the site was executing, None before the first.
        executed_command_t_s: that command's ``t_s`` (master clock), for round-trip estimates.
        holding: True when the site holds its pose (watchdog, hold command, or no command).
    """

    kind: ClassVar[str] = "site_state"
    version: ClassVar[int] = 1

    seq: int
    t_s: float
    q_rad: npt.NDArray[np.float64]
    qd_rad_per_s: npt.NDArray[np.float64]
    T_world_ee: SE3
    gripper_opening_m: float
    finger_force_n: npt.NDArray[np.float64]
    wrist_wrench_n_nm: npt.NDArray[np.float64]
    task_state: Mapping[str, Scalar] = field(default_factory=dict)
    executed_command_seq: int | None = None
    executed_command_t_s: float | None = None
    holding: bool = False

    def __post_init__(self) -> None:
        _header(self)
        q = _array(self, "q_rad", self.q_rad, (np.float64,), ndim=1)
        _array(self, "qd_rad_per_s", self.qd_rad_per_s, (np.float64,), shape=q.shape)
        _pose(self, "T_world_ee", self.T_world_ee)
        _real(self, "gripper_opening_m", self.gripper_opening_m, minimum=0.0)
        _array(self, "finger_force_n", self.finger_force_n, (np.float64,), shape=(2,))
        _array(self, "wrist_wrench_n_nm", self.wrist_wrench_n_nm, (np.float64,), shape=(6,))
        _scalars(self, "task_state", self.task_state)
        if self.executed_command_seq is not None:
            _integer(self, "executed_command_seq", self.executed_command_seq)
        if self.executed_command_t_s is not None:
            _real(self, "executed_command_t_s", self.executed_command_t_s)
        _boolean(self, "holding", self.holding)


_MAX_DECODED_IMAGE_BYTES = 64 * 1024 * 1024
"""Largest decoded camera image accepted (the codec's message limit)."""


@dataclass(frozen=True, eq=False)
class CameraImage:
    """One camera image (site → master), raw RGB or compressed PNG/JPEG.

    Use :meth:`raw` or :meth:`compress` to build one and :meth:`to_array` to read pixels.

    Attributes:
        seq, t_s: sequence number and site time of exposure, seconds.
        camera: camera name as in the scene file.
        encoding: ``"raw"`` (``pixels`` set) or ``"png"``/``"jpeg"`` (``data`` set).
        pixels: (H, W, 3) RGB or (H, W) grey uint8 when raw, else None.
        data: the compressed file bytes when encoded, else ``b""``.
    """

    kind: ClassVar[str] = "camera_image"
    version: ClassVar[int] = 1

    seq: int
    t_s: float
    camera: str
    encoding: Literal["raw", "png", "jpeg"]
    pixels: npt.NDArray[np.uint8] | None = None
    data: bytes = b""

    def __post_init__(self) -> None:
        _header(self)
        _text(self, "camera", self.camera)
        if not isinstance(self.data, bytes):
            raise _bad(self, "data", f"must be bytes, got {type(self.data).__name__}")
        if not isinstance(self.encoding, str):
            raise _bad(self, "encoding", f"must be one of raw, png, jpeg, got {self.encoding!r}")
        if self.encoding == "raw":
            if self.data:
                raise _bad(self, "data", "must be empty for a raw image")
            if self.pixels is None:
                raise _bad(self, "pixels", "is required for a raw image")
            img = _array(self, "pixels", self.pixels, (np.uint8,), ndim=None)
            if not (img.ndim == 2 or (img.ndim == 3 and img.shape[2] == 3)) or img.size == 0:
                raise _bad(self, "pixels", f"must be (H, W) or (H, W, 3), got {img.shape}")
        elif self.encoding in ("png", "jpeg"):
            if self.pixels is not None:
                raise _bad(self, "pixels", f"must be None for a {self.encoding} image")
            magic = _PNG_MAGIC if self.encoding == "png" else _JPEG_MAGIC
            if not self.data.startswith(magic):
                raise _bad(self, "data", f"is not a {self.encoding} file (bad magic bytes)")
        else:
            raise _bad(self, "encoding", f"{self.encoding!r} is not one of raw, png, jpeg")

    @staticmethod
    def raw(seq: int, t_s: float, camera: str, pixels: npt.ArrayLike) -> CameraImage:
        """An uncompressed image; ``pixels`` (H, W, 3) RGB or (H, W) uint8."""
        return CameraImage(seq, t_s, camera, "raw", pixels=np.asarray(pixels))

    @staticmethod
    def compress(
        seq: int,
        t_s: float,
        camera: str,
        pixels: npt.ArrayLike,
        *,
        encoding: Literal["png", "jpeg"] = "png",
        jpeg_quality: int = 90,
    ) -> CameraImage:
        """Compress (H, W, 3) RGB or (H, W) uint8 pixels with OpenCV."""
        import cv2

        img = np.ascontiguousarray(pixels, dtype=np.uint8)
        bgr = cv2.cvtColor(img, cv2.COLOR_RGB2BGR) if img.ndim == 3 else img
        params = [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality] if encoding == "jpeg" else []
        ok, buf = cv2.imencode(".png" if encoding == "png" else ".jpg", bgr, params)
        if not ok:
            raise MessageError(
                f"camera_image: OpenCV could not encode {img.shape} pixels as {encoding}",
                reason="bad_field",
                field="pixels",
            )
        return CameraImage(seq, t_s, camera, encoding, data=buf.tobytes())

    def to_array(self) -> npt.NDArray[np.uint8]:
        """The pixels, (H, W, 3) RGB or (H, W) grey uint8 (decoding PNG/JPEG if needed).

        Raises:
            MessageError: if the compressed bytes do not decode, or declare an image larger
                than 64 MiB decoded.
        """
        if self.pixels is not None:
            return self.pixels
        import cv2

        from teletwin.link.compression import image_header

        # What the file declares, before OpenCV allocates: a small PNG may say 40000 × 40000.
        h = image_header(self.data)  # its format is the encoding's: checked when built
        decoded = h.height_px * h.width_px * h.channels * max(1, h.bit_depth // 8)
        if decoded > _MAX_DECODED_IMAGE_BYTES:
            raise _bad(
                self,
                "data",
                f"declares {h.width_px}×{h.height_px}×{h.channels}, {decoded} bytes decoded; "
                f"at most {_MAX_DECODED_IMAGE_BYTES} are accepted",
            )
        img = cv2.imdecode(np.frombuffer(self.data, np.uint8), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise _bad(self, "data", f"does not decode as {self.encoding}")
        rgb = cv2.cvtColor(img, cv2.COLOR_BGR2RGB) if img.ndim == 3 else img
        return np.asarray(rgb, dtype=np.uint8)


@dataclass(frozen=True, eq=False)
class RgbdFrame:
    """One RGB-D frame (site → master), registered: ``rgb`` and ``depth`` share pixels.

    On the wire (version 2) the colour is a PNG or JPEG file and the depth a 16-bit PNG of
    0.1 mm steps (float32 up to 6.5535 m; 1 mm steps beyond, up to 65.535 m) or of the
    uint16 millimetres themselves: a decoded float32 depth is within 0.05 mm of the sent one
    (σ_z of the Kinect is ≥ 1.2 mm), invalid (0) stays 0; see
    :mod:`teletwin.link.compression`. Version 1 carried raw arrays.

    Attributes:
        seq, t_s: sequence number and site time of exposure, seconds.
        sensor: sensor name as in the scene file.
        rgb: (H, W, 3) uint8 RGB.
        depth: (H, W) float32 metres (at most 65.535) or uint16 millimetres along the optical
            axis; 0 = invalid.
        K: (3, 3) float64 pinhole intrinsics, pixels.
        T_world_sensor: pose of the sensor's optical frame (OpenCV axes) in the world.
        rgb_encoding: how ``rgb`` crosses the link: ``"png"`` (lossless, the default) or
            ``"jpeg"`` (quality 90, about half the bytes, lossy).
    """

    kind: ClassVar[str] = "rgbd_frame"
    version: ClassVar[int] = 2

    seq: int
    t_s: float
    sensor: str
    rgb: npt.NDArray[np.uint8]
    depth: npt.NDArray[np.float32] | npt.NDArray[np.uint16]
    K: npt.NDArray[np.float64]
    T_world_sensor: SE3
    rgb_encoding: Literal["png", "jpeg"] = "png"

    def __post_init__(self) -> None:
        _header(self)
        _text(self, "sensor", self.sensor)
        rgb = _array(self, "rgb", self.rgb, (np.uint8,), ndim=3)
        if rgb.shape[2] != 3 or rgb.size == 0:
            raise _bad(self, "rgb", f"must be (H, W, 3) with H, W > 0, got {rgb.shape}")
        depth = _array(self, "depth", self.depth, (np.float32, np.uint16), shape=rgb.shape[:2])
        if depth.dtype == np.float32 and not (
            bool(np.all(depth >= 0.0)) and depth.max() <= np.float32(_MAX_DEPTH_M)
        ):
            raise _bad(
                self, "depth", f"float32 depth must be in [0, {_MAX_DEPTH_M}] metres (0 = invalid)"
            )
        K = _array(self, "K", self.K, (np.float64,), shape=(3, 3))
        if not (K[0, 0] > 0 and K[1, 1] > 0 and K[2, 2] == 1.0):
            raise _bad(self, "K", "must have fx, fy > 0 and K[2, 2] == 1")
        _pose(self, "T_world_sensor", self.T_world_sensor)
        if not isinstance(self.rgb_encoding, str) or self.rgb_encoding not in ("png", "jpeg"):
            raise _bad(self, "rgb_encoding", f"{self.rgb_encoding!r} is not one of png, jpeg")

    def depth_m(self) -> npt.NDArray[np.float32]:
        """Depth as (H, W) float32 metres; 0 where invalid."""
        if self.depth.dtype == np.uint16:
            return self.depth.astype(np.float32) * np.float32(1e-3)
        return self.depth.astype(np.float32, copy=False)


@dataclass(frozen=True, eq=False)
class Command:
    """An operator command (master → site), valid until ``expires_s``.

    Attributes:
        seq: sequence number, >= 0, increasing per master.
        t_s: master time the command was issued, seconds.
        expires_s: time after which the site must not act on it, seconds, >= ``t_s``.
        T_world_ee_target: target end-effector pose in the world frame.
        gripper_target_m: target finger opening, m, >= 0.
        gripper_force_n: the most each finger may push to reach that opening, N, > 0.
        mode: ``"move"`` to track the target, ``"hold"`` to hold the current pose.
        session_id: the issuing master's session, an integer in [0, 2**63) it draws at
            start; a restarted master has a new one, and seq and ``t_s`` are compared only
            within one session (see :class:`~teletwin.link.guard.CommandGuard`). Version 2
            added it.
    """

    kind: ClassVar[str] = "command"
    version: ClassVar[int] = 2

    seq: int
    t_s: float
    expires_s: float
    T_world_ee_target: SE3
    gripper_target_m: float
    gripper_force_n: float = 10.0
    mode: Literal["move", "hold"] = "move"
    session_id: int = 0

    def __post_init__(self) -> None:
        _header(self)
        _integer(self, "session_id", self.session_id)
        _real(self, "expires_s", self.expires_s, minimum=self.t_s)
        _pose(self, "T_world_ee_target", self.T_world_ee_target)
        _real(self, "gripper_target_m", self.gripper_target_m, minimum=0.0)
        _real(self, "gripper_force_n", self.gripper_force_n, minimum=0.0)
        if not isinstance(self.mode, str) or self.mode not in ("move", "hold"):
            raise _bad(self, "mode", f"{self.mode!r} is not one of move, hold")


@dataclass(frozen=True, eq=False)
class Event(FrozenPickle):
    """A discrete site event (``"button.beep"``, ``"lever.down"``, ``"fan.on"``).

    Attributes:
        seq, t_s: sequence number and site time of the event, seconds.
        name: dotted event name, non-empty.
        data: scalar values by name.
    """

    kind: ClassVar[str] = "event"
    version: ClassVar[int] = 1

    seq: int
    t_s: float
    name: str
    data: Mapping[str, Scalar] = field(default_factory=dict)

    def __post_init__(self) -> None:
        _header(self)
        _text(self, "name", self.name)
        _scalars(self, "data", self.data)


Message = SiteState | CameraImage | RgbdFrame | Command | Event
"""Any link message."""


# --------------------------------------------------------------------------- validation
def _bad(msg: Any, name: str, what: str) -> MessageError:
    return MessageError(f"{msg.kind} field {name!r} {what}", reason="bad_field", field=name)


def _header(msg: Any) -> None:
    _integer(msg, "seq", msg.seq)
    _real(msg, "t_s", msg.t_s)


def _integer(msg: Any, name: str, value: Any) -> None:
    if type(value) is int and 0 <= value < _INT_LIMIT:  # the common case, already canonical
        return
    if (
        isinstance(value, bool)
        or not isinstance(value, int | np.integer)
        or not 0 <= value < _INT_LIMIT
    ):
        raise _bad(msg, name, f"must be an integer in [0, 2**63), got {value!r}")
    object.__setattr__(msg, name, int(value))


def _real(msg: Any, name: str, value: Any, *, minimum: float | None = None) -> None:
    if type(value) is float:  # the common case: nothing to convert
        v = value
    elif isinstance(value, bool) or not isinstance(value, int | np.integer | np.floating):
        raise _bad(msg, name, f"must be a real number, got {type(value).__name__}")
    else:
        v = float(value)
    if not math.isfinite(v):
        raise _bad(msg, name, f"must be finite, got {v!r}")
    if minimum is not None and v < minimum:
        raise _bad(msg, name, f"must be >= {minimum!r}, got {v!r}")
    object.__setattr__(msg, name, v)


def _boolean(msg: Any, name: str, value: Any) -> None:
    if not isinstance(value, bool | np.bool_):
        raise _bad(msg, name, f"must be a bool, got {type(value).__name__}")
    object.__setattr__(msg, name, bool(value))


def _text(msg: Any, name: str, value: Any) -> None:
    if not isinstance(value, str) or not value:
        raise _bad(msg, name, f"must be a non-empty string, got {value!r}")


def _pose(msg: Any, name: str, value: Any) -> None:
    if not isinstance(value, SE3) or value.batch_shape != ():
        raise _bad(msg, name, f"must be a single SE3 pose, got {value!r}")


def _array(
    msg: Any,
    name: str,
    value: Any,
    dtypes: tuple[type[np.generic], ...],
    *,
    ndim: int | None = None,
    shape: tuple[int, ...] | None = None,
) -> np.ndarray:
    if not isinstance(value, np.ndarray):
        # Lists and tuples are accepted for convenience, but only for float fields.
        if dtypes != (np.float64,):
            raise _bad(msg, name, f"must be a numpy array of {_names(dtypes)}")
        try:
            value = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError, OverflowError) as exc:
            raise _bad(msg, name, f"is not an array of numbers: {exc}") from exc
    if value.dtype.type not in dtypes:
        raise _bad(msg, name, f"must have dtype {_names(dtypes)}, got {value.dtype}")
    if ndim is not None and value.ndim != ndim:
        raise _bad(msg, name, f"must have {ndim} axes, got shape {value.shape}")
    if shape is not None and value.shape != shape:
        raise _bad(msg, name, f"must have shape {shape}, got {value.shape}")
    if value.dtype.kind == "f" and not (
        # A few numbers (joints, forces, a wrench) are checked faster in Python floats.
        all(map(math.isfinite, value.flat)) if value.size <= 16 else np.isfinite(value).all()
    ):
        raise _bad(msg, name, "has NaN or inf entries")
    if value.flags.writeable:
        value = value.copy()
        value.flags.writeable = False
    object.__setattr__(msg, name, value)
    return value


def _scalars(msg: Any, name: str, value: Any) -> None:
    if not isinstance(value, Mapping):
        raise _bad(msg, name, f"must be a mapping of name -> scalar, got {type(value).__name__}")
    out: dict[str, Scalar] = {}
    for key, v in value.items():
        if not isinstance(key, str) or not key:
            raise _bad(msg, name, f"has a key {key!r} that is not a non-empty string")
        if isinstance(v, float) and not math.isfinite(v):
            raise _bad(msg, name, f"[{key!r}] must be finite, got {v!r}")
        if not isinstance(v, bool | int | float | str):
            raise _bad(msg, name, f"[{key!r}] must be bool, int, float or str, got {v!r}")
        out[key] = v
    object.__setattr__(msg, name, MappingProxyType(out))


def _names(dtypes: tuple[type[np.generic], ...]) -> str:
    return " or ".join(np.dtype(d).name for d in dtypes)
