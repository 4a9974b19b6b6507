"""The built-in missions (smoke-lever, space-ball), their runtime and their runner."""

from teletwin.missions.common import MissionSettings
from teletwin.missions.pose_error import LEVER_POSE, PoseError, line_of_sight, pose_error
from teletwin.missions.runner import MISSIONS, run_missions
from teletwin.missions.runtime import Session, SessionConfig
from teletwin.missions.smoke_lever import run_smoke_lever
from teletwin.missions.space_ball import run_space_ball

__all__ = [
    "LEVER_POSE",
    "MISSIONS",
    "MissionSettings",
    "PoseError",
    "Session",
    "SessionConfig",
    "line_of_sight",
    "pose_error",
    "run_missions",
    "run_smoke_lever",
    "run_space_ball",
]
