"""Rigid transforms as frozen values: ``T_a_b`` maps coordinates in frame b to frame a.

The parameter is ``wxyz_xyz`` of shape ``(..., 7)`` (rotation quaternion, then
translation in metres); leading axes are batch axes and broadcast.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import overload

import numpy as np
import numpy.typing as npt

from teletwin.errors import GeometryError
from teletwin.geometry.so3 import SO3, unit_quaternions, unit_wxyz

__all__ = ["SE3"]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class SE3:
    """A rigid transform (or batch) ``p_a = T_a_b @ p_b``.

    Attributes:
        wxyz_xyz: (..., 7) float64, read-only: unit quaternion then translation, metres.
    """

    wxyz_xyz: FloatArray

    def __post_init__(self) -> None:
        v = np.asarray(self.wxyz_xyz, dtype=np.float64)
        if v.ndim < 1 or v.shape[-1] != 7:
            raise GeometryError(f"SE3 needs a (..., 7) wxyz_xyz array, got shape {v.shape}")
        if v.shape == (7,):  # one pose, the common case: Python floats are faster
            values = v.tolist()
            if not all(map(math.isfinite, values)):
                raise GeometryError("SE3 has NaN or inf entries")
            out = np.array((*unit_wxyz(*values[:4]), *values[4:]))
        else:
            if not np.isfinite(v).all():
                raise GeometryError("SE3 has NaN or inf entries")
            out = np.concatenate([unit_quaternions(v[..., :4]), v[..., 4:]], axis=-1)
        out.flags.writeable = False
        object.__setattr__(self, "wxyz_xyz", out)

    # ----------------------------------------------------------------- constructors
    @staticmethod
    def from_checked_unit(wxyz_xyz: FloatArray) -> SE3:
        """One pose from a read-only (7,) float64 array the caller has checked: finite, its
        quaternion unit to rounding (within a few ulps, as an ``SE3`` holds it). Kept
        as given — not copied, not normalised again — for a decoder on a 1 kHz path that
        has made those checks on the bytes (:mod:`teletwin.link.fixed_wire`); anything
        else goes through ``SE3(...)``.

        Raises:
            GeometryError: not a read-only (7,) float64 array (the values are not checked).
        """
        if (
            not isinstance(wxyz_xyz, np.ndarray)
            or wxyz_xyz.shape != (7,)
            or wxyz_xyz.dtype != np.float64
            or wxyz_xyz.flags.writeable
        ):
            raise GeometryError(
                "SE3.from_checked_unit needs a read-only (7,) float64 array; use SE3(...) "
                "for any other pose"
            )
        pose = object.__new__(SE3)
        object.__setattr__(pose, "wxyz_xyz", wxyz_xyz)
        return pose

    @staticmethod
    def identity(batch_shape: tuple[int, ...] = ()) -> SE3:
        return SE3.from_rotation_and_translation(
            SO3.identity(batch_shape), np.zeros((*batch_shape, 3))
        )

    @staticmethod
    def from_rotation_and_translation(rotation: SO3, translation: npt.ArrayLike) -> SE3:
        t = np.asarray(translation, dtype=np.float64)
        if t.shape[-1:] != (3,):
            raise GeometryError(f"translation must be (..., 3), got shape {t.shape}")
        q, t = _broadcast_pair(rotation.wxyz, t)
        return SE3(np.concatenate([q, t], axis=-1))

    @staticmethod
    def from_translation(translation: npt.ArrayLike) -> SE3:
        t = np.asarray(translation, dtype=np.float64)
        return SE3.from_rotation_and_translation(SO3.identity(t.shape[:-1]), t)

    @staticmethod
    def from_rotation(rotation: SO3) -> SE3:
        return SE3.from_rotation_and_translation(rotation, np.zeros((*rotation.batch_shape, 3)))

    @staticmethod
    def from_matrix(matrix: npt.ArrayLike) -> SE3:
        m = np.asarray(matrix, dtype=np.float64)
        if m.shape[-2:] != (4, 4):
            raise GeometryError(f"SE3.from_matrix needs (..., 4, 4), got shape {m.shape}")
        return SE3.from_rotation_and_translation(SO3.from_matrix(m[..., :3, :3]), m[..., :3, 3])

    # ----------------------------------------------------------------- accessors
    @property
    def batch_shape(self) -> tuple[int, ...]:
        return self.wxyz_xyz.shape[:-1]

    def rotation(self) -> SO3:
        return SO3(self.wxyz_xyz[..., :4])

    def translation(self) -> FloatArray:
        return self.wxyz_xyz[..., 4:]

    def as_matrix(self) -> FloatArray:
        m = np.zeros((*self.batch_shape, 4, 4))
        m[..., :3, :3] = self.rotation().as_matrix()
        m[..., :3, 3] = self.translation()
        m[..., 3, 3] = 1.0
        return m

    # ----------------------------------------------------------------- algebra
    def inverse(self) -> SE3:
        r_inv = self.rotation().inverse()
        return SE3.from_rotation_and_translation(r_inv, -r_inv.apply(self.translation()))

    def multiply(self, other: SE3) -> SE3:
        r = self.rotation()
        return SE3.from_rotation_and_translation(
            r @ other.rotation(), r.apply(other.translation()) + self.translation()
        )

    def apply(self, points: npt.ArrayLike) -> FloatArray:
        """Transform points (..., 3); batch axes broadcast."""
        p = np.asarray(points, dtype=np.float64)
        return self.rotation().apply(p) + self.translation()

    @overload
    def __matmul__(self, other: SE3) -> SE3: ...
    @overload
    def __matmul__(self, other: np.ndarray) -> FloatArray: ...
    def __matmul__(self, other: SE3 | np.ndarray) -> SE3 | FloatArray:
        if isinstance(other, SE3):
            return self.multiply(other)
        return self.apply(other)

    def __repr__(self) -> str:
        return f"SE3(wxyz_xyz={np.round(self.wxyz_xyz, 6).tolist()})"


def _broadcast_pair(q: FloatArray, t: FloatArray) -> tuple[FloatArray, FloatArray]:
    shape = np.broadcast_shapes(q.shape[:-1], t.shape[:-1])
    return np.broadcast_to(q, (*shape, 4)), np.broadcast_to(t, (*shape, 3))
