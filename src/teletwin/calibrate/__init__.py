"""Model-based image measurement: clicked correspondences → scene parameters (Oyama §3)."""

from teletwin.calibrate.clicks import simulate_clicks
from teletwin.calibrate.correspondences import (
    Correspondence,
    Correspondences,
    load_correspondences,
    parse_correspondences,
    save_correspondences,
)
from teletwin.calibrate.edges import EDGE_SIGMA_PX, EdgeOptions, EdgeSampler, calibrate_edges
from teletwin.calibrate.lm import LMResult, levenberg_marquardt, numerical_jacobian
from teletwin.calibrate.markers import (
    SIGMA_FLOOR_PX,
    MarkerDetections,
    detect_markers,
    marker_correspondences,
)
from teletwin.calibrate.model import MeasurementModel
from teletwin.calibrate.next_best import NextBest, next_best_point
from teletwin.calibrate.observability import Covariance, Unobservable, analyse
from teletwin.calibrate.solve import (
    MAX_RESIDUAL_SCALE,
    MAX_STARTS,
    PRIOR_LIMIT_SIGMA,
    CalibrationResult,
    ParameterEstimate,
    PointResidual,
    StartOutcome,
    calibrate,
)

__all__ = [
    "EDGE_SIGMA_PX",
    "MAX_RESIDUAL_SCALE",
    "MAX_STARTS",
    "PRIOR_LIMIT_SIGMA",
    "SIGMA_FLOOR_PX",
    "CalibrationResult",
    "Correspondence",
    "Correspondences",
    "Covariance",
    "EdgeOptions",
    "EdgeSampler",
    "LMResult",
    "MarkerDetections",
    "MeasurementModel",
    "NextBest",
    "ParameterEstimate",
    "PointResidual",
    "StartOutcome",
    "Unobservable",
    "analyse",
    "calibrate",
    "calibrate_edges",
    "detect_markers",
    "levenberg_marquardt",
    "load_correspondences",
    "marker_correspondences",
    "next_best_point",
    "numerical_jacobian",
    "parse_correspondences",
    "save_correspondences",
    "simulate_clicks",
]
