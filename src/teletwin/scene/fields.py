"""Strict readers for the fields of parsed design-data files.

Each reader takes a raw parsed value and ``where`` (file and field, for the message) and
returns the typed value or raises :class:`SceneError` saying what was expected. Types are
strict: a string is not a number and not a boolean (``fixed: 'false'`` would otherwise
bolt a free ball down), a boolean is not a number. Values are shown shortened, so a huge
or deeply shared input cannot make a huge message.
"""

from __future__ import annotations

import math
import numbers
import reprlib
from collections.abc import Collection, Mapping, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from teletwin.errors import SceneError, TeletwinError

__all__ = [
    "boolean",
    "check_keys",
    "integer",
    "mapping",
    "number",
    "shown",
    "text",
    "vector",
]

_REPR = reprlib.Repr()
_REPR.maxstring = 60
_REPR.maxother = 60
_REPR.maxlong = 40
_REPR.maxlist = _REPR.maxtuple = _REPR.maxdict = 8
_REPR.maxlevel = 3


def shown(raw: Any) -> str:
    """``repr(raw)`` shortened to about 100 characters."""
    return _REPR.repr(raw)[:120]


def check_keys(
    raw: Mapping[Any, Any],
    allowed: Collection[str],
    where: str,
    *,
    error: type[TeletwinError] = SceneError,
) -> None:
    """Raise naming the unknown keys of ``raw`` and the valid ones."""
    extra = [k for k in raw if not isinstance(k, str) or k not in allowed]
    if extra:
        names = ", ".join(shown(k) for k in extra[:5])
        raise error(f"{where}: unknown field(s) [{names}]; valid: {sorted(allowed)}")


def mapping(raw: Any, where: str, what: str) -> Mapping[Any, Any]:
    if not isinstance(raw, Mapping):
        raise SceneError(f"{where}: expected a mapping of {what}, got {shown(raw)}")
    return raw


def number(raw: Any, where: str, *, positive: bool = False) -> float:
    """A finite number (int, float or a NumPy number; not bool, not a string); > 0 if
    ``positive``."""
    if isinstance(raw, bool) or not isinstance(raw, numbers.Real):
        raise SceneError(f"{where}: expected a number, got {shown(raw)}")
    try:
        v = float(raw)
    except OverflowError:
        v = math.inf
    if not math.isfinite(v) or (positive and v <= 0):
        raise SceneError(
            f"{where}: expected a {'positive ' if positive else ''}finite number, got {shown(raw)}"
        )
    return v


def integer(raw: Any, where: str, *, positive: bool = False) -> int:
    """A whole number (``640``, not ``640.5`` or ``"640"``); > 0 if ``positive``."""
    if isinstance(raw, bool) or not isinstance(raw, numbers.Integral) or (positive and raw <= 0):
        kind = "positive whole number" if positive else "whole number"
        raise SceneError(f"{where}: expected a {kind}, got {shown(raw)}")
    return int(raw)


def vector(raw: Any, n: int | tuple[int, ...], where: str) -> npt.NDArray[np.float64]:
    """A list of ``n`` finite numbers (or one of several lengths ``n``) as float64."""
    lengths = (n,) if isinstance(n, int) else n
    want = " or ".join(str(k) for k in lengths)
    if isinstance(raw, np.ndarray) and raw.ndim == 1 and raw.dtype.kind in "iuf":
        raw = raw.tolist()
    if (
        isinstance(raw, str | bytes)
        or not isinstance(raw, Sequence)
        or len(raw) not in lengths
        or any(isinstance(v, bool) or not isinstance(v, numbers.Real) for v in raw)
    ):
        raise SceneError(f"{where}: expected {want} numbers, got {shown(raw)}")
    v = np.array([number(x, where) for x in raw], dtype=np.float64)
    return v


def boolean(raw: Any, where: str) -> bool:
    """``true`` or ``false`` — not ``'false'`` (a string), not 0 or 1."""
    if not isinstance(raw, bool | np.bool_):
        raise SceneError(f"{where}: expected true or false (unquoted), got {shown(raw)}")
    return bool(raw)


def text(raw: Any, where: str) -> str:
    if not isinstance(raw, str):
        raise SceneError(f"{where}: expected a string, got {shown(raw)}")
    return raw
