"""The camera image as a plane in the 3D view, and clicks on it as image pixels.

viser reports a click on a scene node as a ray (origin, direction) in world coordinates, and
cannot report where a click falls on a GUI image. So the console puts each site camera's
image into the 3D scene, on the camera's own image plane a distance ``d`` in front of its
optical centre, sized so that the plane covers exactly the camera's field of view. A click
ray meets the plane at one point, which maps to one pixel (u, v) — wherever the viewer's
camera happens to be. When the viewer looks *through* the site camera (same pose, same
vertical field of view), the image fills the view and the twin behind it lines up with it.

Pixel convention (OpenCV): pixel centres at integer (u, v); the image spans
[−0.5, W − 0.5] × [−0.5, H − 0.5]. viser draws a scene image with its columns along the
node's +x and its rows along +y (a plane rotated by π about x), which is the camera
frame's layout, so the node takes the camera's orientation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from teletwin.camera import Camera
from teletwin.errors import ConsoleError

__all__ = ["ImagePlane", "ViewerCamera", "viewer_camera_for"]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class ImagePlane:
    """Where camera ``camera``'s image is drawn in the world.

    Attributes:
        camera: the site camera (twin's nominal camera model).
        distance_m: distance of the plane from the optical centre, m.
    """

    camera: Camera
    distance_m: float = 0.12

    def __post_init__(self) -> None:
        if not (math.isfinite(self.distance_m) and self.distance_m > 0):
            raise ConsoleError(f"image plane distance must be > 0 m, got {self.distance_m}")

    @property
    def size_m(self) -> tuple[float, float]:
        """(width, height) of the plane, m: the image at ``distance_m`` (x = (u − cx) d / fx)."""
        k = self.camera.intrinsics
        return k.width * self.distance_m / k.fx, k.height * self.distance_m / k.fy

    @property
    def centre_camera(self) -> FloatArray:
        """(3,) plane centre in the camera frame (the image centre need not be the
        principal point), m."""
        k, d = self.camera.intrinsics, self.distance_m
        u_mid, v_mid = 0.5 * (k.width - 1), 0.5 * (k.height - 1)
        return np.array([(u_mid - k.cx) * d / k.fx, (v_mid - k.cy) * d / k.fy, d])

    @property
    def position_world(self) -> FloatArray:
        """(3,) plane centre in the world frame, m."""
        return self.camera.T_world_camera.apply(self.centre_camera)

    @property
    def wxyz(self) -> FloatArray:
        """(4,) orientation of the plane node: the camera's (OpenCV axes)."""
        return self.camera.T_world_camera.rotation().wxyz

    def pixel_to_world(self, uv: npt.ArrayLike) -> FloatArray:
        """(…, 3) world points on the plane for pixels (…, 2)."""
        k, d = self.camera.intrinsics, self.distance_m
        p = np.asarray(uv, dtype=np.float64)
        x = (p[..., 0] - k.cx) * d / k.fx
        y = (p[..., 1] - k.cy) * d / k.fy
        local = np.stack([x, y, np.full_like(x, d)], axis=-1)
        return self.camera.T_world_camera.apply(local)

    def ray_to_pixel(
        self, origin_world: npt.ArrayLike, direction_world: npt.ArrayLike
    ) -> tuple[float, float] | None:
        """Pixel (u, v) where a click ray meets the plane, or None when it misses it.

        The pixel may lie outside the image when the ray meets the plane beyond its edge;
        the caller decides what to do with such a click (:func:`in_image`).
        """
        o = np.asarray(origin_world, dtype=np.float64)
        r = np.asarray(direction_world, dtype=np.float64)
        T_cw = self.camera.T_world_camera.inverse()
        o_c = T_cw.apply(o)
        r_c = T_cw.rotation().apply(r)
        if not (np.all(np.isfinite(o_c)) and np.all(np.isfinite(r_c))) or abs(r_c[2]) < 1e-12:
            return None
        t = (self.distance_m - o_c[2]) / r_c[2]
        if t <= 0:
            return None
        hit = o_c + t * r_c
        k, d = self.camera.intrinsics, self.distance_m
        return float(k.fx * hit[0] / d + k.cx), float(k.fy * hit[1] / d + k.cy)

    def in_image(self, uv: tuple[float, float]) -> bool:
        """True when pixel ``uv`` lies on the image ([−0.5, W − 0.5] × [−0.5, H − 0.5])."""
        k = self.camera.intrinsics
        return -0.5 <= uv[0] <= k.width - 0.5 and -0.5 <= uv[1] <= k.height - 0.5


@dataclass(frozen=True)
class ViewerCamera:
    """A browser viewer's camera as viser reports it (OpenCV axes, vertical fov).

    Attributes:
        position_world: (3,) camera centre, m.
        wxyz: (4,) ``R_world_camera`` quaternion.
        fov_rad: vertical field of view, rad.
        aspect: canvas width / height.
    """

    position_world: FloatArray
    wxyz: FloatArray
    fov_rad: float
    aspect: float

    def project_normalised(self, p_world: npt.ArrayLike) -> FloatArray:
        """(…, 2) canvas positions in [0, 1] × [0, 1] (OpenCV: (0, 0) top left) of points.

        Multiply by the canvas size in CSS pixels to get where to click.
        """
        from teletwin.geometry import SO3

        R = SO3(np.asarray(self.wxyz, dtype=np.float64)).as_matrix()
        p = (np.asarray(p_world, dtype=np.float64) - self.position_world) @ R
        f = 0.5 / math.tan(0.5 * self.fov_rad)  # focal length in units of canvas height
        x = 0.5 + f * p[..., 0] / p[..., 2] / self.aspect
        y = 0.5 + f * p[..., 1] / p[..., 2]
        return np.stack([x, y], axis=-1)


def viewer_camera_for(camera: Camera) -> tuple[FloatArray, FloatArray, FloatArray, float]:
    """How to set a browser viewer so that it looks through ``camera``.

    Returns:
        position_world (3,), look_at_world (3,) one metre ahead, up_world (3,) (the
        camera's −y) and the vertical field of view, rad.
    """
    R = camera.T_world_camera.rotation().as_matrix()
    c = camera.position_world
    k = camera.intrinsics
    fov = 2.0 * math.atan(0.5 * k.height / k.fy)
    return c, c + R[:, 2], -R[:, 1], fov
