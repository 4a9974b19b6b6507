"""Poses and frames: frozen SO3/SE3 values (``T_a_b`` maps frame b to frame a)."""

from teletwin.geometry.se3 import SE3
from teletwin.geometry.so3 import SO3

__all__ = ["SE3", "SO3"]
