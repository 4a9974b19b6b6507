"""Worlds: a scene plus the hidden errors of the real site.

A world file (YAML)::

    scene: smoke-lever            # a built-in name or a path (relative to this file)
    errors:                       # parameter → true deviation from nominal (m or rad)
      lever.position.x: 0.045
      lever.yaw: 0.0524
    unmodelled:                   # objects at the site the design data does not have
      mug: {kind: mesh, shape: mug, position: [0.55, 0.05, 0.40], fixed: false}

The simulator builds :meth:`World.true_scene` (nominal values plus the errors, plus the
unmodelled objects); the master only ever gets :attr:`World.scene`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from types import MappingProxyType
from typing import Any

from teletwin.errors import SceneError
from teletwin.pickling import FrozenPickle
from teletwin.scene.fields import check_keys, number, shown
from teletwin.scene.loader import builtin_scene_names, load_scene, parse_object, read_yaml
from teletwin.scene.model import Scene, SceneObject
from teletwin.scene.params import is_dimension, split_name

__all__ = ["World", "load_world", "parse_world"]


@dataclass(frozen=True)
class World(FrozenPickle):
    """A scene (design data), the true deviations of the real site from it, and the objects
    at the site that the design data does not have (``unmodelled``, by name)."""

    scene: Scene
    errors: Mapping[str, float]
    source: str = "<memory>"
    unmodelled: Mapping[str, SceneObject] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "unmodelled", MappingProxyType(dict(self.unmodelled)))
        for name, obj in self.unmodelled.items():
            if name != obj.name:
                raise SceneError(f"{self.source}: unmodelled.{name}: the object is {obj.name!r}")
            if name in self.scene.objects:
                raise SceneError(
                    f"{self.source}: unmodelled.{name}: the scene already has an object "
                    f"{name!r}; an unmodelled object needs a name of its own"
                )
            if obj.parent is not None:
                raise SceneError(f"{self.source}: unmodelled.{name}: buttons are not unmodelled")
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
        """The scene as the real site is: nominal values plus the errors, and the unmodelled
        objects."""
        true = self.scene.with_offsets(self.errors, where=f"{self.source}: errors")
        for obj in self.unmodelled.values():
            true = true.with_object(obj)
        return true

    def true_value(self, name: str) -> float:
        return self.scene.value(name) + self.errors.get(name, 0.0)


def _default_world_path(scene_name: str) -> Path | None:
    p = resources.files("teletwin.scene") / "builtin" / "worlds" / f"{scene_name}.yaml"
    return Path(str(p)) if p.is_file() else None


def parse_world(data: Mapping[str, Any], *, source: str, base_dir: Path | None = None) -> World:
    check_keys(data, {"scene", "errors", "unmodelled", "description"}, f"{source}: top level")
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
    raw_unmodelled = data.get("unmodelled") or {}
    if not isinstance(raw_unmodelled, Mapping):
        raise SceneError(f"{source}: unmodelled: must map object names to object fields")
    unmodelled: dict[str, SceneObject] = {}
    for k, v in raw_unmodelled.items():
        if not isinstance(k, str) or not k.isidentifier() or k in ("camera", "robot"):
            raise SceneError(
                f"{source}: unmodelled: name {shown(k)} must be an identifier (not camera/robot)"
            )
        unmodelled[k] = parse_object(k, v, f"{source}: unmodelled.{k}")
    return World(scene=scene, errors=errors, source=source, unmodelled=unmodelled)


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
