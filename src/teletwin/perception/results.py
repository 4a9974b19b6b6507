"""Frozen results of primitive fits: parameters, inliers, rms and σ of each parameter."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

__all__ = ["CylinderFit", "PlaneFit", "SphereFit"]

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


def _ro(a: npt.ArrayLike, dtype: type = np.float64) -> np.ndarray:
    out = np.array(a, dtype=dtype)
    out.flags.writeable = False
    return out


@dataclass(frozen=True, eq=False)
class SphereFit:
    """A fitted sphere.

    Attributes:
        center_m: (3,) centre, metres, in the cloud's frame.
        radius_m: radius, metres.
        center_sigma_m: (3,) 1-σ of the centre coordinates, metres.
        radius_sigma_m: 1-σ of the radius, metres.
        covariance: (4, 4) covariance of (cx, cy, cz, r), m².
        inliers: (N,) bool over the input cloud.
        rms_m: rms point-to-surface distance of the inliers, metres.
        iterations: RANSAC samples drawn.
    """

    center_m: FloatArray
    radius_m: float
    center_sigma_m: FloatArray
    radius_sigma_m: float
    covariance: FloatArray
    inliers: BoolArray
    rms_m: float
    iterations: int

    def __post_init__(self) -> None:
        object.__setattr__(self, "center_m", _ro(self.center_m))
        object.__setattr__(self, "center_sigma_m", _ro(self.center_sigma_m))
        object.__setattr__(self, "covariance", _ro(self.covariance))
        object.__setattr__(self, "inliers", _ro(self.inliers, bool))

    @property
    def n_inliers(self) -> int:
        return int(np.count_nonzero(self.inliers))

    def to_dict(self) -> dict[str, object]:
        """JSON-ready summary (the CLI's ``fit sphere --json`` output)."""
        cs = self.center_sigma_m
        return {
            "model": "sphere",
            "center": [float(v) for v in self.center_m],
            "radius": float(self.radius_m),
            "inliers": self.n_inliers,
            "rms": float(self.rms_m),
            "sigma": {
                "center": [float(v) for v in cs],
                "radius": float(self.radius_sigma_m),
            },
        }


@dataclass(frozen=True, eq=False)
class PlaneFit:
    """A fitted plane ``n·p + d = 0`` with unit normal n (pointing toward the sensor origin).

    Attributes:
        normal: (3,) unit normal.
        d_m: offset d, metres (distance of the origin from the plane, signed).
        normal_sigma: (3,) 1-σ of the normal components.
        d_sigma_m: 1-σ of d, metres.
        inliers: (N,) bool over the input cloud.
        rms_m: rms point-to-plane distance of the inliers, metres.
        iterations: RANSAC samples drawn.
    """

    normal: FloatArray
    d_m: float
    normal_sigma: FloatArray
    d_sigma_m: float
    inliers: BoolArray
    rms_m: float
    iterations: int

    def __post_init__(self) -> None:
        object.__setattr__(self, "normal", _ro(self.normal))
        object.__setattr__(self, "normal_sigma", _ro(self.normal_sigma))
        object.__setattr__(self, "inliers", _ro(self.inliers, bool))

    @property
    def n_inliers(self) -> int:
        return int(np.count_nonzero(self.inliers))

    def to_dict(self) -> dict[str, object]:
        return {
            "model": "plane",
            "normal": [float(v) for v in self.normal],
            "d": float(self.d_m),
            "inliers": self.n_inliers,
            "rms": float(self.rms_m),
            "sigma": {
                "normal": [float(v) for v in self.normal_sigma],
                "d": float(self.d_sigma_m),
            },
        }


@dataclass(frozen=True, eq=False)
class CylinderFit:
    """A fitted infinite cylinder: axis through ``axis_point_m`` along ``axis_direction``.

    Attributes:
        axis_point_m: (3,) point of the axis closest to the inliers' centroid, metres.
        axis_direction: (3,) unit axis direction.
        radius_m: radius, metres.
        axis_point_sigma_m: (3,) 1-σ of the axis point, metres.
        axis_direction_sigma: (3,) 1-σ of the direction components.
        radius_sigma_m: 1-σ of the radius, metres.
        inliers: (N,) bool over the input cloud.
        rms_m: rms point-to-surface distance of the inliers, metres.
        iterations: RANSAC samples drawn.
    """

    axis_point_m: FloatArray
    axis_direction: FloatArray
    radius_m: float
    axis_point_sigma_m: FloatArray
    axis_direction_sigma: FloatArray
    radius_sigma_m: float
    inliers: BoolArray
    rms_m: float
    iterations: int

    def __post_init__(self) -> None:
        for name in ("axis_point_m", "axis_direction", "axis_point_sigma_m"):
            object.__setattr__(self, name, _ro(getattr(self, name)))
        object.__setattr__(self, "axis_direction_sigma", _ro(self.axis_direction_sigma))
        object.__setattr__(self, "inliers", _ro(self.inliers, bool))

    @property
    def n_inliers(self) -> int:
        return int(np.count_nonzero(self.inliers))

    def to_dict(self) -> dict[str, object]:
        return {
            "model": "cylinder",
            "axis_point": [float(v) for v in self.axis_point_m],
            "axis_direction": [float(v) for v in self.axis_direction],
            "radius": float(self.radius_m),
            "inliers": self.n_inliers,
            "rms": float(self.rms_m),
            "sigma": {
                "axis_point": [float(v) for v in self.axis_point_sigma_m],
                "axis_direction": [float(v) for v in self.axis_direction_sigma],
                "radius": float(self.radius_sigma_m),
            },
        }
