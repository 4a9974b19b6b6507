"""Named, uncertain parameters of the design data.

Every number that can be wrong in design data is addressable as ``<object>.<local>``, where
``<local>`` is one of the names below for the object's kind (``lever.position.x``,
``lever.yaw``, ``ball.radius``). Lengths are metres, angles radians.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass
from typing import Literal

from teletwin.errors import SceneError

__all__ = [
    "DEFAULT_SIGMA",
    "LOCAL_PARAMETERS",
    "Kind",
    "Parameter",
    "closest_names",
    "is_angle",
    "is_dimension",
    "split_name",
]

Kind = Literal["box", "cylinder", "sphere", "lever", "button", "fan", "mesh"]

_POSITION = ("position.x", "position.y", "position.z")
_RPY = ("roll", "pitch", "yaw")
_SIZE = ("size.x", "size.y", "size.z")

LOCAL_PARAMETERS: dict[str, tuple[str, ...]] = {
    "box": (*_POSITION, *_RPY, *_SIZE),
    "cylinder": (*_POSITION, *_RPY, "radius", "length"),
    "sphere": (*_POSITION, "radius"),
    # base box (size), hinged handle (length, radius)
    "lever": (*_POSITION, *_RPY, *_SIZE, "length", "radius"),
    # position in the parent box's frame; the face fixes the orientation
    "button": (*_POSITION, "radius", "length"),
    # housing box (size), rotor (radius)
    "fan": (*_POSITION, *_RPY, *_SIZE, "radius"),
    # a solid given by its triangles (teletwin.scene.mesh_shape); only its pose is a parameter
    "mesh": (*_POSITION, *_RPY),
}

# Prior sigma when the scene file gives none: design data is good to about a centimetre,
# a few degrees, and a few millimetres of size.
DEFAULT_SIGMA: dict[str, float] = {
    **dict.fromkeys(_POSITION, 0.02),
    **dict.fromkeys(_RPY, 0.05),
    **dict.fromkeys(_SIZE, 0.005),
    "radius": 0.005,
    "length": 0.005,
}


def is_angle(local: str) -> bool:
    return local in _RPY


def is_dimension(local: str) -> bool:
    """A size, radius or length: a value that must stay > 0 m."""
    return local in (*_SIZE, "radius", "length")


@dataclass(frozen=True)
class Parameter:
    """A named design value: ``nominal`` (m or rad) and its prior ``sigma`` (same unit)."""

    name: str
    nominal: float
    sigma: float

    @property
    def unit(self) -> str:
        # The last component: ``lever.yaw``, ``camera.left.yaw`` and ``robot.base.yaw`` are angles.
        return "rad" if is_angle(self.name.rpartition(".")[2]) else "m"


def split_name(name: str) -> tuple[str, str]:
    """``"lever.position.x"`` → ``("lever", "position.x")``."""
    obj, _, local = name.partition(".")
    if not obj or not local:
        raise SceneError(f"parameter name {name!r} must look like <object>.<parameter>")
    return obj, local


def closest_names(name: str, valid: list[str], n: int = 5) -> list[str]:
    """The valid names nearest to ``name``, for error messages."""
    return difflib.get_close_matches(name, valid, n=n, cutoff=0.4) or sorted(valid)[:n]
