"""The report's rows of a run: what became of the calibration, what the link dropped."""

from teletwin.missions.runner import _rows

_ERR = {"along_mm": 45.0, "across_mm": 1.0, "yaw_deg": 0.0}


def _lever(**extra) -> dict:
    return {
        "calibration_error_before": _ERR,
        "calibration_error_after": _ERR,
        "calibrated": False,
        **extra,
    }


def _cal(trusted: bool, problems: list[str]) -> dict:
    return {
        "points": 16,
        "outliers": [],
        "rms_px_before": 9.0,
        "rms_px_after": 0.5,
        "trusted": trusted,
        "problems": problems,
    }


def test_an_untrusted_calibration_is_reported_with_its_problems() -> None:
    why = "lever.yaw: the estimate is 104° from nominal, 18.2 prior sigma (5.73°)"
    rows = dict(_rows("smoke-lever", _lever(calibration=_cal(False, [why]))))
    assert rows["calibration"] == f"not trusted, the twin keeps the design data: {why}"
    assert rows["lever error, not calibrated (along / across LOS)"].startswith("45.0 / 1.0 mm")


def test_a_trusted_refused_or_skipped_calibration_is_reported_as_such() -> None:
    rows = dict(_rows("smoke-lever", _lever(calibrated=True, calibration=_cal(True, []))))
    assert rows["calibration"] == "trusted, applied to the twin"
    refused = dict(_rows("smoke-lever", _lever(calibration_failure="3 points give 6 residuals")))
    assert refused["calibration"] == (
        "refused, the twin keeps the design data: 3 points give 6 residuals"
    )
    assert "calibration" not in dict(_rows("smoke-lever", _lever()))  # --no-calibration


def test_the_states_the_master_dropped_are_in_the_report() -> None:
    link = {"commands_dropped": {"expired": 2, "duplicate": 1}, "master_dropped": {"bad_state": 4}}
    for name in ("smoke-lever", "space-ball"):
        rows = dict(_rows(name, {**_lever(), "link": link}))
        assert rows["messages dropped"] == (
            "3 commands at the site's link guard, 4 site states at the master"
        )
