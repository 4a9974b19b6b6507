"""RGB-D perception (Zhu §3): depth → cloud → bilateral → HSL hue → radius outliers → RANSAC.

Public surface, one concept per module:

- :mod:`~teletwin.perception.kinect` — Kinect v1 noise (``sigma_z_m``, ``add_kinect_noise``);
- :mod:`~teletwin.perception.cloud` — :class:`Cloud`, ``depth_to_cloud``;
- :mod:`~teletwin.perception.bilateral`, :mod:`~teletwin.perception.hue`,
  :mod:`~teletwin.perception.outliers` — the filters;
- :mod:`~teletwin.perception.ransac` — batched MSAC; :mod:`~teletwin.perception.fit` —
  ``fit_sphere`` (and plane, cylinder) returning frozen results;
- :mod:`~teletwin.perception.synthetic` — ray-cast test frames.
"""

from teletwin.perception.bilateral import bilateral_depth, bilateral_depth_roi
from teletwin.perception.cloud import Cloud, depth_to_cloud
from teletwin.perception.fit import fit_sphere
from teletwin.perception.hue import hue_mask, rgb_to_hsl
from teletwin.perception.kinect import add_kinect_noise, sigma_z_m
from teletwin.perception.outliers import radius_outlier_mask
from teletwin.perception.results import CylinderFit, PlaneFit, SphereFit

__all__ = [
    "Cloud",
    "CylinderFit",
    "PlaneFit",
    "SphereFit",
    "add_kinect_noise",
    "bilateral_depth",
    "bilateral_depth_roi",
    "depth_to_cloud",
    "fit_sphere",
    "hue_mask",
    "radius_outlier_mask",
    "rgb_to_hsl",
    "sigma_z_m",
]
