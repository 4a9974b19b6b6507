"""Run folders, figures and the self-contained report."""

import datetime as dt
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg

from teletwin.report import new_run_dir, overlay_figure
from teletwin.report.html import Figure, Section, write_report
from teletwin.report.plots import cloud_fit_figure, plot_cloud_fit, plot_forces, plot_trajectories
from teletwin.scene import load_scene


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


def _ball_on_a_table() -> tuple[np.ndarray, np.ndarray]:
    """The space-ball cloud's shape: the camera's half of a 35 mm ball over a table top."""
    rng = np.random.default_rng(1)
    d = rng.normal(size=(1500, 3))
    d[:, 0] = -np.abs(d[:, 0])
    ball = 0.035 * d / np.linalg.norm(d, axis=1, keepdims=True) + [0.59, 0.02, 0.435]
    table = np.column_stack(
        [rng.uniform(0.47, 0.70, 3000), rng.uniform(-0.1, 0.14, 3000), np.full(3000, 0.4)]
    )
    return np.vstack([ball, table]), np.r_[np.ones(1500, bool), np.zeros(3000, bool)]


def test_cloud_figure_labels_and_legend_collide_with_nothing() -> None:
    pts, inliers = _ball_on_a_table()
    fig = cloud_fit_figure(pts, np.array([0.59, 0.02, 0.435]), 0.035, inliers=inliers, title="t")
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    r = canvas.get_renderer()
    for k, ax in enumerate(fig.axes):
        ylabel = ax.yaxis.label.get_window_extent(r)
        for tick in ax.get_yticklabels():
            assert not (tick.get_text() and ylabel.overlaps(tick.get_window_extent(r))), k
        for other in fig.axes:
            assert other is ax or not ylabel.overlaps(other.get_tightbbox(r)), k
    legends = [*fig.legends, *(ax.get_legend() for ax in fig.axes if ax.get_legend())]
    assert len(legends) == 1
    box = legends[0].get_window_extent(r)
    assert fig.bbox.x0 <= box.x0 and box.x1 <= fig.bbox.x1  # inside the figure, not clipped
    assert fig.bbox.y0 <= box.y0 and box.y1 <= fig.bbox.y1
    assert not any(box.overlaps(ax.get_window_extent(r)) for ax in fig.axes)  # not on the data


def test_a_caption_draws_greek_letters() -> None:
    scene = load_scene("smoke-lever")
    camera = scene.cameras["left"]
    black = np.zeros((camera.intrinsics.height, camera.intrinsics.width, 3), np.uint8)

    def ink(text: str) -> np.ndarray:
        return overlay_figure(black.copy(), scene, camera, caption=text)[:22].max(axis=2) > 100

    def overlap(a: str, b: str) -> float:
        return float((ink(a) & ink(b)).sum() / (ink(a) | ink(b)).sum())

    # OpenCV's Hershey fonts drew β as the very pixels of "?" (overlap 1.0); a glyph of its
    # own shares at most the stroke pixels any two letters share (B and ? share 0.22).
    assert overlap("β", "?") < 0.5
    assert overlap("°", "?") < 0.5
    assert ink("thick smoke (β = 5/m)").mean() < 0.2  # white text on a black strip
