"""Point clouds: depth image → organised cloud by pinhole back-projection.

A :class:`Cloud` holds only valid points, flat, and — when it came from an image — the pixel
each point came from (``rows``, ``cols``), the image size and the sensor's intrinsics, so that
neighbourhoods can be found in the pixel grid and each point's ray is known. Every point has
a depth σ (Kinect v1 model by default). Points are in the sensor frame (OpenCV: x right,
y down, z forward), metres, sensor origin at 0.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from teletwin.camera import Intrinsics, sigma_z_total_m
from teletwin.errors import PerceptionError

__all__ = ["Cloud", "depth_to_cloud", "sanitize_depth"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int32]


def _ro(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


@dataclass(frozen=True, eq=False)
class Cloud:
    """A point cloud, organised (with pixel indices) or not.

    Attributes:
        points: (N, 3) float64, metres, sensor frame.
        sigma_z_m: (N,) float64 depth σ of each point, metres.
        rows, cols: (N,) int32 pixel of each point, or None for an unorganised cloud.
        image_shape: (H, W) of the source image, or None.
        intrinsics: the sensor's pinhole model, or None.
        rgb: (N, 3) uint8 colour, or None.
    """

    points: FloatArray
    sigma_z_m: FloatArray
    rows: IntArray | None = None
    cols: IntArray | None = None
    image_shape: tuple[int, int] | None = None
    intrinsics: Intrinsics | None = None
    rgb: npt.NDArray[np.uint8] | None = None

    def __post_init__(self) -> None:
        p = np.asarray(self.points, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 3:
            raise PerceptionError(f"cloud points must be (N, 3), got shape {p.shape}")
        if not np.all(np.isfinite(p)):
            bad = int(np.count_nonzero(~np.all(np.isfinite(p), axis=1)))
            raise PerceptionError(f"cloud has {bad} point(s) with NaN or inf coordinates")
        s = np.asarray(self.sigma_z_m, dtype=np.float64).reshape(-1)
        if s.shape != (len(p),) or not np.all(s > 0):
            raise PerceptionError(f"sigma_z_m must be (N,) positive, got shape {s.shape}")
        object.__setattr__(self, "points", _ro(p))
        object.__setattr__(self, "sigma_z_m", _ro(s))
        if (self.rows is None) != (self.cols is None) or (
            self.rows is not None and self.image_shape is None
        ):
            raise PerceptionError("an organised cloud needs rows, cols and image_shape together")
        for name in ("rows", "cols"):
            a = getattr(self, name)
            if a is not None:
                a = np.asarray(a, dtype=np.int32).reshape(-1)
                if a.shape != (len(p),):
                    raise PerceptionError(f"cloud {name} must be (N,), got shape {a.shape}")
                object.__setattr__(self, name, _ro(a))
        if self.rgb is not None:
            c = np.asarray(self.rgb, dtype=np.uint8)
            if c.shape != (len(p), 3):
                raise PerceptionError(f"cloud rgb must be (N, 3) uint8, got shape {c.shape}")
            object.__setattr__(self, "rgb", _ro(c))

    def __len__(self) -> int:
        return len(self.points)

    @property
    def is_organised(self) -> bool:
        return self.rows is not None

    def select(self, which: npt.ArrayLike) -> Cloud:
        """The sub-cloud at a boolean mask (N,) or an index array."""
        idx = np.asarray(which)
        return Cloud(
            points=self.points[idx],
            sigma_z_m=self.sigma_z_m[idx],
            rows=None if self.rows is None else self.rows[idx],
            cols=None if self.cols is None else self.cols[idx],
            image_shape=self.image_shape,
            intrinsics=self.intrinsics,
            rgb=None if self.rgb is None else self.rgb[idx],
        )

    def ray_directions(self, origin_m: npt.ArrayLike = (0.0, 0.0, 0.0)) -> FloatArray:
        """(N, 3) unit vectors from the sensor origin through each point."""
        d = self.points - np.asarray(origin_m, dtype=np.float64)
        n = np.linalg.norm(d, axis=1, keepdims=True)
        if np.any(n <= 0):
            raise PerceptionError("a cloud point lies at the sensor origin; its ray is undefined")
        return d / n

    @staticmethod
    def from_points(
        points: npt.ArrayLike,
        *,
        sigma_z: Callable[[FloatArray], FloatArray] = sigma_z_total_m,
        rgb: npt.ArrayLike | None = None,
    ) -> Cloud:
        """An unorganised cloud from (N, 3) points; σ from the depth model at each point's z."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        z = np.abs(p[:, 2]) if len(p) else np.zeros(0)
        sig = np.maximum(sigma_z(np.where(np.isfinite(z), z, 1.0)), 1e-9)
        return Cloud(points=p, sigma_z_m=sig, rgb=None if rgb is None else np.asarray(rgb))


