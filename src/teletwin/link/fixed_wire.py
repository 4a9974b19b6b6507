"""The fixed binary layout of the two messages sent every tick: site states and commands.

A :class:`~teletwin.link.messages.SiteState` goes out at 1 kHz and a
:class:`~teletwin.link.messages.Command` at 100 Hz; their decoding runs in the receiving
loop, between two sleeps, where a cold core makes every line of Python dearer. So these
two travel as a tag and version byte and then numbers at fixed offsets, read with one
precompiled :class:`struct.Struct` (and, for a state's arrays, read-only NumPy views of the
received bytes) instead of a msgpack map; every other kind stays a map
(:mod:`teletwin.link.codec`). Little-endian, offsets in bytes::

    Command, 107 bytes: "<BBBQQ11d"
      0  tag b"C"  1 version (2)  2 mode (0 move, 1 hold)  3 seq  11 session_id
      19 t_s, expires_s, T_world_ee_target (wxyz_xyz, 7), gripper_target_m, gripper_force_n

    SiteState, 168 + 16 n + L bytes: "<BBBBIQQ", then 18 + 2 n doubles, then L bytes
      0  tag b"S"  1 version (1)
      2  flags: bit 0 holding, bit 1 executed_command_seq present,
                bit 2 executed_command_t_s present; the other bits 0
      3  n (joints, <= 255)  4 L  8 seq  16 executed_command_seq (0 when absent)
      24 t_s, executed_command_t_s (0.0 when absent), T_world_ee (wxyz_xyz, 7),
         gripper_opening_m, finger_force_n (2), wrist_wrench_n_nm (6), q_rad (n),
         qd_rad_per_s (n)
      168 + 16 n  task_state: a msgpack map of name -> bool, int, float or str

No msgpack map starts with ``C`` (0x43) or ``S`` (0x53), so the first byte tells the two
layouts apart. :func:`decode_fixed` makes every check the message's constructor makes (and,
as for a map, a quaternion norm within 1e-6 of 1), each raising a
:class:`~teletwin.errors.MessageError` that names the field; a length other than the one the
header declares is ``bad_size`` (truncated or with bytes appended). Then it assembles the
message from the checked values without running the checks a second time. A pose whose
quaternion is unit to rounding (what a sender's :class:`~teletwin.geometry.SE3` sends) is
kept as sent, a read-only view like the arrays; one off by more (up to 1e-6) is normalised
by ``SE3``.
"""

from __future__ import annotations

import math
import struct
import sys
from collections.abc import Sequence
from types import MappingProxyType
from typing import Any

import msgpack
import numpy as np

from teletwin.errors import GeometryError, MessageError
from teletwin.geometry import SE3
from teletwin.link.messages import Command, SiteState

__all__ = ["FIXED_TAGS", "decode_fixed", "encode_command", "encode_state"]

COMMAND_TAG = 0x43  # b"C"
STATE_TAG = 0x53  # b"S"
FIXED_TAGS = {COMMAND_TAG: Command, STATE_TAG: SiteState}
"""First byte of a fixed-layout message → its class."""

_COMMAND = struct.Struct("<BBBQQ11d")
_STATE_HEAD = struct.Struct("<BBBBIQQ")
_STATE_FLOATS = 18  # doubles before the joints
_STATE_FIXED_BYTES = _STATE_HEAD.size + 8 * _STATE_FLOATS
_STATE_POSE_OFFSET = _STATE_HEAD.size + 8 * 2
_COMMAND_POSE_OFFSET = 3 + 8 * 2 + 8 * 2
_HOLDING, _HAS_EXEC_SEQ, _HAS_EXEC_T = 1, 2, 4
_MAX_JOINTS = 255
_INT_LIMIT = 2**63  # seq and ids, as the messages' own rule
_QUATERNION_NORM_TOL = 1e-6
_UNIT_TO_ROUNDING = 8 * sys.float_info.epsilon
"""A norm this close to 1 is what dividing by the norm gives (within a few ulp)."""
_MODES = ("move", "hold")
_FLOAT64 = np.dtype("<f8")


