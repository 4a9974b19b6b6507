"""Pickling for frozen dataclasses that hold read-only mappings.

Scenes, worlds and link messages freeze their mappings as :class:`types.MappingProxyType`,
which :mod:`pickle` refuses. :class:`FrozenPickle` pickles such a dataclass as its
constructor arguments (mappings as plain dicts) and rebuilds it through the constructor, so
the copy is validated and frozen like the original. The console ships scenes and messages
to the process that runs the simulated site with it.
"""

from __future__ import annotations

import dataclasses
from types import MappingProxyType
from typing import Any

__all__ = ["FrozenPickle"]


def _rebuild(cls: type, kwargs: dict[str, Any]) -> Any:
    return cls(**kwargs)


class FrozenPickle:
    """Mixin: pickle a frozen dataclass by its public constructor fields.

    Fields whose names start with ``_`` (caches) and values computed after construction
    (``cached_property``) are not carried: the rebuilt object computes them again.
    """

    def __reduce__(self) -> tuple[Any, tuple[type, dict[str, Any]]]:
        kwargs = {}
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            if not f.init or f.name.startswith("_"):
                continue
            v = getattr(self, f.name)
            kwargs[f.name] = dict(v) if isinstance(v, MappingProxyType) else v
        return _rebuild, (type(self), kwargs)
