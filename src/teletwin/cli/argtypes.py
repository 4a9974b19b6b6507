"""argparse value types: a number, finite, optionally within bounds, with a message that says
what was expected."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from typing import TypeVar

__all__ = ["bounded"]

T = TypeVar("T", int, float)


def bounded(
    cast: Callable[[str], T],
    *,
    expected: str,
    name: str = "",
    low: float = -math.inf,
    high: float = math.inf,
    unit: str = "",
) -> Callable[[str], T]:
    """A ``type=`` for argparse: ``cast(text)``, finite and in [``low``, ``high``].

    Args:
        cast: ``int`` or ``float``.
        expected: what a value is, for "expected …, got 'x'" (e.g. "seconds").
        name, unit: for "NAME must be between LOW and HIGH UNIT, got 'x'".
    """

    def parse(text: str) -> T:
        try:
            v = cast(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}") from None
        if not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
        if not low <= v <= high:
            raise argparse.ArgumentTypeError(
                f"{name} must be between {low:g} and {high:g}{unit}, got {text!r}"
            )
        return v

    return parse
