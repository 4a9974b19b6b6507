"""Mission space-ball end to end: RGB-D → perception → grasp under a 3 s delay."""

from pathlib import Path

import numpy as np
import pytest

from teletwin.missions import MissionSettings, run_space_ball
from teletwin.missions.space_ball import force_comparison, held_lift
from teletwin.scene import load_world


@pytest.fixture(scope="module")
def streamed(recorded_run) -> tuple[dict, Path]:
    # The mission on seed 0 with its figures, as `teletwin demo` runs it (run_missions,
    # recorded): the run test_replay replays, made once for both.
    out, metrics = recorded_run(["smoke-lever", "space-ball"], 0)
    return metrics["space-ball"], out / "space-ball"


@pytest.mark.slow
def test_ball_is_reconstructed_grasped_and_lifted_under_3_s_delay(streamed) -> None:
    m, out = streamed
    assert m["delay_s"] == 3.0
    assert m["tau_estimated_s"] == pytest.approx(3.0, abs=0.01)  # from message time stamps
    assert abs(m["ball_radius_error_mm"]) < 0.5 and m["ball_center_error_mm"] < 2.0
    assert m["success"] is True
    assert m["ball_lift_mm"] >= 40.0 and m["ball_held_s"] >= 2.0
    for name in ("cloud_fit.png", "phantom_ghost.png", "force.png"):
        assert (out / name).stat().st_size > 10_000, name


@pytest.mark.slow
def test_virtual_force_matches_the_measured_finger_force(streamed) -> None:
    m, _ = streamed
    fc = m["force"]
    assert fc["settled_samples"] > 1000
    # The goal: ≤ 5 % of the finger sensor's full scale once contact has settled.
    assert fc["error_max_pct_fs"] <= 5.0
    assert fc["virtual_mean_n"] == pytest.approx(6.0, abs=0.1)  # the grip the plan asked for


@pytest.mark.slow
def test_phantom_beats_the_raw_command_in_free_motion(streamed) -> None:
    m, _ = streamed
    assert m["phantom_free_motion_rms_mm"] <= 2.0
    assert m["phantom_free_motion_rms_mm"] < 0.5 * m["command_free_motion_rms_mm"]


@pytest.mark.slow
def test_rehearse_mode_sends_only_an_accepted_trajectory() -> None:
    m = run_space_ball(load_world("space-ball"), MissionSettings(seed=1, mode="rehearse"))
    assert m["rehearsal"]["accepted"] is True and m["rehearsal"]["best_case"] == 4
    assert m["success"] is True


def test_held_lift_counts_the_longest_time_above_the_threshold() -> None:
    t = np.arange(0, 10, 0.01)
    z = np.where((t > 2) & (t < 5.5), 0.05, 0.0) + 0.435
    assert held_lift(t, z) == pytest.approx(3.49, abs=0.02)
    assert held_lift(t, np.full_like(t, 0.435)) == 0.0


def test_force_comparison_aligns_by_the_delay() -> None:
    t = np.arange(0, 10, 0.001)
    virtual = np.column_stack([np.where(t > 2, 6.0, 0.0)] * 2)
    case = np.where(t > 2, 4, 1)
    site_t = np.arange(0, 14, 0.01)
    measured = np.column_stack([np.where(site_t > 5, 5.8, 0.0)] * 2)  # the same grip, 3 s later
    fc = force_comparison(
        t, virtual, case, site_t, measured, tau_s=3.0, full_scale_n=20.0, end_t_s=9.0
    )
    assert fc["error_max_pct_fs"] == pytest.approx(1.0, abs=1e-6)
    assert fc["t_grasp_s"] == pytest.approx(2.001, abs=1e-3)
