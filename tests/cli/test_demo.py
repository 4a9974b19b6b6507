"""`teletwin demo`: bad input is refused in one line before any work; what it prints is true."""

import io
import itertools

import pytest

from teletwin.cli.demo_cmd import _Say, _summary
from teletwin.cli.main import main


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--delay", "-1"], "delay must be between 0 and 30 s, got '-1'"),
        (["--delay", "nan"], "expected a finite number, got 'nan'"),
        (["--delay", "soon"], "expected seconds, got 'soon'"),
        (["--smoke", "80"], "smoke density must be between 0 and 50 per metre, got '80'"),
        (["--trials", "0"], "--trials must be between 1 and 1000, got '0'"),
        (["--trials", "2.5"], "expected a whole number, got '2.5'"),
        (["--seed", "-5"], "expected a whole number from 0 to 4294967295, got '-5'"),
        (["--mission", "moon-walk"], "invalid choice: 'moon-walk'"),
        (["--mode", "fly"], "invalid choice: 'fly'"),
    ],
)
def test_bad_options_are_refused_in_one_line(argv, message, tmp_path, capsys) -> None:
    with pytest.raises(SystemExit) as info:
        main(["demo", *argv, "--out", str(tmp_path / "run")])
    assert info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("teletwin demo: error: argument ") and message in err[-1]
    assert not (tmp_path / "run" / "metrics.json").exists()


def test_unknown_mission_lists_the_valid_ones(capsys) -> None:
    with pytest.raises(SystemExit) as info:
        main(["demo", "--mission", "moon-walk"])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert "smoke-lever" in err and "space-ball" in err and "all" in err


def test_out_onto_a_file_is_refused(tmp_path, capsys) -> None:
    f = tmp_path / "taken.txt"
    f.write_text("not a folder")
    with pytest.raises(SystemExit) as info:
        main(["demo", "--out", str(f)])
    assert info.value.code == 2
    assert "is a file; expected a folder" in capsys.readouterr().err
    assert f.read_text() == "not a folder"


def _lever(**kw) -> dict:
    m = {
        "success": False,
        "lever_angle_deg": -0.3,  # the un-pulled lever springs a hair past its stop
        "fan_on": False,
        "calibration_error_before": {"along_mm": 45.0, "across_mm": 1.0, "yaw_deg": 0.0},
        "calibration_error_after": {"along_mm": 45.0, "across_mm": 1.0, "yaw_deg": 0.0},
        "calibrated": False,
    }
    m.update(kw)
    return m


def test_without_calibration_the_summary_does_not_claim_one() -> None:
    line = _summary("smoke-lever", _lever())
    assert "after calibration" not in line
    assert "not calibrated: the design data's lever error 45.0 mm along" in line
    assert "lever 0°," in line and "-0" not in line  # a signed zero prints as 0°


def test_after_calibration_the_summary_says_so() -> None:
    after = {"along_mm": 3.2, "across_mm": 0.4, "yaw_deg": 0.1}
    line = _summary(
        "smoke-lever",
        _lever(success=True, lever_angle_deg=52.0, calibration_error_after=after, calibrated=True),
    )
    assert "SUCCESS" in line and "lever 52°" in line
    assert "lever error after calibration 3.2 mm along / 0.4 mm across" in line


def test_an_untrusted_calibration_is_named_in_the_summary() -> None:
    untrusted = {"trusted": False, "problems": ["lever.position.x: undetermined"]}
    line = _summary("smoke-lever", _lever(calibration=untrusted))
    assert "calibration not trusted, design data kept: lever error 45.0 mm along" in line
    assert "after calibration" not in line


def test_a_missing_number_prints_nan_not_a_crash() -> None:
    line = _summary("space-ball", {"success": False, "failure": "no RGB-D frame arrived"})
    assert "ball r nan mm" in line and line.endswith("— no RGB-D frame arrived")


def test_progress_times_are_the_runs_elapsed_time_and_its_total_stands_alone() -> None:
    # One run: its stages at 0, 2.5 and 12.25 s of the run, done at 16.77 s.
    ticks = itertools.chain([100.0, 100.0, 102.5, 112.25, 116.77], itertools.repeat(116.77))
    out = io.StringIO()
    say = _Say(1, stream=out, timer=lambda: next(ticks))
    say("smoke-lever (seed 0, with figures)")
    say("  parking the arm out of the cameras' view")
    say("  pulling the lever down through the twin")
    say("  pressing the fan button through the twin")
    say.close()
    assert out.getvalue().splitlines() == [
        "[1/1] smoke-lever (seed 0, with figures)",
        "      at   0.0 s  parking the arm out of the cameras' view",
        "      at   2.5 s  pulling the lever down through the twin",
        "      at  12.2 s  pressing the fan button through the twin",
        "      done after 16.8 s",
    ]


def test_quiet_progress_prints_nothing() -> None:
    out = io.StringIO()
    say = _Say(1, stream=out, quiet=True, timer=lambda: 0.0)
    say("space-ball (seed 0)")
    say("  perception")
    say.close()
    assert out.getvalue() == ""


def test_markers_calibration_runs_smoke_lever_on_its_world_with_markers(
    tmp_path, capsys, monkeypatch
) -> None:
    # The choice is usable from the command line: the run gets the world with markers (the
    # mission itself is stopped at its start; tests/missions and the bench run it whole).
    from teletwin.errors import MissionError
    from teletwin.missions.registry import Mission

    seen: list[tuple[str, str]] = []

    def stop(self, world, settings, *, step=None):
        seen.append((world.source, settings.calibration))
        raise MissionError("stopped by the test")

    monkeypatch.setattr(Mission, "run", stop)
    code = main(["demo", "--mission", "smoke-lever", "--calibration", "markers",
                 "--out", str(tmp_path / "run")])  # fmt: skip
    assert code == 2
    assert len(seen) == 1 and seen[0][0].endswith("smoke-lever-markers.yaml")
    assert seen[0][1] == "markers"
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert last == "teletwin: error: stopped by the test"


def test_the_calibration_choice_is_checked() -> None:
    with pytest.raises(SystemExit) as info:
        main(["demo", "--calibration", "guess"])
    assert info.value.code == 2
