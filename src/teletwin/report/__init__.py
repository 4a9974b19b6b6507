"""Run folders: metrics, figures and the report."""

from teletwin.report.html import Figure, Section, write_report
from teletwin.report.overlay import overlay_figure, save_png
from teletwin.report.plots import plot_cloud_fit, plot_forces, plot_trajectories
from teletwin.report.runs import new_run_dir

__all__ = [
    "Figure",
    "Section",
    "new_run_dir",
    "overlay_figure",
    "plot_cloud_fit",
    "plot_forces",
    "plot_trajectories",
    "save_png",
    "write_report",
]