def sanitize_depth(depth_m: npt.ArrayLike) -> npt.NDArray[np.float32]:
    """Depth image as float32 with every invalid pixel (≤ 0, NaN, inf) set to 0.

    Raises:
        PerceptionError: the image is not 2-D.
    """
    d = np.asarray(depth_m, dtype=np.float32)
    if d.ndim != 2:
        raise PerceptionError(f"depth image must be (H, W), got shape {d.shape}")
    bad = ~np.isfinite(d) | (d < 0)
    if np.any(bad):
        d = np.where(bad, np.float32(0.0), d)
    return d


def depth_to_cloud(
    depth_m: npt.ArrayLike,
    intrinsics: Intrinsics,
    *,
    mask: npt.ArrayLike | None = None,
    rgb: npt.ArrayLike | None = None,
    sigma_z: Callable[[FloatArray], FloatArray] = sigma_z_total_m,
) -> Cloud:
    """Back-project a depth image into an organised cloud (pinhole model, Zhu §3.2).

    ``p = z · K⁻¹ [u, v, 1]ᵀ`` for every pixel with valid depth (and inside ``mask``); lens
    distortion in ``intrinsics`` is undone on the ray.

    Args:
        depth_m: (H, W) depth along the optical axis, metres; 0, NaN or inf = invalid.
        intrinsics: the depth sensor's model; its size must match the image.
        mask: optional (H, W) bool, pixels to keep.
        rgb: optional (H, W, 3) uint8 registered colour.
        sigma_z: depth σ model, metres (Kinect v1 with quantisation by default).

    Returns:
        The organised cloud (possibly empty).

    Raises:
        PerceptionError: image size differs from the intrinsics or the mask/rgb shapes.
    """
    d = np.asarray(depth_m)
    if d.ndim != 2:
        raise PerceptionError(f"depth image must be (H, W), got shape {d.shape}")
    h, w = d.shape
    if (w, h) != (intrinsics.width, intrinsics.height):
        raise PerceptionError(
            f"depth image is {w}x{h} px but the intrinsics are for "
            f"{intrinsics.width}x{intrinsics.height} px"
        )
    if mask is not None:
        m = np.asarray(mask, dtype=bool)
        if m.shape != d.shape:
            raise PerceptionError(f"mask must be {d.shape}, got {m.shape}")
        rows, cols = np.nonzero(m)
        z = d[rows, cols].astype(np.float64)
        ok = np.isfinite(z) & (z > 0)  # gather first: only the masked pixels are checked
        rows, cols, z = rows[ok], cols[ok], z[ok]
    else:
        d = sanitize_depth(d)
        rows, cols = np.nonzero(d > 0)
        z = d[rows, cols].astype(np.float64)
    if intrinsics.has_distortion:
        ray = intrinsics.rays(np.stack([cols, rows], axis=1).astype(np.float64))
    else:
        ray = np.empty((len(z), 3))
        ray[:, 0] = (cols - intrinsics.cx) / intrinsics.fx
        ray[:, 1] = (rows - intrinsics.cy) / intrinsics.fy
        ray[:, 2] = 1.0
    colour = None
    if rgb is not None:
        c = np.asarray(rgb)
        if c.shape != (h, w, 3):
            raise PerceptionError(f"rgb must be ({h}, {w}, 3), got {c.shape}")
        colour = c[rows, cols].astype(np.uint8)
    return Cloud(
        points=ray * z[:, None],
        sigma_z_m=np.maximum(sigma_z(z), 1e-9),
        rows=rows.astype(np.int32),
        cols=cols.astype(np.int32),
        image_shape=(h, w),
        intrinsics=intrinsics,
        rgb=colour,
    )
