"""Read a YAML file of design data with bounded size, depth and alias expansion.

Scene and world files are a few kilobytes written by people. A file that is not UTF-8,
larger than :data:`MAX_FILE_BYTES`, nested deeper than :data:`MAX_DEPTH`, or whose aliases
expand to more than :data:`MAX_NODES` nodes (the "billion laughs": 700 bytes that expand
to 10⁹ strings) is refused with one line naming the file and the line, before any of it is
built. Numbers follow YAML 1.2 where PyYAML's YAML 1.1 reads them as strings (``2.0e4``,
``1e-3``), so that a quoted number is a string and strict field types can reject it.
Duplicate keys are errors, not "the last one wins".
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import yaml
from yaml.constructor import ConstructorError
from yaml.nodes import MappingNode, Node, ScalarNode

from teletwin.errors import SceneError, TeletwinError

__all__ = ["MAX_DEPTH", "MAX_FILE_BYTES", "MAX_NODES", "read_text", "read_yaml"]

MAX_FILE_BYTES = 1_000_000
MAX_DEPTH = 32
MAX_NODES = 100_000
_MAX_INT_DIGITS = 30  # Python refuses 4301 digits; no design value needs more than 30

# YAML 1.2 floats that YAML 1.1 does not know: an exponent without a dot or without a sign.
_FLOAT_12 = re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$")


class _Limit(yaml.YAMLError):
    """A bound of this module was exceeded (at ``mark``)."""

    def __init__(self, problem: str, mark: yaml.Mark | None) -> None:
        super().__init__(problem)
        self.problem = problem
        self.problem_mark = mark


class _BoundedLoader(yaml.SafeLoader):
    """SafeLoader counting nesting depth and the nodes an alias stands for."""

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self._depth = 0
        self._expanded = 0
        self._size: dict[int, int] = {}

    def compose_node(self, parent: Node | None, index: Any) -> Node | None:
        if self.check_event(yaml.AliasEvent):
            mark = self.peek_event().start_mark
            node = super().compose_node(parent, index)
            size = self._size.get(id(node))
            if size is None:
                raise _Limit("an alias refers to the node that contains it (a cycle)", mark)
            self._count(size, mark)
            return node
        mark = self.peek_event().start_mark
        self._depth += 1
        if self._depth > MAX_DEPTH:
            raise _Limit(f"nested deeper than {MAX_DEPTH} levels", mark)
        before = self._expanded
        self._count(1, mark)
        node = super().compose_node(parent, index)
        self._depth -= 1
        self._size[id(node)] = self._expanded - before
        return node

    def _count(self, n: int, mark: yaml.Mark) -> None:
        self._expanded += n
        if self._expanded > MAX_NODES:
            raise _Limit(f"aliases expand to more than {MAX_NODES} values", mark)

    def construct_yaml_int(self, node: ScalarNode) -> int:
        text = str(node.value)
        if len(text.lstrip("+-").replace("_", "")) > _MAX_INT_DIGITS:
            raise ConstructorError(
                None,
                None,
                f"an integer of {len(text)} digits (at most {_MAX_INT_DIGITS})",
                node.start_mark,
            )
        return super().construct_yaml_int(node)

    def construct_mapping(self, node: MappingNode, deep: bool = False) -> dict[Any, Any]:
        if isinstance(node, MappingNode):
            self.flatten_mapping(node)
            seen: set[Any] = set()
            for key_node, _ in node.value:
                key = self.construct_object(key_node, deep=deep)
                try:
                    duplicate = key in seen
                    seen.add(key)
                except TypeError:
                    continue  # unhashable: the base class says so
                if duplicate:
                    raise ConstructorError(
                        None, None, f"key {str(key)[:40]!r} appears twice", key_node.start_mark
                    )
        return super().construct_mapping(node, deep=deep)


_BoundedLoader.add_constructor("tag:yaml.org,2002:int", _BoundedLoader.construct_yaml_int)
_BoundedLoader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT_12, list("-+0123456789"))


def read_text(
    path: Path,
    *,
    max_bytes: int = MAX_FILE_BYTES,
    what: str = "file",
    error: type[TeletwinError] = SceneError,
) -> str:
    """The UTF-8 text of ``path``, refusing files over ``max_bytes``.

    Raises:
        error: cannot read, too large, or not UTF-8 (naming the byte's offset).
    """
    try:
        with path.open("rb") as f:
            data = f.read(max_bytes + 1)
    except OSError as exc:
        raise error(f"{path}: cannot read: {exc.strerror or exc}") from None
    if len(data) > max_bytes:
        raise error(f"{path}: larger than {max_bytes} bytes; a {what} is a few kB")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(
            f"{path}: not UTF-8 text (byte 0x{data[exc.start]:02x} at offset {exc.start}); "
            "save it as UTF-8"
        ) from None


def read_yaml(path: Path) -> dict[str, Any]:
    """Parse a scene or world file; its top level must be a mapping.

    Raises:
        SceneError: naming the file and, for syntax and bounds, the line.
    """
    text = read_text(path, what="scene or world file")
    loader = _BoundedLoader(text)
    try:
        data = loader.get_single_data()
    except yaml.YAMLError as exc:
        raise SceneError(f"{path}: {_describe(exc)}") from None
    finally:
        loader.dispose()
    if not isinstance(data, dict):
        raise SceneError(f"{path}: top level must be a mapping, got {type(data).__name__}")
    return data


def _describe(exc: yaml.YAMLError) -> str:
    problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
    mark = getattr(exc, "problem_mark", None)
    at = f"line {mark.line + 1} column {mark.column + 1}: " if mark is not None else ""
    return f"not valid YAML: {at}{str(problem)[:200]}"
