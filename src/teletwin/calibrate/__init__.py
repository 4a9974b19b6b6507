"""Model-based image measurement: clicked correspondences → scene parameters (Oyama §3)."""

from teletwin.calibrate.clicks import simulate_clicks
from teletwin.calibrate.correspondences import (
    Correspondence,
    Correspondences,
    load_correspondences,
    parse_correspondences,
    save_correspondences,
)
from teletwin.calibrate.lm import LMResult, levenberg_marquardt, numerical_jacobian
from teletwin.calibrate.model import MeasurementModel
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
    "MAX_RESIDUAL_SCALE",
    "MAX_STARTS",
    "PRIOR_LIMIT_SIGMA",
    "CalibrationResult",
    "Correspondence",
    "Correspondences",
    "Covariance",
    "LMResult",
    "MeasurementModel",
    "ParameterEstimate",
    "PointResidual",
    "StartOutcome",
    "Unobservable",
    "analyse",
    "calibrate",
    "levenberg_marquardt",
    "load_correspondences",
    "numerical_jacobian",
    "parse_correspondences",
    "save_correspondences",
    "simulate_clicks",
]
