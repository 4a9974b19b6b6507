"""Shared test helpers."""

from collections.abc import Callable, Sequence
from pathlib import Path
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


# Modules whose every test is slow (a real Chromium): marked here rather than in the file.
# Slow tests elsewhere carry @pytest.mark.slow themselves.
SLOW_MODULES = frozenset({"console/test_browser.py"})


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Mark the tests of :data:`SLOW_MODULES` ``slow``."""
    here = Path(__file__).parent
    for item in items:
        rel = item.path.relative_to(here) if item.path.is_relative_to(here) else item.path
        if rel.as_posix() in SLOW_MODULES:
            item.add_marker(pytest.mark.slow)