# --------------------------------------------------------------------------- encode
def encode_command(msg: Command) -> bytes:
    """A command's 107 bytes."""
    return _COMMAND.pack(
        COMMAND_TAG,
        Command.version,
        _MODES.index(msg.mode),
        msg.seq,
        msg.session_id,
        msg.t_s,
        msg.expires_s,
        *msg.T_world_ee_target.wxyz_xyz.tolist(),
        msg.gripper_target_m,
        msg.gripper_force_n,
    )


def encode_state(msg: SiteState) -> bytes:
    """A state's 168 + 16 n + L bytes.

    Raises:
        MessageError: if it has more than 255 joints (the layout's bound).
    """
    n = msg.q_rad.shape[0]
    if n > _MAX_JOINTS:
        raise MessageError(
            f"encode: site_state field 'q_rad' has {n} joints; the wire carries at most "
            f"{_MAX_JOINTS}",
            reason="bad_field",
            field="q_rad",
        )
    seq, t_s = msg.executed_command_seq, msg.executed_command_t_s
    flags = (
        (_HOLDING if msg.holding else 0)
        | (0 if seq is None else _HAS_EXEC_SEQ)
        | (0 if t_s is None else _HAS_EXEC_T)
    )
    task = msgpack.packb(dict(msg.task_state), use_bin_type=True)
    assert isinstance(task, bytes)  # packb returns bytes unless given an autoreset Packer
    head = _STATE_HEAD.pack(STATE_TAG, SiteState.version, flags, n, len(task), msg.seq, seq or 0)
    floats = struct.pack(
        f"<{_STATE_FLOATS + 2 * n}d",
        msg.t_s,
        0.0 if t_s is None else t_s,
        *msg.T_world_ee.wxyz_xyz.tolist(),
        msg.gripper_opening_m,
        *msg.finger_force_n.tolist(),
        *msg.wrist_wrench_n_nm.tolist(),
        *msg.q_rad.tolist(),
        *msg.qd_rad_per_s.tolist(),
    )
    return head + floats + task


# --------------------------------------------------------------------------- decode
def decode_fixed(data: bytes | bytearray | memoryview) -> Command | SiteState:
    """Decode and validate a message whose first byte is one of :data:`FIXED_TAGS`.

    Raises:
        MessageError: ``bad_version``, ``bad_size`` (not the length the header declares) or
            ``bad_field`` with the field named.
    """
    if type(data) is not bytes:
        data = bytes(data)  # the arrays are views of it: they must not see later writes
    if data[0] == COMMAND_TAG:
        return _decode_command(data)
    return _decode_state(data)


def _decode_command(data: bytes) -> Command:
    _check_version(data, Command)
    if len(data) != _COMMAND.size:
        raise _bad_size(Command, len(data), _COMMAND.size)
    _, _, mode, seq, session_id, *floats = _COMMAND.unpack(data)
    if not math.isfinite(sum(floats)):  # one NaN or inf makes the sum so: find which
        _check_finite(Command, floats, _COMMAND_SPANS)
    t_s, expires_s, w, x, y, z, _, _, _, gripper_m, force_n = floats
    if mode >= len(_MODES):
        raise _bad(Command, "mode", f"code {mode} is not one of 0 (move), 1 (hold)")
    _check_integer(Command, "seq", seq)
    _check_integer(Command, "session_id", session_id)
    if expires_s < t_s:
        raise _bad(Command, "expires_s", f"must be >= {t_s!r}, got {expires_s!r}")
    wxyz_xyz = np.frombuffer(data, _FLOAT64, 7, _COMMAND_POSE_OFFSET)
    pose = _pose(Command, "T_world_ee_target", wxyz_xyz, w, x, y, z)
    if gripper_m < 0.0:
        raise _bad(Command, "gripper_target_m", f"must be >= 0.0, got {gripper_m!r}")
    if force_n < 0.0:
        raise _bad(Command, "gripper_force_n", f"must be >= 0.0, got {force_n!r}")
    return _assemble(
        Command,
        seq=seq,
        t_s=t_s,
        expires_s=expires_s,
        T_world_ee_target=pose,
        gripper_target_m=gripper_m,
        gripper_force_n=force_n,
        mode=_MODES[mode],
        session_id=session_id,
    )


