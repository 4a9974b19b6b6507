"""Worlds: a scene plus the hidden errors of the real site.

A world file (YAML)::

    scene: smoke-lever            # a built-in name or a path (relative to this file)
    errors:                       # parameter → true deviation from nominal (m or rad)
      lever.position.x: 0.045
      lever.yaw: 0.0524

The simulator builds :meth:`World.true_scene`; the master only ever gets :attr:`World.scene`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from types import MappingProxyType
from typing import Any

from teletwin.errors import SceneError
from teletwin.pickling import FrozenPickle
from teletwin.scene.fields import check_keys, number, shown
from teletwin.scene.loader import builtin_scene_names, load_scene, read_yaml
from teletwin.scene.model import Scene
from teletwin.scene.params import is_dimension, split_name

__all__ = ["World", "load_world", "parse_world"]


@dataclass(frozen=True)
class World(FrozenPickle):
    """A scene (design data) and the true deviations of the real site from it."""

    scene: Scene
    errors: Mapping[str, float]
    source: str = "<memory>"

    def __post_init__(self) -> None:
        for name, error in self.errors.items():
            self.scene.check_parameter(name, where=f"{self.source}: errors")
            true = self.scene.value(name) + error
            if is_dimension(split_name(name)[1]) and not true > 0:
                raise SceneError(
                    f"{self.source}: errors.{name}: {error:g} m makes it {true:g} m "
                    f"(nominal {self.scene.value(name):g} m); a size must stay > 0 m"
                )
        object.__setattr__(self, "errors", MappingProxyType(dict(self.errors)))
        self.true_scene()  # every other invariant of the real site, checked once here

    def true_scene(self) -> Scene:
        """The scene as the real site is: nominal values plus the errors."""
        return self.scene.with_offsets(self.errors, where=f"{self.source}: errors")

    def true_value(self, name: str) -> float:
        return self.scene.value(name) + self.errors.get(name, 0.0)


def _default_world_path(scene_name: str) -> Path | None:
    p = resources.files("teletwin.scene") / "builtin" / "worlds" / f"{scene_name}.yaml"
    return Path(str(p)) if p.is_file() else None


def parse_world(data: Mapping[str, Any], *, source: str, base_dir: Path | None = None) -> World:
    check_keys(data, {"scene", "errors", "description"}, f"{source}: top level")
    ref = data.get("scene")
    if not isinstance(ref, str):
        raise SceneError(f"{source}: scene: required, a built-in name or a path")
    if ref not in builtin_scene_names() and base_dir is not None and not Path(ref).is_absolute():
        candidate = base_dir / ref
        ref = str(candidate) if candidate.is_file() else ref
    scene = load_scene(ref)
    errors_raw = data.get("errors", {}) or {}
    if not isinstance(errors_raw, Mapping):
        raise SceneError(f"{source}: errors: must map parameter names to deviations")
    errors: dict[str, float] = {}
    for k, v in errors_raw.items():
        if not isinstance(k, str):
            raise SceneError(f"{source}: errors: key {shown(k)} must be a parameter name")
        errors[k] = number(v, f"{source}: errors.{k} (m or rad)")
    return World(scene=scene, errors=errors, source=source)


def load_world(name_or_path: str | Path) -> World:
    """A world file, or a built-in scene name meaning its default world.

    Raises:
        SceneError: the file is malformed or names unknown parameters.
    """
    text = str(name_or_path)
    if text in builtin_scene_names():
        path = _default_world_path(text)
        if path is None:
            return World(scene=load_scene(text), errors={}, source=f"builtin:{text}")
        return parse_world(read_yaml(path), source=str(path))
    path = Path(text)
    if not path.is_file():
        raise SceneError(
            f"world {text!r} is neither a built-in scene {builtin_scene_names()} nor a file"
        )
    return parse_world(read_yaml(path), source=str(path), base_dir=path.parent)
