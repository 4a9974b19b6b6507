"""Reconstruction: a fitted sphere becomes the twin's ball, in the world frame, with σ.

The fit lives in the sensor frame; with the sensor's pose ``T_world_sensor`` the center maps
as ``c_w = R c_s + t`` and its covariance as ``Σ_w = R Σ_s Rᵀ`` (the radius is frame-free;
its cross-covariance with the center rotates with R). :func:`parameter_updates` turns the
estimate into the scene's named parameters (``ball.position.x`` … ``ball.radius``), the plain
form the twin applies.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from teletwin.errors import PerceptionError
from teletwin.geometry import SE3
from teletwin.perception.results import SphereFit

__all__ = ["BallEstimate", "ball_estimate", "parameter_updates"]

FloatArray = npt.NDArray[np.float64]


def _ro(a: npt.ArrayLike) -> FloatArray:
    out = np.array(a, dtype=np.float64)
    out.flags.writeable = False
    return out


@dataclass(frozen=True, eq=False)
class BallEstimate:
    """A ball seen by the RGB-D sensor, in the world frame.

    Attributes:
        center_world_m: (3,) center, metres, world frame.
        radius_m: radius, metres.
        center_sigma_world_m: (3,) 1-σ of the world center coordinates, metres.
        radius_sigma_m: 1-σ of the radius, metres.
        covariance_world: (4, 4) covariance of (cx, cy, cz, r) in the world frame, m².
        n_inliers: points that supported the fit.
        rms_m: rms point-to-surface distance of those points, metres.
    """

    center_world_m: FloatArray
    radius_m: float
    center_sigma_world_m: FloatArray
    radius_sigma_m: float
    covariance_world: FloatArray
    n_inliers: int
    rms_m: float

    def __post_init__(self) -> None:
        for name in ("center_world_m", "center_sigma_world_m", "covariance_world"):
            object.__setattr__(self, name, _ro(getattr(self, name)))


def ball_estimate(fit: SphereFit, T_world_sensor: SE3) -> BallEstimate:
    """Express a sphere fitted in the sensor frame as a ball in the world frame.

    Args:
        fit: sphere fitted to points in the sensor frame.
        T_world_sensor: the sensor's pose (maps sensor coordinates to world).

    Raises:
        PerceptionError: the pose is a batch rather than one pose.
    """
    if T_world_sensor.batch_shape != ():
        raise PerceptionError(
            f"T_world_sensor must be a single pose, got batch {T_world_sensor.batch_shape}"
        )
    R = T_world_sensor.rotation().as_matrix()
    A = np.eye(4)
    A[:3, :3] = R
    cov_w = A @ fit.covariance @ A.T
    return BallEstimate(
        center_world_m=T_world_sensor.apply(fit.center_m),
        radius_m=fit.radius_m,
        center_sigma_world_m=np.sqrt(np.maximum(np.diag(cov_w)[:3], 0.0)),
        radius_sigma_m=fit.radius_sigma_m,
        covariance_world=cov_w,
        n_inliers=fit.n_inliers,
        rms_m=fit.rms_m,
    )


def parameter_updates(estimate: BallEstimate, *, name: str = "ball") -> dict[str, dict[str, float]]:
    """Named-parameter updates for the twin: ``{"ball.position.x": {"value": v, "sigma": s}…}``.

    Args:
        estimate: the ball in the world frame.
        name: the scene object's name (the part before the first dot).

    Returns:
        A plain dict with ``<name>.position.x/y/z`` and ``<name>.radius``, metres.

    Raises:
        PerceptionError: ``name`` is empty or contains a dot.
    """
    if not name or "." in name:
        raise PerceptionError(f"object name must be non-empty without dots, got {name!r}")
    c, s = estimate.center_world_m, estimate.center_sigma_world_m
    out = {
        f"{name}.position.{axis}": {"value": float(c[i]), "sigma": float(s[i])}
        for i, axis in enumerate("xyz")
    }
    out[f"{name}.radius"] = {"value": estimate.radius_m, "sigma": estimate.radius_sigma_m}
    return out
