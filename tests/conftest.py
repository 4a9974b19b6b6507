"""Shared test helpers."""

from collections.abc import Callable, Sequence
from typing import Any

import pytest

from teletwin.scene import Scene, parse_scene

SceneFactory = Callable[..., Scene]


def one_camera_scene(
    objects: dict[str, Any],
    *,
    camera_at: Sequence[float],
    look_at: Sequence[float],
    f_px: float = 525.0,
) -> Scene:
    """A scene of ``objects`` seen by one 640×480 camera ``c`` at ``camera_at``."""
    intrinsics = {"fx": f_px, "fy": f_px, "cx": 319.5, "cy": 239.5, "width": 640, "height": 480}
    camera = {"intrinsics": intrinsics, "position": list(camera_at), "look_at": list(look_at)}
    return parse_scene({"objects": objects, "cameras": {"c": camera}})


@pytest.fixture
def make_scene() -> SceneFactory:
    """``make_scene(objects, camera_at=…, look_at=…, f_px=…)`` → a one-camera scene."""
    return one_camera_scene