def _decode_state(data: bytes) -> SiteState:
    # (Written flat, few calls: this runs at 1 kHz on a core gone cold in the loop's sleep.)
    if len(data) < 2 or data[1] != SiteState.version:
        _check_version(data, SiteState)
    if len(data) < _STATE_FIXED_BYTES:
        raise MessageError(
            f"decode: site_state of {len(data)} bytes is truncated; at least "
            f"{_STATE_FIXED_BYTES} (no joints, no task state)",
            reason="bad_size",
        )
    _, _, flags, n, task_len, seq, exec_seq = _STATE_HEAD.unpack_from(data)
    n_floats = _STATE_FLOATS + 2 * n
    expected = _STATE_HEAD.size + 8 * n_floats + task_len
    if len(data) != expected:
        raise _bad_size(SiteState, len(data), expected)
    # The numbers as Python floats for the checks, and as one read-only NumPy view of the
    # received bytes, whose slices are the arrays: few NumPy calls, each dear on a cold core.
    floats = struct.unpack_from(f"<{n_floats}d", data, _STATE_HEAD.size)
    if not math.isfinite(sum(floats)):
        _check_finite(SiteState, floats, _state_spans(n))
    t_s, exec_t_s, w, x, y, z, _, _, _, opening_m = floats[:10]
    if flags & ~(_HOLDING | _HAS_EXEC_SEQ | _HAS_EXEC_T):
        raise _bad(SiteState, "flags", f"has unknown bits set: {flags:#04x}; valid: 0x00-0x07")
    if seq >= _INT_LIMIT:
        _check_integer(SiteState, "seq", seq)
    if flags & _HAS_EXEC_SEQ:
        _check_integer(SiteState, "executed_command_seq", exec_seq)
    elif exec_seq != 0:
        raise _bad(SiteState, "executed_command_seq", "must be 0 when flagged absent")
    if not flags & _HAS_EXEC_T and exec_t_s != 0.0:
        raise _bad(SiteState, "executed_command_t_s", "must be 0.0 when flagged absent")
    block = np.frombuffer(data, _FLOAT64, n_floats, _STATE_HEAD.size)
    pose = _pose(SiteState, "T_world_ee", block[2:9], w, x, y, z)
    if opening_m < 0.0:
        raise _bad(SiteState, "gripper_opening_m", f"must be >= 0.0, got {opening_m!r}")
    end = _STATE_FLOATS + n
    msg = object.__new__(SiteState)  # every field checked above, as in _assemble
    msg.__dict__.update(
        seq=seq,
        t_s=t_s,
        q_rad=block[_STATE_FLOATS:end],
        qd_rad_per_s=block[end:],
        T_world_ee=pose,
        gripper_opening_m=opening_m,
        finger_force_n=block[10:12],
        wrist_wrench_n_nm=block[12:18],
        task_state=_task_state(data, expected - task_len),
        executed_command_seq=exec_seq if flags & _HAS_EXEC_SEQ else None,
        executed_command_t_s=exec_t_s if flags & _HAS_EXEC_T else None,
        holding=bool(flags & _HOLDING),
    )
    return msg


def _task_state(data: bytes, offset: int) -> MappingProxyType[str, Any]:
    try:
        value = msgpack.unpackb(data[offset:], raw=False, strict_map_key=True)
    except (ValueError, TypeError, OverflowError, msgpack.UnpackException) as exc:
        raise _bad(SiteState, "task_state", f"is not a msgpack map ({exc})") from exc
    if type(value) is not dict:
        raise _bad(SiteState, "task_state", f"must be a map of name -> scalar, got {value!r}")
    for key, v in value.items():
        if type(key) is not str or not key:
            raise _bad(SiteState, "task_state", f"has a key {key!r} that is not a non-empty string")
        t = type(v)
        if t is float:
            if not math.isfinite(v):
                raise _bad(SiteState, "task_state", f"[{key!r}] must be finite, got {v!r}")
        elif t is not bool and t is not int and t is not str:
            raise _bad(
                SiteState, "task_state", f"[{key!r}] must be bool, int, float or str, got {v!r}"
            )
    return MappingProxyType(value)


