"""Offscreen rendering of the site's cameras (MuJoCo, ``MUJOCO_GL=egl``).

One ``mujoco.Renderer`` per image size, created on first use and reused (creating a GL
context costs far more than a frame). A rendered pixel (u, v) has its centre at integer
coordinates, matching :class:`teletwin.camera.Intrinsics` (principal point (w−1)/2, (h−1)/2).
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
import numpy.typing as npt

from teletwin.camera import Camera
from teletwin.errors import RenderError
from teletwin.sim._mj import MjData, MjModel, mujoco

__all__ = ["GL_HINT", "CameraRenderer"]

GL_HINT = (
    "set MUJOCO_GL=egl before starting Python (needs libEGL and a Mesa or GPU driver, "
    "e.g. `apt-get install -y libegl1 libgl1-mesa-dri`), or MUJOCO_GL=osmesa with libosmesa6"
)


class CameraRenderer:
    """Renders RGB, depth and segmentation images of named cameras of one model."""

    def __init__(self, model: MjModel, cameras: dict[str, Camera]) -> None:
        self._model = model
        self._cameras = cameras
        self._renderers: dict[tuple[int, int], Any] = {}

    def camera(self, name: str) -> Camera:
        if name not in self._cameras:
            raise RenderError(f"unknown camera {name!r}; valid: {sorted(self._cameras)}")
        return self._cameras[name]

    def _renderer(self, cam: Camera) -> Any:
        size = (cam.intrinsics.height, cam.intrinsics.width)
        r = self._renderers.get(size)
        if r is None:
            try:
                r = mujoco.Renderer(self._model, height=size[0], width=size[1])
            except Exception as exc:  # the GL backends raise several unrelated types
                backend = os.environ.get("MUJOCO_GL", "<unset>")
                raise RenderError(
                    f"could not create an OpenGL context for offscreen rendering "
                    f"(MUJOCO_GL={backend}): {exc}; {GL_HINT}"
                ) from exc
            self._renderers[size] = r
        return r

    def rgb(self, data: MjData, name: str) -> npt.NDArray[np.uint8]:
        """(H, W, 3) uint8 image of camera ``name``."""
        r = self._renderer(self.camera(name))
        r.update_scene(data, camera=name)
        return np.array(r.render(), dtype=np.uint8)

    def depth(self, data: MjData, name: str) -> npt.NDArray[np.float64]:
        """(H, W) camera-z depth in metres (the far plane where nothing is seen)."""
        r = self._renderer(self.camera(name))
        r.enable_depth_rendering()
        try:
            r.update_scene(data, camera=name)
            return np.array(r.render(), dtype=np.float64)
        finally:
            r.disable_depth_rendering()

    def segmentation(self, data: MjData, name: str) -> npt.NDArray[np.int32]:
        """(H, W) geom id seen at each pixel, −1 for the background."""
        r = self._renderer(self.camera(name))
        r.enable_segmentation_rendering()
        try:
            r.update_scene(data, camera=name)
            seg = np.array(r.render())
        finally:
            r.disable_segmentation_rendering()
        ids = seg[..., 0].astype(np.int32)
        ids[seg[..., 1] != int(mujoco.mjtObj.mjOBJ_GEOM)] = -1
        return ids

    def close(self) -> None:
        for r in self._renderers.values():
            r.close()
        self._renderers.clear()
