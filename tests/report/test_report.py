"""Run folders, figures and the self-contained report."""

import datetime as dt
from pathlib import Path

import numpy as np

from teletwin.report import new_run_dir
from teletwin.report.html import Figure, Section, write_report
from teletwin.report.plots import plot_cloud_fit, plot_forces, plot_trajectories


def test_run_dir_is_timestamped_and_unique(tmp_path: Path) -> None:
    now = dt.datetime(2026, 12, 13, 18, 0, 5)
    a = new_run_dir(None, now=now, root=tmp_path)
    b = new_run_dir(None, now=now, root=tmp_path)
    assert a.name == "20261213-180005" and b.name == "20261213-180005-1"
    assert new_run_dir(tmp_path / "x", now=now).is_dir()


def test_figures_and_report_are_self_contained(tmp_path: Path) -> None:
    t = np.linspace(0, 10, 200)
    xyz = np.column_stack([np.sin(t), np.cos(t), t]) * 0.1
    plot_trajectories(
        t,
        {"command": xyz, "phantom": xyz + 0.001, "ghost": np.roll(xyz, 30, 0)},
        tmp_path / "traj.png",
        title="phantom",
        delay_s=3.0,
    )
    f = np.clip(t - 3, 0, 2)
    plot_forces(t, f, f * 0.97, tmp_path / "force.png", full_scale_n=20.0, settled=t > 6)
    rng = np.random.default_rng(0)
    d = rng.normal(size=(500, 3))
    pts = 0.035 * d / np.linalg.norm(d, axis=1, keepdims=True) + [0, 0, 0.8]
    plot_cloud_fit(pts, np.array([0, 0, 0.8]), 0.035, tmp_path / "cloud.png")
    for name in ("traj.png", "force.png", "cloud.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    write_report(
        tmp_path / "report.html",
        title="run",
        intro="intro <text>",
        sections=[
            Section(
                "mission",
                True,
                "summary",
                [("a", "1")],
                [Figure(tmp_path / "traj.png", "trajectory")],
            )
        ],
        metrics={"a": 1},
    )
    text = (tmp_path / "report.html").read_text()
    # Self-contained: the figure is inlined, nothing is fetched; user text is escaped.
    assert "data:image/png;base64," in text and 'src="traj.png"' not in text
    assert "intro &lt;text&gt;" in text and "http" not in text
