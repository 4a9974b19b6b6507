"""Frozen results of primitive fits: parameters, inliers, rms and σ of each parameter.

The three results share :class:`PrimitiveFit`: the inlier mask over the input cloud, the rms,
the RANSAC sample count, how many points the fit used (a large cloud is fitted on a seeded
subsample, see :mod:`teletwin.perception.fit`), warnings, and one ``to_dict``. Each subclass
only names its parameters and their σ (:meth:`PrimitiveFit.parameters`).

A σ is ``inf`` when the points cannot determine it — as many points as parameters fit exactly
whatever the noise, so their residual says nothing of it; such a fit carries a warning. In
``to_dict`` (JSON) an infinite σ is ``null``.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
import numpy.typing as npt

__all__ = ["CylinderFit", "PlaneFit", "PrimitiveFit", "SphereFit"]

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
Value = float | list[float]


def _ro(a: npt.ArrayLike, dtype: type = np.float64) -> np.ndarray:
    out = np.array(a, dtype=dtype)
    out.flags.writeable = False
    return out


def _json(v: float | FloatArray) -> Value | None:
    """A float or list for JSON; non-finite σ become None (``null``: JSON has no infinity)."""
    a = np.asarray(v, dtype=np.float64)
    if a.ndim == 0:
        x = float(a)
        return x if math.isfinite(x) else None
    return [float(x) if math.isfinite(x) else None for x in a]  # type: ignore[misc]


@dataclass(frozen=True, eq=False, kw_only=True)
class PrimitiveFit(ABC):
    """What every primitive fit reports besides its parameters.

    Attributes:
        inliers: (N,) bool over the input cloud.
        rms_m: rms point-to-surface distance of the inliers, metres.
        iterations: RANSAC samples drawn.
        n_fitted: points the search and refinement used (fewer than N for a subsampled cloud;
            0 = all of them).
        warnings: what the caller should know (an undetermined σ, …), one sentence each.
    """

    model: ClassVar[str] = ""
    _arrays: ClassVar[tuple[str, ...]] = ()

    inliers: BoolArray
    rms_m: float
    iterations: int
    n_fitted: int = 0
    warnings: tuple[str, ...] = field(default=())

    def __post_init__(self) -> None:
        for name in self._arrays:
            object.__setattr__(self, name, _ro(getattr(self, name)))
        object.__setattr__(self, "inliers", _ro(self.inliers, bool))
        object.__setattr__(self, "warnings", tuple(self.warnings))

    @property
    def n_inliers(self) -> int:
        return int(np.count_nonzero(self.inliers))

    @property
    def n_points(self) -> int:
        """Points of the input cloud."""
        return len(self.inliers)

    @property
    def determined(self) -> bool:
        """Every σ is finite (the points determine every parameter)."""
        return all(np.all(np.isfinite(s)) for _, s in self.parameters().values())

    @abstractmethod
    def parameters(self) -> dict[str, tuple[float | FloatArray, float | FloatArray]]:
        """JSON key → (value, σ) of each parameter."""

    def to_dict(self) -> dict[str, object]:
        """JSON-ready summary (the CLI's ``fit … --json`` output)."""
        params = self.parameters()
        return {
            "model": self.model,
            **{k: _json(v) for k, (v, _) in params.items()},
            "inliers": self.n_inliers,
            "rms": float(self.rms_m),
            "sigma": {k: _json(s) for k, (_, s) in params.items()},
            "points": {"total": self.n_points, "fitted": self.n_fitted or self.n_points},
            "warnings": list(self.warnings),
        }


@dataclass(frozen=True, eq=False, kw_only=True)
class SphereFit(PrimitiveFit):
    """A fitted sphere.

    Attributes:
        center_m: (3,) center, metres, in the cloud's frame.
        radius_m: radius, metres.
        center_sigma_m: (3,) 1-σ of the center coordinates, metres.
        radius_sigma_m: 1-σ of the radius, metres.
        covariance: (4, 4) covariance of (cx, cy, cz, r), m².
    """

    model: ClassVar[str] = "sphere"
    _arrays: ClassVar[tuple[str, ...]] = ("center_m", "center_sigma_m", "covariance")

    center_m: FloatArray
    radius_m: float
    center_sigma_m: FloatArray
    radius_sigma_m: float
    covariance: FloatArray

    def parameters(self) -> dict[str, tuple[float | FloatArray, float | FloatArray]]:
        return {
            "center": (self.center_m, self.center_sigma_m),
            "radius": (self.radius_m, self.radius_sigma_m),
        }


@dataclass(frozen=True, eq=False, kw_only=True)
class PlaneFit(PrimitiveFit):
    """A fitted plane ``n·p + d = 0`` with unit normal n (pointing toward the sensor origin).

    Attributes:
        normal: (3,) unit normal.
        d_m: offset d, metres (distance of the origin from the plane, signed).
        normal_sigma: (3,) 1-σ of the normal components.
        d_sigma_m: 1-σ of d, metres.
    """

    model: ClassVar[str] = "plane"
    _arrays: ClassVar[tuple[str, ...]] = ("normal", "normal_sigma")

    normal: FloatArray
    d_m: float
    normal_sigma: FloatArray
    d_sigma_m: float

    def parameters(self) -> dict[str, tuple[float | FloatArray, float | FloatArray]]:
        return {"normal": (self.normal, self.normal_sigma), "d": (self.d_m, self.d_sigma_m)}


@dataclass(frozen=True, eq=False, kw_only=True)
class CylinderFit(PrimitiveFit):
    """A fitted infinite cylinder: axis through ``axis_point_m`` along ``axis_direction``.

    Attributes:
        axis_point_m: (3,) point of the axis closest to the inliers' centroid, metres.
        axis_direction: (3,) unit axis direction.
        radius_m: radius, metres.
        axis_point_sigma_m: (3,) 1-σ of the axis point, metres.
        axis_direction_sigma: (3,) 1-σ of the direction components.
        radius_sigma_m: 1-σ of the radius, metres.
    """

    model: ClassVar[str] = "cylinder"
    _arrays: ClassVar[tuple[str, ...]] = (
        "axis_point_m",
        "axis_direction",
        "axis_point_sigma_m",
        "axis_direction_sigma",
    )

    axis_point_m: FloatArray
    axis_direction: FloatArray
    radius_m: float
    axis_point_sigma_m: FloatArray
    axis_direction_sigma: FloatArray
    radius_sigma_m: float

    def parameters(self) -> dict[str, tuple[float | FloatArray, float | FloatArray]]:
        return {
            "axis_point": (self.axis_point_m, self.axis_point_sigma_m),
            "axis_direction": (self.axis_direction, self.axis_direction_sigma),
            "radius": (self.radius_m, self.radius_sigma_m),
        }
