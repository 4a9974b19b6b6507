"""Superimposition of the virtual and real images (Oyama §3.3).

The paper's superimposer shows the real image wherever the computer-graphics image is pure
blue ``(R, G, B) = (0, 0, 1)`` and the virtual image elsewhere.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from teletwin.errors import RenderError
from teletwin.render.virtual import KEY_RGB

__all__ = ["alpha_blend", "chroma_key"]

Image = npt.NDArray[np.uint8]


def _check_pair(a: Image, b: Image) -> None:
    if a.shape != b.shape or a.ndim != 3 or a.shape[2] != 3:
        raise RenderError(f"images must both be (H, W, 3) uint8; got {a.shape} and {b.shape}")


def chroma_key(virtual: Image, real: Image, *, key: Sequence[int] = KEY_RGB) -> Image:
    """Real image where ``virtual`` equals ``key`` exactly, virtual image elsewhere."""
    _check_pair(virtual, real)
    mask = np.all(virtual == np.asarray(key, dtype=np.uint8), axis=2)
    out = virtual.copy()
    out[mask] = real[mask]
    return out


def alpha_blend(virtual: Image, real: Image, *, opacity: float = 0.5) -> Image:
    """``opacity · virtual + (1 − opacity) · real``; opacity in [0, 1]."""
    _check_pair(virtual, real)
    if not 0.0 <= opacity <= 1.0:
        raise RenderError(f"opacity must be in [0, 1], got {opacity}")
    mix = opacity * virtual.astype(np.float32) + (1.0 - opacity) * real.astype(np.float32)
    return np.clip(np.round(mix), 0, 255).astype(np.uint8)
