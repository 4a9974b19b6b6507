"""The built-in missions and their steps."""

from teletwin.missions.lever_calibration import (
    LEVER_POSE,
    PoseError,
    line_of_sight,
    pose_error,
    run_lever_calibration,
)

__all__ = ["LEVER_POSE", "PoseError", "line_of_sight", "pose_error", "run_lever_calibration"]
