"""Correspondences between the real image and model features — the JSON users and tools write.

Format::

    {"points": [{"camera": "left", "feature": "lever.handle_tip",
                 "pixel": [u, v], "sigma_px": 0.5}, ...],
     "estimate": ["lever.position.x", ...]}

``estimate`` is optional (the command line can give it); ``sigma_px`` defaults to 1 px.
Unknown keys are errors (a ``"sigma"`` meant as ``sigma_px`` would otherwise be ignored and
the point weighted with 1 px). The file is read with bounds: at most
:data:`MAX_FILE_BYTES`, UTF-8, nested at most :data:`MAX_DEPTH` deep, integers of at most
30 digits.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from teletwin.errors import CalibrationError
from teletwin.scene import check_keys, read_text, shown

__all__ = [
    "MAX_DEPTH",
    "MAX_FILE_BYTES",
    "Correspondence",
    "Correspondences",
    "load_correspondences",
    "parse_correspondences",
    "save_correspondences",
]

MAX_FILE_BYTES = 10_000_000  # ~50,000 clicked points
MAX_DEPTH = 32
_POINT_KEYS = ("camera", "feature", "pixel", "sigma_px")
_TOP_KEYS = ("points", "estimate", "description")


@dataclass(frozen=True)
class Correspondence:
    """One clicked pair: a pixel on camera ``camera``'s real image and a model feature."""

    camera: str
    feature: str
    pixel: tuple[float, float]
    sigma_px: float = 1.0

    def to_json(self) -> dict[str, Any]:
        return {
            "camera": self.camera,
            "feature": self.feature,
            "pixel": [round(self.pixel[0], 4), round(self.pixel[1], 4)],
            "sigma_px": self.sigma_px,
        }


@dataclass(frozen=True)
class Correspondences:
    points: tuple[Correspondence, ...]
    estimate: tuple[str, ...] = field(default_factory=tuple)

    def to_json(self) -> dict[str, Any]:
        return {"points": [p.to_json() for p in self.points], "estimate": list(self.estimate)}


def _point(raw: Any, where: str) -> Correspondence:
    if not isinstance(raw, Mapping):
        raise CalibrationError(f"{where}: expected an object with camera, feature, pixel")
    check_keys(raw, _POINT_KEYS, where, error=CalibrationError)
    missing = [k for k in ("camera", "feature", "pixel") if k not in raw]
    if missing:
        raise CalibrationError(f"{where}: missing {missing}")
    cam, feat, pix = raw["camera"], raw["feature"], raw["pixel"]
    if not isinstance(cam, str) or not isinstance(feat, str):
        raise CalibrationError(f"{where}: camera and feature must be strings")
    if (
        not isinstance(pix, Sequence)
        or len(pix) != 2
        or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in pix)
    ):
        raise CalibrationError(f"{where}: pixel must be [u, v] numbers, got {shown(pix)}")
    u, v = float(pix[0]), float(pix[1])
    if not (math.isfinite(u) and math.isfinite(v)):
        raise CalibrationError(f"{where} ({cam} {feat}): pixel is not finite: {shown(pix)}")
    sigma = raw.get("sigma_px", 1.0)
    if isinstance(sigma, bool) or not isinstance(sigma, int | float) or not 0 < sigma < math.inf:
        raise CalibrationError(
            f"{where} ({cam} {feat}): sigma_px must be > 0 and finite, got {shown(sigma)}"
        )
    return Correspondence(cam, feat, (u, v), float(sigma))


def parse_correspondences(data: Any, *, source: str = "<memory>") -> Correspondences:
    """Validate parsed correspondences.

    Raises:
        CalibrationError: naming ``source``, the point and the field, and what is valid.
    """
    if not isinstance(data, Mapping) or "points" not in data:
        raise CalibrationError(f"{source}: expected an object with a 'points' list")
    check_keys(data, _TOP_KEYS, f"{source}: top level", error=CalibrationError)
    raw_points = data["points"]
    if not isinstance(raw_points, list):
        raise CalibrationError(f"{source}: 'points' must be a list")
    points = tuple(_point(p, f"{source}: points[{i}]") for i, p in enumerate(raw_points))
    est = data.get("estimate", [])
    if not isinstance(est, list) or not all(isinstance(e, str) for e in est):
        raise CalibrationError(f"{source}: 'estimate' must be a list of parameter names")
    return Correspondences(points, tuple(est))


def _int(text: str) -> int:
    if len(text.lstrip("-")) > 30:
        raise ValueError(f"an integer of {len(text)} digits (at most 30)")
    return int(text)


def _depth(data: Any) -> int:
    """Nesting depth of parsed JSON, without recursion."""
    deepest, stack = 0, [(data, 1)]
    while stack:
        node, d = stack.pop()
        deepest = max(deepest, d)
        children = node.values() if isinstance(node, dict) else node
        if isinstance(node, dict | list) and d <= MAX_DEPTH:
            stack.extend((c, d + 1) for c in children if isinstance(c, dict | list))
    return deepest


def load_correspondences(path: str | Path) -> Correspondences:
    """Read a correspondences JSON file.

    Raises:
        CalibrationError: unreadable, too large, not UTF-8, not JSON, nested too deep, or
            not valid correspondences (see :func:`parse_correspondences`).
    """
    p = Path(path)
    text = read_text(
        p, max_bytes=MAX_FILE_BYTES, what="correspondences file", error=CalibrationError
    )
    try:
        data = json.loads(text, parse_int=_int)
    except json.JSONDecodeError as exc:
        raise CalibrationError(
            f"{p}: not valid JSON: line {exc.lineno} column {exc.colno}: {exc.msg}"
        ) from None
    except ValueError as exc:  # from _int
        raise CalibrationError(f"{p}: {exc}") from None
    except RecursionError:
        raise CalibrationError(f"{p}: nested deeper than {MAX_DEPTH} levels") from None
    if _depth(data) > MAX_DEPTH:
        raise CalibrationError(f"{p}: nested deeper than {MAX_DEPTH} levels")
    return parse_correspondences(data, source=str(p))


def save_correspondences(corr: Correspondences, path: str | Path) -> None:
    Path(path).write_text(json.dumps(corr.to_json(), indent=2) + "\n")
