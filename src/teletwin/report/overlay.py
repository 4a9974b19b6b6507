"""Overlay figures: the model's wireframe against the real image (Oyama Fig. 9, 12)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt

from teletwin.camera import Camera
from teletwin.errors import RenderError
from teletwin.render import draw_wireframe
from teletwin.scene import Scene

__all__ = ["caption_strip", "overlay_figure", "save_png"]

Image = npt.NDArray[np.uint8]

MODEL_RGB = (255, 214, 0)
TRUTH_RGB = (255, 255, 255)


def overlay_figure(
    real: Image,
    model: Scene,
    camera: Camera,
    *,
    truth: Scene | None = None,
    caption: str = "",
    points: npt.NDArray[np.float64] | None = None,
    zoom: int = 3,
) -> Image:
    """Real image with the model wireframe (yellow), optional truth wireframe (white) and
    clicked points (cyan crosses), and a caption."""
    img = real
    if truth is not None:
        img = draw_wireframe(img, truth, camera, colors=TRUTH_RGB)
    img = draw_wireframe(img, model, camera, colors=MODEL_RGB, thickness=1)
    if points is not None:
        for u, v in points:
            cv2.drawMarker(
                img,
                (round(u), round(v)),
                (0, 255, 255),
                cv2.MARKER_CROSS,
                9,
                1,
                cv2.LINE_AA,
            )
    if points is not None and len(points) and zoom > 1:
        img = _inset(img, points, zoom)
    if caption:
        img = img.copy()
        strip = caption_strip(caption, width_px=img.shape[1])
        img[: strip.shape[0]] = strip
    return img


def caption_strip(text: str, *, width_px: int, height_px: int = 22) -> Image:
    """White ``text`` on a black (height, width, 3) strip.

    Drawn by matplotlib (DejaVu Sans): OpenCV's Hershey fonts are ASCII only and drew
    "β = 5/m" as "? = 5/m".
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    dpi = 100.0
    fig = Figure(figsize=(width_px / dpi, height_px / dpi), dpi=dpi, facecolor="black")
    fig.text(6 / width_px, 0.5, text, color="white", fontsize=9.5, va="center", ha="left")
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    rgba = np.asarray(canvas.buffer_rgba())
    return np.ascontiguousarray(rgba[:height_px, :width_px, :3])


def _inset(img: Image, points: npt.NDArray[np.float64], zoom: int) -> Image:
    """Paste a ``zoom``× enlargement of the clicked region into the lower-right corner."""
    h, w = img.shape[:2]
    lo = np.floor(points.min(axis=0)).astype(int) - 12
    hi = np.ceil(points.max(axis=0)).astype(int) + 12
    lo = np.clip(lo, 0, [w - 1, h - 1])
    hi = np.clip(hi, lo + 1, [w, h])
    crop = img[lo[1] : hi[1], lo[0] : hi[0]]
    scale = min(zoom, (w // 2) / crop.shape[1], (h - 30) / crop.shape[0])
    big = cv2.resize(crop, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
    bh, bw = big.shape[:2]
    out = img.copy()
    out[h - bh :, w - bw :] = big
    cv2.rectangle(out, (w - bw, h - bh), (w - 1, h - 1), (255, 255, 255), 1)
    cv2.rectangle(out, (int(lo[0]), int(lo[1])), (int(hi[0]), int(hi[1])), (255, 255, 255), 1)
    return out


def save_png(image: Image, path: str | Path) -> None:
    """Write an RGB uint8 image as PNG."""
    ok = cv2.imwrite(str(path), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    if not ok:
        raise RenderError(f"could not write {path}")
