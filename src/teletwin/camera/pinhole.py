"""Pinhole camera with OpenCV lens distortion (k1 k2 p1 p2 k3).

Camera frame (OpenCV): x right, y down, z forward. Pixel centres are at integer
coordinates, ``u = fx * x' + cx`` with ``x'`` the distorted normalised coordinate —
the same model as ``cv2.projectPoints``. This is Oyama eqs. 6–8 plus distortion:
``x_c = C x_b + x_g``, ``x_i = K_x x_cx / x_cz``, ``y_i = K_y x_cy / x_cz``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from teletwin.errors import CameraError
from teletwin.geometry import SE3

__all__ = ["Camera", "Intrinsics", "Projection"]

FloatArray = npt.NDArray[np.float64]


def _ro(a: npt.ArrayLike) -> FloatArray:
    out = np.array(a, dtype=np.float64)
    out.flags.writeable = False
    return out


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels and the image size.

    Attributes:
        fx, fy: focal lengths, px.
        cx, cy: principal point, px.
        width, height: image size, px.
        distortion: (5,) OpenCV coefficients k1 k2 p1 p2 k3.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    distortion: FloatArray = field(default_factory=lambda: _ro(np.zeros(5)))
    _distorted: bool = field(init=False, repr=False, compare=False, default=False)

    def __post_init__(self) -> None:
        for name in ("fx", "fy", "cx", "cy"):
            v = getattr(self, name)
            if not np.isfinite(v):
                raise CameraError(f"intrinsics.{name} must be finite, got {v}")
        if self.fx <= 0 or self.fy <= 0:
            raise CameraError(f"focal lengths must be > 0 px, got fx={self.fx}, fy={self.fy}")
        if self.width <= 0 or self.height <= 0:
            raise CameraError(f"image size must be > 0 px, got {self.width}x{self.height}")
        d = np.asarray(self.distortion, dtype=np.float64).reshape(-1)
        if d.shape != (5,) or not np.all(np.isfinite(d)):
            raise CameraError(f"distortion must be 5 finite numbers k1 k2 p1 p2 k3, got {d}")
        object.__setattr__(self, "distortion", _ro(d))
        object.__setattr__(self, "_distorted", bool(np.any(d != 0.0)))

    @staticmethod
    def from_fov(width: int, height: int, fovy_rad: float) -> Intrinsics:
        f = 0.5 * height / np.tan(0.5 * fovy_rad)
        return Intrinsics(f, f, (width - 1) / 2.0, (height - 1) / 2.0, width, height)

    @property
    def K(self) -> FloatArray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def has_distortion(self) -> bool:
        return self._distorted

    def distort(self, xy: FloatArray) -> FloatArray:
        """Normalised (..., 2) → distorted normalised (..., 2)."""
        k1, k2, p1, p2, k3 = self.distortion
        x, y = xy[..., 0], xy[..., 1]
        r2 = x * x + y * y
        radial = 1 + k1 * r2 + k2 * r2 * r2 + k3 * r2 * r2 * r2
        xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        return np.stack([xd, yd], axis=-1)

    def undistort(self, xy_distorted: FloatArray, *, iterations: int = 20) -> FloatArray:
        """Distorted normalised (..., 2) → normalised, by fixed-point iteration."""
        if not self.has_distortion:
            return np.asarray(xy_distorted, dtype=np.float64)
        xy = np.array(xy_distorted, dtype=np.float64)
        for _ in range(iterations):
            xy = xy + (xy_distorted - self.distort(xy))
        return xy

    def project_camera(self, p_camera: npt.ArrayLike) -> FloatArray:
        """Points in the camera frame (..., 3), metres → pixels (..., 2). z must be > 0."""
        p = np.asarray(p_camera, dtype=np.float64)
        xy = p[..., :2] / p[..., 2:3]
        if self._distorted:
            xy = self.distort(xy)
        return xy * np.array([self.fx, self.fy]) + np.array([self.cx, self.cy])

    def rays(self, pixels: npt.ArrayLike) -> FloatArray:
        """Pixels (..., 2) → camera-frame ray directions (..., 3) with z = 1."""
        uv = np.asarray(pixels, dtype=np.float64)
        xy = np.stack([(uv[..., 0] - self.cx) / self.fx, (uv[..., 1] - self.cy) / self.fy], -1)
        xy = self.undistort(xy)
        return np.concatenate([xy, np.ones((*xy.shape[:-1], 1))], axis=-1)

    def inside(self, pixels: npt.ArrayLike, *, margin_px: float = 0.0) -> npt.NDArray[np.bool_]:
        """Whether pixels (..., 2) fall inside the image (pixel centres at integers)."""
        uv = np.asarray(pixels, dtype=np.float64)
        return (
            (uv[..., 0] >= -0.5 + margin_px)
            & (uv[..., 0] <= self.width - 0.5 - margin_px)
            & (uv[..., 1] >= -0.5 + margin_px)
            & (uv[..., 1] <= self.height - 0.5 - margin_px)
        )


@dataclass(frozen=True)
class Projection:
    """Points projected into one camera.

    Attributes:
        pixels: (N, 2) px; NaN where the point is behind the camera.
        depth_m: (N,) z in the camera frame, metres.
        in_front: (N,) bool, z > near plane.
        in_image: (N,) bool, in front and inside the image.
    """

    pixels: FloatArray
    depth_m: FloatArray
    in_front: npt.NDArray[np.bool_]
    in_image: npt.NDArray[np.bool_]


@dataclass(frozen=True)
class Camera:
    """A named camera: intrinsics plus its mount pose ``T_world_camera``."""

    name: str
    intrinsics: Intrinsics
    T_world_camera: SE3
    near_m: float = 0.01

    @property
    def T_camera_world(self) -> SE3:
        return self.T_world_camera.inverse()

    @property
    def position_world(self) -> FloatArray:
        return self.T_world_camera.translation()

    @property
    def optical_axis_world(self) -> FloatArray:
        """Unit vector of the line of sight (camera +z) in the world frame."""
        return self.T_world_camera.rotation().apply(np.array([0.0, 0.0, 1.0]))

    def to_camera(self, p_world: npt.ArrayLike) -> FloatArray:
        return self.T_camera_world.apply(np.asarray(p_world, dtype=np.float64))

    def project(self, p_world: npt.ArrayLike) -> Projection:
        """World points (N, 3) → :class:`Projection`."""
        p_camera = np.atleast_2d(self.to_camera(p_world))
        z = p_camera[:, 2]
        in_front = z > self.near_m
        safe = np.where(in_front[:, None], p_camera, np.array([0.0, 0.0, 1.0]))
        pixels = self.intrinsics.project_camera(safe)
        pixels[~in_front] = np.nan
        in_image = in_front & self.intrinsics.inside(np.nan_to_num(pixels, nan=-1e9))
        return Projection(pixels=pixels, depth_m=z, in_front=in_front, in_image=in_image)

    def project_pixels(self, p_world: npt.ArrayLike) -> FloatArray:
        """World points (N, 3) → pixels (N, 2), with no checks (used inside solvers)."""
        return self.intrinsics.project_camera(self.to_camera(p_world))

    def back_project(self, pixels: npt.ArrayLike, depth_m: npt.ArrayLike) -> FloatArray:
        """Pixels (..., 2) and camera-z depth (...,) → world points (..., 3)."""
        d = np.asarray(depth_m, dtype=np.float64)
        p_camera = self.intrinsics.rays(pixels) * d[..., None]
        return self.T_world_camera.apply(p_camera)

    def look_direction_world(self, pixels: npt.ArrayLike) -> FloatArray:
        """Unit ray directions (..., 3) in the world frame through pixels (..., 2)."""
        r = self.intrinsics.rays(pixels)
        r = r / np.linalg.norm(r, axis=-1, keepdims=True)
        return self.T_world_camera.rotation().apply(r)
