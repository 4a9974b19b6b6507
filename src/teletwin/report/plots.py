"""Figures as PNG (matplotlib's object API with the Agg canvas: no pyplot global state)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
import numpy.typing as npt
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

__all__ = ["cloud_fit_figure", "plot_cloud_fit", "plot_forces", "plot_trajectories"]

FloatArray = npt.NDArray[np.float64]

_STYLES = {
    "command": {"color": "#7a869a", "ls": "--", "lw": 1.2},
    "phantom": {"color": "#1a73e8", "ls": "-", "lw": 1.8},
    "ghost": {"color": "#e8710a", "ls": "-", "lw": 1.4, "alpha": 0.8},
    "site": {"color": "#188038", "ls": ":", "lw": 1.6},
}


def _save(fig: Figure, path: Path) -> None:
    FigureCanvasAgg(fig)
    fig.savefig(str(path), dpi=110, bbox_inches="tight")


def plot_trajectories(
    t_s: FloatArray,
    series: Mapping[str, FloatArray],
    path: Path,
    *,
    title: str,
    delay_s: float,
) -> None:
    """Per-axis position (mm) over time for each named (N, 3) series (Zhu Fig. 5)."""
    fig = Figure(figsize=(8.5, 6.0))
    axes = fig.subplots(3, 1, sharex=True)
    for k, (ax, label) in enumerate(zip(axes, "xyz", strict=True)):
        for name, xyz in series.items():
            style = _STYLES.get(name, {})
            ax.plot(t_s, 1000 * xyz[:, k], label=name, **style)  # type: ignore[arg-type]
        ax.set_ylabel(f"{label} (mm)")
        ax.grid(alpha=0.3)
    axes[0].set_title(f"{title} — one-way delay τ = {delay_s:g} s")
    axes[0].legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("master time (s)")
    _save(fig, path)


def plot_forces(
    t_s: FloatArray,
    virtual_n: FloatArray,
    measured_n: FloatArray,
    path: Path,
    *,
    full_scale_n: float,
    settled: npt.NDArray[np.bool_] | None = None,
    title: str = "grasp force",
) -> None:
    """Virtual vs measured force and their error in % of full scale (Zhu Fig. 6)."""
    fig = Figure(figsize=(8.5, 5.0))
    ax, ax_err = fig.subplots(2, 1, sharex=True, height_ratios=[2, 1])
    ax.plot(t_s, virtual_n, color="#1a73e8", lw=1.6, label="virtual (twin)")
    ax.plot(t_s, measured_n, color="#d93025", lw=1.2, alpha=0.85, label="measured (site)")
    ax.set_ylabel("force (N)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    err = 100.0 * (virtual_n - measured_n) / full_scale_n
    ax_err.plot(t_s, err, color="#5f6368", lw=1.0)
    if settled is not None and np.any(settled):
        ax_err.fill_between(
            t_s, -100, 100, where=settled, color="#34a853", alpha=0.12, label="settled contact"
        )
        ax_err.legend(loc="best", fontsize=8)
    lim = max(12.0, float(np.nanmax(np.abs(err))) * 1.1) if err.size else 12.0
    ax_err.set_ylim(-lim, lim)
    ax_err.axhline(10, color="#b3261e", lw=0.8, ls="--")
    ax_err.axhline(-10, color="#b3261e", lw=0.8, ls="--")
    ax_err.set_ylabel("error (% F.S.)")
    ax_err.set_xlabel("time (s)")
    ax_err.grid(alpha=0.3)
    _save(fig, path)


def cloud_fit_figure(
    points: FloatArray,
    center: FloatArray,
    radius: float,
    *,
    inliers: npt.NDArray[np.bool_] | None = None,
    title: str = "",
    max_points: int = 4000,
    rng: np.random.Generator | None = None,
) -> Figure:
    """The cloud around the fit and the fitted sphere, in three views (Zhu Fig. 3)."""
    pts = np.asarray(points)
    keep = np.ones(len(pts), dtype=bool) if inliers is None else np.asarray(inliers)
    if len(pts) > max_points:
        gen = rng if rng is not None else np.random.default_rng(0)
        idx = gen.choice(len(pts), max_points, replace=False)
        pts, keep = pts[idx], keep[idx]
    # Constrained layout keeps each panel's labels clear of its neighbour; "datalim" keeps
    # the panels full size with equal axes; one legend for all three sits below them.
    fig = Figure(figsize=(11, 4.3), layout="constrained")
    axes = fig.subplots(1, 3)
    a = np.linspace(0, 2 * np.pi, 200)
    for ax, (i, j, name) in zip(axes, [(0, 1, "x–y"), (0, 2, "x–z"), (1, 2, "y–z")], strict=True):
        ax.scatter(
            1000 * pts[~keep, i], 1000 * pts[~keep, j], s=1, c="#9aa0a6", label="other points"
        )
        ax.scatter(1000 * pts[keep, i], 1000 * pts[keep, j], s=2, c="#d93025", label="inliers")
        ax.plot(
            1000 * (center[i] + radius * np.cos(a)),
            1000 * (center[j] + radius * np.sin(a)),
            color="#1a73e8",
            lw=1.5,
            label=f"fit r = {1000 * radius:.2f} mm",
        )
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel(f"{'xyz'[i]} (mm)")
        ax.set_ylabel(f"{'xyz'[j]} (mm)")
        ax.set_title(name, fontsize=9)
        ax.grid(alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=3, fontsize=9, markerscale=4)
    if title:
        fig.suptitle(title)
    return fig


def plot_cloud_fit(
    points: FloatArray,
    center: FloatArray,
    radius: float,
    path: Path,
    *,
    inliers: npt.NDArray[np.bool_] | None = None,
    title: str = "",
    max_points: int = 4000,
    rng: np.random.Generator | None = None,
) -> None:
    """:func:`cloud_fit_figure` written as a PNG at ``path``."""
    fig = cloud_fit_figure(
        points, center, radius, inliers=inliers, title=title, max_points=max_points, rng=rng
    )
    _save(fig, path)
