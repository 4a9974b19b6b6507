"""The built-in missions (smoke-lever, space-ball), their registry, runtime and runner.

The registry (:mod:`~teletwin.missions.registry`) is imported with the package; everything
else on first use, so ``teletwin --help`` and the CLI's choices do not start MuJoCo.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

# Eager: its function ``pose_error`` shares the module's name, which a lazy import would
# let the submodule shadow.
from teletwin.missions.pose_error import LEVER_POSE, PoseError, line_of_sight, pose_error
from teletwin.missions.registry import (
    MISSIONS,
    THICK_SMOKE_BETA_PER_M,
    Mission,
    MissionDefaults,
    MissionName,
    SuccessRule,
    default_mission_names,
    get_mission,
    mission_names,
)

if TYPE_CHECKING:
    from teletwin.missions.common import AnySession, MissionSettings, park_plan
    from teletwin.missions.recording import SessionRecording
    from teletwin.missions.remote import RemoteSession, RemoteSite
    from teletwin.missions.replay import ReplayOutcome, replay_run
    from teletwin.missions.runner import run_missions, summarise_trials
    from teletwin.missions.runtime import Session, SessionConfig, TaskTruth, TruthLog
    from teletwin.missions.served_site import ServeConfig, ServedSite
    from teletwin.missions.site_recording import SiteTape, site_recording_path
    from teletwin.missions.site_server import SiteServer, SiteServerConfig
    from teletwin.missions.smoke_lever import run_smoke_lever
    from teletwin.missions.space_ball import run_space_ball

__all__ = [
    "LEVER_POSE",
    "MISSIONS",
    "THICK_SMOKE_BETA_PER_M",
    "AnySession",
    "Mission",
    "MissionDefaults",
    "MissionName",
    "MissionSettings",
    "PoseError",
    "RemoteSession",
    "RemoteSite",
    "ReplayOutcome",
    "ServeConfig",
    "ServedSite",
    "Session",
    "SessionConfig",
    "SessionRecording",
    "SiteServer",
    "SiteServerConfig",
    "SiteTape",
    "SuccessRule",
    "TaskTruth",
    "TruthLog",
    "default_mission_names",
    "get_mission",
    "line_of_sight",
    "mission_names",
    "park_plan",
    "pose_error",
    "replay_run",
    "run_missions",
    "run_smoke_lever",
    "run_space_ball",
    "site_recording_path",
    "summarise_trials",
]

_LAZY: dict[str, str] = {
    "AnySession": "common",
    "MissionSettings": "common",
    "RemoteSession": "remote",
    "RemoteSite": "remote",
    "ServeConfig": "served_site",
    "ServedSite": "served_site",
    "park_plan": "common",
    "ReplayOutcome": "replay",
    "replay_run": "replay",
    "run_missions": "runner",
    "summarise_trials": "runner",
    "Session": "runtime",
    "SessionConfig": "runtime",
    "SessionRecording": "recording",
    "TaskTruth": "runtime",
    "TruthLog": "runtime",
    "SiteServer": "site_server",
    "SiteServerConfig": "site_server",
    "SiteTape": "site_recording",
    "site_recording_path": "site_recording",
    "run_smoke_lever": "smoke_lever",
    "run_space_ball": "space_ball",
}


def __getattr__(name: str) -> Any:
    # PEP 562: the heavy modules load when one of their names is first asked for.
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'teletwin.missions' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"teletwin.missions.{module}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
