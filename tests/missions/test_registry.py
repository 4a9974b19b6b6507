"""The mission registry: one table of names, defaults, runners and success rules."""

import subprocess
import sys
from typing import get_args

import pytest

from teletwin.errors import MissionError
from teletwin.missions import (
    MISSIONS,
    THICK_SMOKE_BETA_PER_M,
    MissionName,
    SessionConfig,
    get_mission,
    mission_names,
)
from teletwin.missions.runner import _rows


def test_the_names_are_the_literal_and_the_table_in_one_order():
    assert (
        mission_names()
        == get_args(MissionName)
        == tuple(MISSIONS)
        == (
            "smoke-lever",
            "space-ball",
            "unknown-object",
        )
    )
    for name, m in MISSIONS.items():
        assert m.name == name and callable(m.run)


def test_an_unknown_mission_lists_the_valid_ones():
    with pytest.raises(
        MissionError, match="unknown mission 'moon'; valid: smoke-lever, space-ball, unknown-object"
    ):
        get_mission("moon")
    with pytest.raises(MissionError, match="valid"):
        get_mission(None)  # type: ignore[arg-type]


def test_the_defaults_are_the_papers_settings():
    lever, ball = get_mission("smoke-lever"), get_mission("space-ball")
    assert (lever.defaults.delay_s, ball.defaults.delay_s) == (0.1, 3.0)  # Oyama; Zhu's 3 s
    # the phantom's lag model: 90 ms is what the simulated arm shows (SessionConfig)
    assert lever.defaults.site_lag_s == ball.defaults.site_lag_s == SessionConfig().site_lag_s
    assert lever.defaults.smoke_beta_per_m == THICK_SMOKE_BETA_PER_M == 5.0
    assert ball.defaults.smoke_beta_per_m == 0.0


def test_the_registry_agrees_with_the_site_it_judges():
    # Two facts the simulator also defines: what "thick" smoke is and when the lever shuts.
    from teletwin.sim import THICK_SMOKE_BETA_PER_M as site_thick
    from teletwin.sim.tasks import LEVER_SHUT_RAD

    assert site_thick == THICK_SMOKE_BETA_PER_M
    assert get_mission("smoke-lever").judge.lever_shut_rad == pytest.approx(LEVER_SHUT_RAD)
    ball = get_mission("space-ball").judge
    assert (ball.ball_lift_m, ball.ball_hold_s) == (0.04, 2.0)


@pytest.mark.parametrize("name", mission_names())
def test_a_session_config_for_a_mission_is_its_defaults(name):
    d = get_mission(name).defaults
    cfg = SessionConfig.for_mission(name)
    assert (cfg.delay_s, cfg.site_lag_s) == (d.delay_s, d.site_lag_s)
    assert SessionConfig.for_mission(name, delay_s=0.0).delay_s == 0.0
    with pytest.raises(MissionError, match="unknown mission"):
        SessionConfig.for_mission("moon")


def test_the_registry_loads_without_the_simulator():
    # `teletwin demo --help` and the console's --mission choices need the names only.
    probe = (
        "import sys, teletwin.missions as m; m.mission_names(); m.get_mission('space-ball');"
        "print(sorted(k for k in ('mujoco', 'teletwin.sim', 'teletwin.master')"
        " if k in sys.modules))"
    )
    out = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, timeout=120, check=True
    )
    assert out.stdout.strip() == "[]"


def test_the_report_says_when_no_calibration_was_run():
    m = {
        "calibrated": False,
        "lever_angle_deg": -0.04,
        "calibration_error_before": {"along_mm": 45.0, "across_mm": 1.0, "yaw_deg": 0.0},
        "calibration_error_after": {"along_mm": 45.0, "across_mm": 1.0, "yaw_deg": -0.001},
    }
    rows = dict(_rows("smoke-lever", m))
    assert rows["lever error, not calibrated (along / across LOS)"].startswith("45.0 / 1.0 mm")
    assert not any("after calibration" in k for k in rows)
    assert rows["lever angle"] == "0.0° (shut at ≥ 45°)"  # not -0.0°
    assert rows["yaw error"] == "0.00°"
    m["calibrated"] = True
    rows = dict(_rows("smoke-lever", m))
    assert "lever error before → after calibration (along / across LOS)" in rows


def test_the_default_demo_runs_the_missions_that_succeed_on_every_seed() -> None:
    from teletwin.missions import default_mission_names, mission_names

    assert default_mission_names() == ("smoke-lever", "space-ball")
    assert set(default_mission_names()) < set(mission_names())
    assert "unknown-object" in mission_names()  # run with --mission unknown-object or all


def test_a_run_calibrated_by_markers_uses_the_same_site_with_markers_on_it() -> None:
    lever = get_mission("smoke-lever")
    plain, marked = lever.world(0), lever.world(0, markers=True)
    assert not plain.scene.markers()
    assert len(marked.scene.markers()) == 3
    assert marked.source.endswith("smoke-lever-markers.yaml")
    assert sorted(marked.scene.objects) == sorted(plain.scene.objects)


def test_markers_on_a_mission_without_a_marked_world_say_what_to_use() -> None:
    with pytest.raises(MissionError, match="space-ball has no world with fiducial markers"):
        get_mission("space-ball").world(0, markers=True)
