"""The camera view's display modes (Oyama §3.3): real, virtual, chroma key, wireframe, blend.

- ``real``: the site's image as it arrived.
- ``virtual``: the twin drawn from the camera model (Oyama Fig. 5).
- ``chroma``: the superimposer — the real image wherever the virtual image is the key blue
  (Oyama §3.3), the virtual image elsewhere, mixed with the real one at ``opacity``.
- ``wireframe``: the twin's edges over the real image (Oyama Fig. 9), at ``opacity``.

The twin only changes when it is calibrated or a ball is fitted, so the virtual image and the
wireframe layer are drawn once per (twin scene, camera) and composited over each new real
frame: the wireframe is drawn anti-aliased over black and over white, which gives its colour
premultiplied by coverage (``A``) and the coverage ``α`` itself, and a frame is then
``real + opacity · (A − α · real)``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal, get_args

import cv2
import numpy as np
import numpy.typing as npt

from teletwin.camera import Camera
from teletwin.errors import ConsoleError
from teletwin.render import KEY_RGB, draw_wireframe, render_virtual
from teletwin.scene import Scene

__all__ = ["DISPLAY_MODES", "Compositor", "DisplayMode", "Marker", "draw_markers"]

Image = npt.NDArray[np.uint8]
DisplayMode = Literal["real", "virtual", "chroma", "wireframe"]
DISPLAY_MODES: tuple[DisplayMode, ...] = get_args(DisplayMode)
_VIRTUAL_BACKGROUND = (24, 26, 32)
_WIRE_RGB = (255, 214, 0)


@dataclass(frozen=True)
class Marker:
    """A mark drawn on the camera view.

    Attributes:
        pixel: (u, v) pixel.
        kind: ``real`` (a clicked point), ``feature`` (a chosen model feature),
            ``pending`` (a click waiting for its partner), ``outlier`` (a flagged mis-click),
            ``next`` (the next best point to click: the feature that most reduces the
            largest σ, issue 13).
        label: short text beside the mark (the pair number).
    """

    pixel: tuple[float, float]
    kind: Literal["real", "feature", "pending", "outlier", "next"]
    label: str = ""


_MARKER_RGB = {
    "real": (0, 230, 118),
    "feature": (234, 128, 252),
    "pending": (255, 255, 0),
    "outlier": (255, 64, 64),
    "next": (0, 200, 255),
}


class Compositor:
    """Composites camera frames for the display modes, caching what depends on the twin only.

    The cache keeps the layers of the most recent (scene, camera) pairs; a new twin scene
    (a calibration applied) draws new layers on the next frame.
    """

    def __init__(self, *, max_entries: int = 4) -> None:
        self._cache: dict[tuple[int, str], tuple[Scene, dict[str, Image]]] = {}
        self._max = max_entries

    def _layers(self, scene: Scene, camera: Camera) -> dict[str, Image]:
        key = (id(scene), camera.name)
        hit = self._cache.get(key)
        if hit is not None and hit[0] is scene:
            return hit[1]
        k = camera.intrinsics
        keyed = render_virtual(scene, camera)
        black = np.zeros((k.height, k.width, 3), dtype=np.uint8)
        white = np.full_like(black, 255)
        on_black = draw_wireframe(black, scene, camera, colors=_WIRE_RGB)
        on_white = draw_wireframe(white, scene, camera, colors=_WIRE_RGB)
        alpha = 1.0 - (on_white.astype(np.float32) - on_black.astype(np.float32)) / 255.0
        mask = np.all(keyed == np.asarray(KEY_RGB, dtype=np.uint8), axis=2)
        shown = keyed.copy()
        shown[mask] = _VIRTUAL_BACKGROUND
        layers = {
            "keyed": keyed,
            "key_mask": mask.astype(np.uint8),
            "virtual": shown,
            "wire_premult": on_black,
            "wire_alpha": np.clip(alpha, 0.0, 1.0).mean(axis=2, keepdims=True).astype(np.float32),
        }
        if len(self._cache) >= self._max:
            self._cache.pop(next(iter(self._cache)))
        self._cache[key] = (scene, layers)
        return layers

    def compose(
        self,
        mode: DisplayMode,
        real: Image | None,
        scene: Scene,
        camera: Camera,
        *,
        opacity: float = 1.0,
    ) -> Image:
        """The camera view in ``mode``: (H, W, 3) uint8 at the camera's size.

        Args:
            real: the site's (H, W, 3) frame, or None before one arrived (shown black).
            opacity: weight of the virtual layer over the real image in ``chroma`` and
                ``wireframe`` modes, in [0, 1].

        Raises:
            ConsoleError: unknown mode, opacity outside [0, 1], or a frame of the wrong size.
        """
        if mode not in DISPLAY_MODES:
            raise ConsoleError(f"display mode {mode!r} is not one of {list(DISPLAY_MODES)}")
        if not 0.0 <= opacity <= 1.0:
            raise ConsoleError(f"opacity must be in [0, 1], got {opacity}")
        k = camera.intrinsics
        if real is None:
            real = np.zeros((k.height, k.width, 3), dtype=np.uint8)
        if real.shape != (k.height, k.width, 3):
            raise ConsoleError(
                f"camera {camera.name!r} frame is {real.shape}, expected {(k.height, k.width, 3)}"
            )
        if mode == "real":
            return real
        layers = self._layers(scene, camera)
        if mode == "virtual":
            return layers["virtual"]
        realf = real.astype(np.float32)
        if mode == "chroma":
            keyed = layers["keyed"].astype(np.float32)
            mix = opacity * keyed + (1.0 - opacity) * realf
            mask = layers["key_mask"].astype(bool)
            mix[mask] = realf[mask]
            return np.clip(mix + 0.5, 0, 255).astype(np.uint8)
        a = layers["wire_alpha"]
        out = realf + opacity * (layers["wire_premult"].astype(np.float32) - a * realf)
        return np.clip(out + 0.5, 0, 255).astype(np.uint8)


def draw_markers(image: Image, markers: Sequence[Marker]) -> Image:
    """A copy of ``image`` with the calibration marks drawn on it."""
    if not markers:
        return image
    out = np.ascontiguousarray(image.copy())
    for m in markers:
        u, v = round(m.pixel[0]), round(m.pixel[1])
        rgb = _MARKER_RGB[m.kind]
        if m.kind == "feature":
            cv2.circle(out, (u, v), 7, rgb, 2, cv2.LINE_AA)
        elif m.kind == "outlier":
            cv2.drawMarker(out, (u, v), rgb, cv2.MARKER_TILTED_CROSS, 14, 2, cv2.LINE_AA)
        elif m.kind == "next":
            cv2.rectangle(out, (u - 10, v - 10), (u + 10, v + 10), rgb, 2, cv2.LINE_AA)
        else:
            cv2.drawMarker(out, (u, v), rgb, cv2.MARKER_CROSS, 14, 2, cv2.LINE_AA)
        if m.label:
            cv2.putText(
                out, m.label, (u + 8, v - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.45, rgb, 1, cv2.LINE_AA
            )
    return out
