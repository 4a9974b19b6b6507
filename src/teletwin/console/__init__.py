"""The operator console in the browser (viser): what a person does where the demo's scripted
operator acts — the twin in 3D, the camera view in the paper's display modes, the calibration
workflow (Oyama §3.2), the force display (Zhu §5) and the link's status.

The logic is in plain modules (:mod:`~teletwin.console.pacing`,
:mod:`~teletwin.console.calibration`, :mod:`~teletwin.console.display`,
:mod:`~teletwin.console.image_plane`, :mod:`~teletwin.console.status`,
:mod:`~teletwin.console.session`); :mod:`~teletwin.console.app` and its panels are the thin
viser layer. Importing this package does not import viser.
"""

from teletwin.console.calibration import CalibrationWorkflow, min_pairs, result_markdown
from teletwin.console.display import DISPLAY_MODES, Compositor, DisplayMode, Marker, draw_markers
from teletwin.console.image_plane import ImagePlane, ViewerCamera, viewer_camera_for
from teletwin.console.pacing import PaceReport, RealtimePacer
from teletwin.console.session import ConsoleConfig, ConsoleSession, ConsoleSnapshot

__all__ = [
    "DISPLAY_MODES",
    "CalibrationWorkflow",
    "Compositor",
    "ConsoleConfig",
    "ConsoleSession",
    "ConsoleSnapshot",
    "DisplayMode",
    "ImagePlane",
    "Marker",
    "PaceReport",
    "RealtimePacer",
    "ViewerCamera",
    "draw_markers",
    "min_pairs",
    "result_markdown",
    "viewer_camera_for",
]
