"""Mission smoke-lever end to end on the embedded default (MuJoCo site, delayed link)."""

from pathlib import Path

import numpy as np
import pytest

from teletwin.calibrate import Correspondence
from teletwin.errors import MissionError
from teletwin.missions import MissionSettings, run_smoke_lever
from teletwin.scene import load_world

pytestmark = pytest.mark.slow  # each run is a whole mission: ~20 s here


@pytest.fixture(scope="module")
def calibrated(recorded_run) -> tuple[dict, Path]:
    # The mission on seed 0 with its figures, as `teletwin demo` runs it (run_missions,
    # recorded): the run test_replay replays, made once for both.
    out, metrics = recorded_run(["smoke-lever", "space-ball"], 0)
    return metrics["smoke-lever"], out / "smoke-lever"


def test_the_lever_is_pulled_and_the_fan_switched_on_through_the_twin(calibrated) -> None:
    m, _ = calibrated
    assert m["success"] is True
    assert m["lever_angle_deg"] >= 45.0  # judged from the site's ground truth
    assert m["fan_on"] is True
    assert m["peak_contact_force_n"] <= m["force_limit_n"]
    names = [name for name, _ in m["events_at_master"]]
    assert "lever_shut" in names and "fan_on" in names  # the site's events crossed the link


def test_calibration_from_real_images_removes_the_papers_error(calibrated) -> None:
    m, out = calibrated
    assert m["calibrated"] is True
    assert m["calibration"]["method"] == "edges"  # the default: no clicks (issue 13)
    assert m["calibration"]["solver"].startswith("edges:")
    before, after = m["calibration_error_before"], m["calibration_error_after"]
    assert before["along_mm"] == pytest.approx(45.0, abs=0.5)
    # From the lever's model edges on the last clear MuJoCo frames, the arm parked: issue
    # 13's goal is p95 ≤ 3 mm along the line of sight over seeds (seed 0 here: 0.25 mm along,
    # 0.05 mm across; the bench reports the spread), well under a millimetre across.
    assert abs(after["along_mm"]) < 3.0 and abs(after["across_mm"]) < 1.0
    assert abs(after["yaw_deg"]) < 0.5  # from the design data's 3°
    assert m["calibration"]["rms_px_after"] < m["calibration"]["rms_px_before"]
    for name in (
        "overlay_before.png",
        "overlay_after.png",
        "smoke_wireframe.png",
        "virtual_view.png",
    ):
        assert (out / name).stat().st_size > 10_000, name


def test_without_calibration_the_design_error_makes_the_pull_fail() -> None:
    m = run_smoke_lever(load_world("smoke-lever"), MissionSettings(seed=0, calibrate=False))
    # The fingers close 4.5 cm off the handle: the lever does not move.
    assert m["calibrated"] is False and "calibration" not in m
    assert m["success"] is False
    assert m["lever_angle_deg"] < 45.0


def test_an_untrusted_calibration_does_not_become_the_twin(monkeypatch) -> None:
    # Issue 10: the mission applied whatever the solver returned. Clicks in a 3 px blob (no
    # real image looks like that) make the fit run off to kilometres: not trusted.
    import teletwin.missions.smoke_lever as mission

    blob = np.random.default_rng(1)

    def blob_clicks(rgb, twin, camera, *, features, rng):
        del rgb, twin, rng
        return [
            Correspondence(camera.name, f, tuple(blob.normal([300.0, 200.0], 3.0)), 1.0)
            for f in features
        ]

    monkeypatch.setattr(mission, "click_features", blob_clicks)
    notes: list[str] = []
    m = run_smoke_lever(
        load_world("smoke-lever"), MissionSettings(seed=0, calibration="clicks"), step=notes.append
    )
    cal = m["calibration"]
    assert cal["method"] == "clicks" and cal["points"] > 0
    assert cal["trusted"] is False and m["calibrated"] is False
    assert any(p.startswith("lever.position.x: the estimate is") for p in cal["problems"])
    assert any("not trusted, the twin keeps the design data: lever.position.x" in n for n in notes)
    # The twin kept the design data: its lever is still the paper's 4.5 cm off.
    assert m["calibration_error_after"] == m["calibration_error_before"]
    assert m["calibration_error_after"]["along_mm"] == pytest.approx(45.0, abs=0.5)
    assert m["success"] is False  # as without calibration: the fingers miss the handle


def test_markers_on_a_world_without_them_fail_in_one_line_naming_the_world_with_them() -> None:
    with pytest.raises(MissionError) as err:
        run_smoke_lever(load_world("smoke-lever"), MissionSettings(calibration="markers"))
    text = str(err.value)
    assert "\n" not in text and "has no fiducial markers" in text
    assert "'smoke-lever-markers'" in text


def test_markers_calibrate_the_twin_on_the_world_with_markers() -> None:
    m = run_smoke_lever(load_world("smoke-lever-markers"), MissionSettings(calibration="markers"))
    cal = m["calibration"]
    assert cal["method"] == "markers" and m["calibrated"] is True
    assert cal["points"] >= 8  # the lever base marker's four corners in each camera
    after = m["calibration_error_after"]
    assert abs(after["along_mm"]) < 3.0 and abs(after["across_mm"]) < 1.0
    assert m["success"] is True
