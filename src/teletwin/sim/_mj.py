"""The one place teletwin imports MuJoCo.

MuJoCo picks its GL backend when it is first imported, so ``MUJOCO_GL`` defaults to ``egl``
(offscreen, no display) here unless the user set it. The module is re-exported as ``Any``
because MuJoCo's compiled bindings carry no type information pyright can read.
"""

import os
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco as _mujoco

mujoco: Any = _mujoco
MjModel = Any
"""Type of ``mujoco.MjModel`` (untyped bindings)."""
MjData = Any
"""Type of ``mujoco.MjData`` (untyped bindings)."""

__all__ = ["MjData", "MjModel", "mujoco"]
