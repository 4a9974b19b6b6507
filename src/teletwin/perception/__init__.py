"""RGB-D perception (Zhu §3): depth → cloud → bilateral → HSL hue → radius outliers → RANSAC.

Public surface, one concept per module:

- :mod:`~teletwin.perception.cloud` — :class:`Cloud`, ``depth_to_cloud``;
- :mod:`~teletwin.perception.bilateral`, :mod:`~teletwin.perception.hue`,
  :mod:`~teletwin.perception.outliers` — the filters;
- :mod:`~teletwin.perception.ransac` — batched MSAC; :mod:`~teletwin.perception.fit` —
  ``fit_sphere``, ``fit_plane``, ``fit_cylinder`` returning frozen results;
- :mod:`~teletwin.perception.pipeline` — ``perceive_ball`` on an RGB-D frame;
  :mod:`~teletwin.perception.reconstruct` — ``BallEstimate`` in the world, ``parameter_updates``;
- :mod:`~teletwin.perception.cloud_io` — PCD / PLY / XYZ / NPY files;
- :mod:`~teletwin.perception.synthetic` — ray-cast test frames.
"""

from teletwin.perception.bilateral import bilateral_depth, bilateral_depth_roi
from teletwin.perception.cloud import Cloud, depth_to_cloud
from teletwin.perception.cloud_io import CloudFile, read_cloud, write_cloud
from teletwin.perception.fit import fit_cylinder, fit_plane, fit_sphere
from teletwin.perception.hue import hue_mask, rgb_to_hsl
from teletwin.perception.normals import estimate_normals
from teletwin.perception.outliers import radius_outlier_mask
from teletwin.perception.pipeline import (
    BallPipelineOptions,
    PerceptionResult,
    ball_from_mask,
    perceive_ball,
)
from teletwin.perception.reconstruct import BallEstimate, ball_estimate, parameter_updates
from teletwin.perception.results import CylinderFit, PlaneFit, SphereFit

__all__ = [
    "BallEstimate",
    "BallPipelineOptions",
    "Cloud",
    "CloudFile",
    "CylinderFit",
    "PerceptionResult",
    "PlaneFit",
    "SphereFit",
    "ball_estimate",
    "ball_from_mask",
    "bilateral_depth",
    "bilateral_depth_roi",
    "depth_to_cloud",
    "estimate_normals",
    "fit_cylinder",
    "fit_plane",
    "fit_sphere",
    "hue_mask",
    "parameter_updates",
    "perceive_ball",
    "radius_outlier_mask",
    "read_cloud",
    "rgb_to_hsl",
    "write_cloud",
]
