"""Seeded variants of the ``unknown-object`` world: which irregular solid, where, what colour.

The built-in world (``builtin/worlds/unknown-object.yaml``) holds one unmodelled mug. A seed
picks instead one of the shapes of :mod:`teletwin.scene.meshes` (``seed % 3``: mug, bottle,
bracket, so any three consecutive seeds cover all three), its dimensions within the ranges
below, a place on the table within the arm's reach and 0.75–0.95 m from the RGB-D sensor, a
yaw, and a saturated colour away from the chroma key's blue and the known box's.
"""

from __future__ import annotations

import colorsys

import numpy as np

from teletwin.errors import SceneError
from teletwin.scene.meshes import procedural_mesh
from teletwin.scene.model import SceneObject
from teletwin.scene.params import DEFAULT_SIGMA, LOCAL_PARAMETERS
from teletwin.scene.world import World, load_world

__all__ = ["UNKNOWN_OBJECT_SHAPES", "unknown_object_world"]

UNKNOWN_OBJECT_SHAPES = ("mug", "bottle", "bracket")
_TABLE_TOP_Z_M = 0.40
_X_RANGE_M = (0.50, 0.60)
_Y_RANGE_M = (0.00, 0.10)
_BLUE_HUE = 2.0 / 3.0
_HUE_GAP = 0.10  # stay this far (of the hue circle) from blue


def _dimensions(shape: str, rng: np.random.Generator) -> dict[str, float]:
    u = rng.uniform
    if shape == "mug":  # fits the 0.10 m gripper opening with a centimetre to spare
        h = u(0.085, 0.10)
        return {
            "radius": u(0.030, 0.036), "height": h, "wall": u(0.004, 0.006),
            "handle_low": u(0.22, 0.28) * h, "handle_high": u(0.72, 0.78) * h,
        }  # fmt: skip
    if shape == "bottle":
        return {
            "radius": u(0.028, 0.034), "body_height": u(0.10, 0.12),
            "shoulder_height": u(0.03, 0.04), "neck_radius": u(0.011, 0.014),
            "height": u(0.19, 0.22),
        }  # fmt: skip
    return {
        "length": u(0.09, 0.11), "height": u(0.06, 0.08), "width": u(0.035, 0.045),
        "thickness": u(0.005, 0.008), "hole_radius": u(0.006, 0.009),
    }  # fmt: skip


def _colour(rng: np.random.Generator) -> tuple[float, float, float, float]:
    while True:
        hue = float(rng.uniform())
        if min(abs(hue - _BLUE_HUE), 1.0 - abs(hue - _BLUE_HUE)) > _HUE_GAP:
            break
    r, g, b = colorsys.hsv_to_rgb(hue, float(rng.uniform(0.55, 0.9)), float(rng.uniform(0.6, 0.95)))
    return (r, g, b, 1.0)


def unknown_object_world(seed: int, *, base: World | None = None) -> World:
    """The ``unknown-object`` world with a seeded unmodelled object (named by its shape).

    Args:
        seed: ≥ 0; the same seed gives the same world.
        base: the world whose unmodelled objects are replaced (default the built-in one).

    Raises:
        SceneError: a negative seed.
    """
    if seed < 0:
        raise SceneError(f"unknown_object_world: seed must be ≥ 0, got {seed}")
    base = base or load_world("unknown-object")
    rng = np.random.default_rng(seed)
    shape = UNKNOWN_OBJECT_SHAPES[seed % len(UNKNOWN_OBJECT_SHAPES)]
    mesh = procedural_mesh(shape, _dimensions(shape, rng))
    values = {
        "position.x": float(rng.uniform(*_X_RANGE_M)),
        "position.y": float(rng.uniform(*_Y_RANGE_M)),
        "position.z": _TABLE_TOP_Z_M,
        "roll": 0.0,
        "pitch": 0.0,
        "yaw": float(rng.uniform(-np.pi, np.pi)),
    }
    mass_kg = {"mug": 0.25, "bottle": 0.3, "bracket": 0.15}[shape]
    obj = SceneObject(
        name=shape, kind="mesh", values=values,
        sigma={k: DEFAULT_SIGMA[k] for k in LOCAL_PARAMETERS["mesh"]}, rgba=_colour(rng),
        mass_kg=mass_kg, friction=0.8, stiffness_n_per_m=3000.0, fixed=False, mesh=mesh,
    )  # fmt: skip
    return World(
        scene=base.scene,
        errors=base.errors,
        source=f"{base.source} (seed {seed}: {shape})",
        unmodelled={shape: obj},
    )
