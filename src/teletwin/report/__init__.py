"""Run folders: metrics, figures and the report."""

from teletwin.report.overlay import overlay_figure, save_png
from teletwin.report.runs import new_run_dir

__all__ = ["new_run_dir", "overlay_figure", "save_png"]
