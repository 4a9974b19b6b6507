import itertools

import numpy as np
import pytest

from teletwin.errors import PerceptionError
from teletwin.perception.pipeline import perceive_ball


def test_finds_the_ball_in_a_frame(frame) -> None:
    r = perceive_ball(
        frame.rgb,
        frame.depth_m,
        frame.intrinsics,
        rng=np.random.default_rng(0),
        T_world_sensor=frame.T_world_sensor,
    )
    assert r.fit is not None and r.ball is not None and r.failure is None
    # One frame at 0.8 m: σ_r ≈ 0.04 mm, σ_c ≈ 0.1 mm; allow 5σ.
    assert r.ball.radius_m == pytest.approx(0.035, abs=2e-4)
    assert np.linalg.norm(r.ball.center_world_m - frame.ball_center_world) < 5e-4
    assert r.n_kept <= r.n_selected and r.fit.n_inliers > 1000
    assert list(r.timings_s) == ["hue", "bilateral", "cloud", "outliers", "sphere", "total"]
    assert r.to_dict()["found"] is True


def test_timings_come_from_the_injected_clock(frame) -> None:
    ticks = itertools.count()
    r = perceive_ball(
        frame.rgb,
        frame.depth_m,
        frame.intrinsics,
        rng=np.random.default_rng(0),
        clock=lambda: float(next(ticks)),
    )
    assert r.timings_s["hue"] == 1.0 and r.timings_s["total"] == 5.0


def test_a_frame_without_the_colour_reports_why(frame) -> None:
    grey = np.full_like(frame.rgb, 128)
    r = perceive_ball(grey, frame.depth_m, frame.intrinsics, rng=np.random.default_rng(0))
    assert r.fit is None and r.failure is not None and "0 points" in r.failure


def test_all_invalid_depth_reports_why(frame) -> None:
    r = perceive_ball(
        frame.rgb, np.zeros_like(frame.depth_m), frame.intrinsics, rng=np.random.default_rng(0)
    )
    assert r.fit is None and r.n_selected == 0 and r.failure is not None
    assert "need ≥ 4" in r.failure or "0 points" in r.failure


def test_mismatched_images_raise(frame) -> None:
    with pytest.raises(PerceptionError, match="rgb must be"):
        perceive_ball(frame.rgb[:10], frame.depth_m, frame.intrinsics, rng=np.random.default_rng())


def test_survives_70_percent_outliers_from_the_scene(frame) -> None:
    # Table and clutter pixels around the ball, 7/3 as many as the ball's: some lie within
    # the 5 mm threshold near the contact; the redescending refinement must ignore them.
    from teletwin.perception.hue import hue_mask
    from teletwin.perception.pipeline import ball_from_mask

    rng = np.random.default_rng(1)
    sel = hue_mask(frame.rgb, hue_deg=(340, 20), min_saturation=0.5)
    rows, cols = np.nonzero(frame.ball_mask)
    box = np.zeros_like(sel)
    box[rows.min() - 60 : rows.max() + 60, cols.min() - 60 : cols.max() + 60] = True
    pool = np.flatnonzero(box & ~frame.ball_mask & (frame.depth_m > 0))
    extra = np.zeros(sel.size, dtype=bool)
    extra[rng.choice(pool, int(sel.sum() * 7 / 3), replace=False)] = True
    r = ball_from_mask(frame.depth_m, frame.intrinsics, sel | extra.reshape(sel.shape), rng=rng)
    # With Tukey weights the error is 0.016 mm (radius) and 0.024 mm (center); with Huber
    # weights alone the ~30 table points it keeps pull it to 0.21 mm and 0.33 mm.
    assert r.fit is not None
    assert r.fit.radius_m == pytest.approx(0.035, abs=8e-5)
    assert np.linalg.norm(r.fit.center_m - frame.ball_center_sensor) < 1.2e-4
