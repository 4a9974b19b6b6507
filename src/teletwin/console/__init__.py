"""The operator console in the browser (viser): what a person does where the demo's scripted
operator acts — the twin in 3D, the camera view in the paper's display modes, the calibration
workflow (Oyama §3.2), the force display (Zhu §5) and the link's status.

The logic is in plain modules (:mod:`~teletwin.console.pacing`,
:mod:`~teletwin.console.calibration`, :mod:`~teletwin.console.display`,
:mod:`~teletwin.console.image_plane`, :mod:`~teletwin.console.status`,
:mod:`~teletwin.console.session`); :mod:`~teletwin.console.app` and its panels are the thin
viser layer. Importing this package does not import viser: :class:`ConsoleApp` loads on
first use.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from teletwin.console.access import read_token_file
from teletwin.console.calibration import CalibrationWorkflow, min_pairs, result_markdown
from teletwin.console.display import DISPLAY_MODES, Compositor, DisplayMode, Marker, draw_markers
from teletwin.console.image_plane import ImagePlane, ViewerCamera, viewer_camera_for
from teletwin.console.listen import bind_warning, check_port_free
from teletwin.console.pacing import PaceReport, RealtimePacer
from teletwin.console.process import SessionProcess
from teletwin.console.recording import ConsoleTape, recording_path
from teletwin.console.replay import ReplaySession
from teletwin.console.session import ConsoleConfig, ConsoleSession, ConsoleSnapshot

if TYPE_CHECKING:
    from teletwin.console.app import ConsoleApp

__all__ = [
    "DISPLAY_MODES",
    "CalibrationWorkflow",
    "Compositor",
    "ConsoleApp",
    "ConsoleConfig",
    "ConsoleSession",
    "ConsoleSnapshot",
    "ConsoleTape",
    "DisplayMode",
    "ImagePlane",
    "Marker",
    "PaceReport",
    "RealtimePacer",
    "ReplaySession",
    "SessionProcess",
    "ViewerCamera",
    "bind_warning",
    "check_port_free",
    "draw_markers",
    "min_pairs",
    "read_token_file",
    "recording_path",
    "result_markdown",
    "viewer_camera_for",
]


def __getattr__(name: str) -> Any:
    # PEP 562: the viser layer loads when the app is first asked for.
    if name == "ConsoleApp":
        return importlib.import_module("teletwin.console.app").ConsoleApp
    raise AttributeError(f"module 'teletwin.console' has no attribute {name!r}")