# --------------------------------------------------------------------------- checks
_COMMAND_SPANS = (
    ("t_s", 0, 1),
    ("expires_s", 1, 2),
    ("T_world_ee_target", 2, 9),
    ("gripper_target_m", 9, 10),
    ("gripper_force_n", 10, 11),
)


def _state_spans(n: int) -> tuple[tuple[str, int, int], ...]:
    end = _STATE_FLOATS + n
    return (
        ("t_s", 0, 1),
        ("executed_command_t_s", 1, 2),
        ("T_world_ee", 2, 9),
        ("gripper_opening_m", 9, 10),
        ("finger_force_n", 10, 12),
        ("wrist_wrench_n_nm", 12, 18),
        ("q_rad", _STATE_FLOATS, end),
        ("qd_rad_per_s", end, end + n),
    )


def _check_finite(
    cls: type, floats: Sequence[float], spans: tuple[tuple[str, int, int], ...]
) -> None:
    """Name the first field with a NaN or inf; return if none (the sum overflowed)."""
    for name, start, stop in spans:
        if not all(map(math.isfinite, floats[start:stop])):
            raise _bad(cls, name, "has NaN or inf entries")


def _check_version(data: bytes, cls: type[Command] | type[SiteState]) -> None:
    version = data[1] if len(data) > 1 else None
    if version != cls.version:
        raise MessageError(
            f"decode: {cls.kind} version {version!r} is not supported; valid: {cls.version}",
            reason="bad_version",
            field="version",
        )


def _check_integer(cls: type, name: str, value: int) -> None:
    if value >= _INT_LIMIT:
        raise _bad(cls, name, f"must be an integer in [0, 2**63), got {value!r}")


def _pose(
    cls: type, name: str, wxyz_xyz: np.ndarray, w: float, x: float, y: float, z: float
) -> SE3:
    """The pose whose ``wxyz_xyz`` (a read-only view of the received bytes) is already known
    to be finite; ``w, x, y, z``: its quaternion as Python floats."""
    # A sender sends unit quaternions; anything far off is corruption, not rounding.
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    if abs(norm - 1.0) > _QUATERNION_NORM_TOL:
        raise _bad(cls, name, f"quaternion norm is {norm!r}; must be 1 within 1e-06")
    if abs(norm - 1.0) > _UNIT_TO_ROUNDING:
        try:  # SE3 normalises it, as it would any pose given to it
            return SE3(wxyz_xyz)
        except GeometryError as exc:
            raise _bad(cls, name, f"is not a valid pose: {exc}") from exc
    # What a sender's SE3 sent: unit to rounding already, kept as sent (a read-only view of
    # the bytes), what SE3's own normalising would give to within an ulp or two.
    return SE3.from_checked_unit(wxyz_xyz)


def _assemble(cls: type[Any], **values: Any) -> Any:
    """``cls`` with ``values``, checked above as its constructor checks them (the tests
    hold the two to the same verdicts), without running those checks again."""
    msg = object.__new__(cls)
    msg.__dict__.update(values)
    return msg


def _bad(cls: Any, name: str, what: str) -> MessageError:
    return MessageError(f"decode: {cls.kind} field {name!r} {what}", reason="bad_field", field=name)


def _bad_size(cls: Any, got: int, expected: int) -> MessageError:
    what = "truncated" if got < expected else "too long"
    return MessageError(
        f"decode: {cls.kind} of {got} bytes is {what}; its header declares {expected}",
        reason="bad_size",
    )
