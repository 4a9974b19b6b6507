"""RGB-D perception (Zhu §3): depth → cloud → bilateral → HSL hue → radius outliers → RANSAC.

Public surface, one concept per module:

- :mod:`~teletwin.perception.cloud` — :class:`Cloud`, ``depth_to_cloud``;
- :mod:`~teletwin.perception.normals` (k-NN PCA, grid differences) and
  :mod:`~teletwin.perception.integral_normals` (PCL's integral-image covariance normals);
- :mod:`~teletwin.perception.bilateral`, :mod:`~teletwin.perception.hue`,
  :mod:`~teletwin.perception.outliers` — the filters;
- :mod:`~teletwin.perception.ransac` — batched MSAC; :mod:`~teletwin.perception.fit` —
  ``fit_sphere``, ``fit_plane``, ``fit_cylinder`` returning frozen results;
- :mod:`~teletwin.perception.pipeline` — ``perceive_ball`` on an RGB-D frame;
  :mod:`~teletwin.perception.reconstruct` — ``BallEstimate`` in the world, ``parameter_updates``;
- :mod:`~teletwin.perception.cloud_io` — PCD / PLY / XYZ / NPY files (the formats in
  :mod:`~teletwin.perception.pcd` and :mod:`~teletwin.perception.ply`, what they share in
  :mod:`~teletwin.perception.cloud_file`, the LZF of ``binary_compressed`` in
  :mod:`~teletwin.perception.lzf`);
- :mod:`~teletwin.perception.synthetic` — ray-cast test frames;
- :mod:`~teletwin.perception.icp` — robust point-to-plane ICP of a known model surface;
- :mod:`~teletwin.perception.tsdf` — TSDF fusion of depth frames, its surface
  (:mod:`~teletwin.perception.tsdf_mesh`) and signed distance
  (:mod:`~teletwin.perception.tsdf_distance`).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from teletwin.perception.bilateral import bilateral_depth, bilateral_depth_roi
    from teletwin.perception.cloud import Cloud, depth_to_cloud
    from teletwin.perception.cloud_io import CloudFile, read_cloud, write_cloud
    from teletwin.perception.fit import fit_cylinder, fit_plane, fit_sphere
    from teletwin.perception.hue import hue_mask, rgb_to_hsl
    from teletwin.perception.icp import IcpOptions, IcpResult, icp_point_to_plane, sample_surface
    from teletwin.perception.integral_normals import integral_image_normals
    from teletwin.perception.normals import estimate_normals
    from teletwin.perception.outliers import radius_outlier_mask
    from teletwin.perception.pipeline import (
        BallPipelineOptions,
        PerceptionResult,
        ball_from_mask,
        perceive_ball,
    )
    from teletwin.perception.reconstruct import BallEstimate, ball_estimate, parameter_updates
    from teletwin.perception.results import CylinderFit, PlaneFit, PrimitiveFit, SphereFit
    from teletwin.perception.tsdf import IntegrationStats, TsdfField, TsdfVolume, kinect_weight
    from teletwin.perception.tsdf_distance import (
        SignedDistance,
        signed_distance,
        signed_distance_at,
    )
    from teletwin.perception.tsdf_mesh import TsdfMesh, extract_mesh

# public name → module that defines it; imported on first use (PEP 562) so that ``teletwin fit``
# on a small file loads neither OpenCV (the image filters) nor SciPy (neighbour searches).
_WHERE = {
    "bilateral_depth": "bilateral",
    "bilateral_depth_roi": "bilateral",
    "Cloud": "cloud",
    "depth_to_cloud": "cloud",
    "CloudFile": "cloud_io",
    "read_cloud": "cloud_io",
    "write_cloud": "cloud_io",
    "fit_cylinder": "fit",
    "fit_plane": "fit",
    "fit_sphere": "fit",
    "hue_mask": "hue",
    "rgb_to_hsl": "hue",
    "estimate_normals": "normals",
    "integral_image_normals": "integral_normals",
    "IcpOptions": "icp",
    "IcpResult": "icp",
    "icp_point_to_plane": "icp",
    "sample_surface": "icp",
    "radius_outlier_mask": "outliers",
    "BallPipelineOptions": "pipeline",
    "PerceptionResult": "pipeline",
    "ball_from_mask": "pipeline",
    "perceive_ball": "pipeline",
    "BallEstimate": "reconstruct",
    "ball_estimate": "reconstruct",
    "parameter_updates": "reconstruct",
    "CylinderFit": "results",
    "PlaneFit": "results",
    "PrimitiveFit": "results",
    "SphereFit": "results",
    "IntegrationStats": "tsdf",
    "TsdfField": "tsdf",
    "TsdfVolume": "tsdf",
    "kinect_weight": "tsdf",
    "SignedDistance": "tsdf_distance",
    "signed_distance": "tsdf_distance",
    "signed_distance_at": "tsdf_distance",
    "TsdfMesh": "tsdf_mesh",
    "extract_mesh": "tsdf_mesh",
}

__all__ = [
    "BallEstimate",
    "BallPipelineOptions",
    "Cloud",
    "CloudFile",
    "CylinderFit",
    "IcpOptions",
    "IcpResult",
    "IntegrationStats",
    "PerceptionResult",
    "PlaneFit",
    "PrimitiveFit",
    "SignedDistance",
    "SphereFit",
    "TsdfField",
    "TsdfMesh",
    "TsdfVolume",
    "ball_estimate",
    "ball_from_mask",
    "bilateral_depth",
    "bilateral_depth_roi",
    "depth_to_cloud",
    "estimate_normals",
    "extract_mesh",
    "fit_cylinder",
    "fit_plane",
    "fit_sphere",
    "hue_mask",
    "icp_point_to_plane",
    "integral_image_normals",
    "kinect_weight",
    "parameter_updates",
    "perceive_ball",
    "radius_outlier_mask",
    "read_cloud",
    "rgb_to_hsl",
    "sample_surface",
    "signed_distance",
    "signed_distance_at",
    "write_cloud",
]


def __getattr__(name: str) -> Any:
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module 'teletwin.perception' has no attribute {name!r}")
    return getattr(importlib.import_module(f"teletwin.perception.{module}"), name)


def __dir__() -> list[str]:
    return __all__
