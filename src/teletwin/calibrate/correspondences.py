"""Correspondences between the real image and model features — the JSON users and tools write.

Format::

    {"points": [{"camera": "left", "feature": "lever.handle_tip",
                 "pixel": [u, v], "sigma_px": 0.5}, ...],
     "estimate": ["lever.position.x", ...]}

``estimate`` is optional (the command line can give it); ``sigma_px`` defaults to 1 px.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from teletwin.errors import CalibrationError

__all__ = ["Correspondence", "Correspondences", "load_correspondences", "save_correspondences"]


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
        raise CalibrationError(f"{where}: pixel must be [u, v] numbers, got {pix!r}")
    u, v = float(pix[0]), float(pix[1])
    if not (math.isfinite(u) and math.isfinite(v)):
        raise CalibrationError(f"{where} ({cam} {feat}): pixel is not finite: {pix!r}")
    sigma = raw.get("sigma_px", 1.0)
    if isinstance(sigma, bool) or not isinstance(sigma, int | float) or not sigma > 0:
        raise CalibrationError(f"{where} ({cam} {feat}): sigma_px must be > 0, got {sigma!r}")
    return Correspondence(cam, feat, (u, v), float(sigma))


def parse_correspondences(data: Any, *, source: str = "<memory>") -> Correspondences:
    if not isinstance(data, Mapping) or "points" not in data:
        raise CalibrationError(f"{source}: expected an object with a 'points' list")
    raw_points = data["points"]
    if not isinstance(raw_points, list):
        raise CalibrationError(f"{source}: 'points' must be a list")
    points = tuple(_point(p, f"{source}: points[{i}]") for i, p in enumerate(raw_points))
    est = data.get("estimate", [])
    if not isinstance(est, list) or not all(isinstance(e, str) for e in est):
        raise CalibrationError(f"{source}: 'estimate' must be a list of parameter names")
    return Correspondences(points, tuple(est))


def load_correspondences(path: str | Path) -> Correspondences:
    p = Path(path)
    try:
        data = json.loads(p.read_text())
    except OSError as exc:
        raise CalibrationError(f"{p}: cannot read: {exc}") from exc
    except json.JSONDecodeError as exc:
        raise CalibrationError(f"{p}: not valid JSON: {exc}") from exc
    return parse_correspondences(data, source=str(p))


def save_correspondences(corr: Correspondences, path: str | Path) -> None:
    Path(path).write_text(json.dumps(corr.to_json(), indent=2) + "\n")
