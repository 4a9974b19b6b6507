"""``teletwin clicks`` and ``teletwin calibrate``: bad options, and results not to be trusted."""

import json
from pathlib import Path

import pytest

from teletwin.cli.calibrate_cmd import EXIT_NOT_TRUSTED
from teletwin.cli.main import main
from teletwin.scene import load_scene

POSE = "lever.position.x,lever.position.y,lever.position.z,lever.yaw"


@pytest.fixture(scope="module")
def clicks(tmp_path_factory: pytest.TempPathFactory) -> dict:
    path = tmp_path_factory.mktemp("clicks") / "corr.json"
    assert main(["clicks", "smoke-lever", "--features", "lever.*", "-o", str(path)]) == 0
    return json.loads(path.read_text())


def _write(tmp_path: Path, data: dict) -> Path:
    path = tmp_path / "corr.json"
    path.write_text(json.dumps(data))
    return path


def _last_error(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    return err[-1]


@pytest.mark.parametrize(
    ("value", "says"),
    [
        ("-1", "--sigma-px must be between 0.001 and 100 px, got '-1'"),
        ("0", "--sigma-px must be between 0.001 and 100 px, got '0'"),
        ("nan", "expected a finite number, got 'nan'"),
        ("inf", "expected a finite number, got 'inf'"),
        ("half", "expected a number of pixels, got 'half'"),
    ],
)
def test_clicks_sigma_px_must_be_a_positive_finite_number(
    value: str, says: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "c.json"
    with pytest.raises(SystemExit) as info:
        main(["clicks", "smoke-lever", f"--sigma-px={value}", "-o", str(out)])
    assert info.value.code == 2
    assert _last_error(capsys).endswith(f"argument --sigma-px: {says}")
    assert not out.exists()  # no file with NaN sigmas


@pytest.mark.parametrize("value", ["0", "101", "1000000", "1e3", "-3"])
def test_calibrate_starts_is_bounded(
    value: str, tmp_path: Path, clicks: dict, capsys: pytest.CaptureFixture[str]
) -> None:
    corr = _write(tmp_path, clicks)
    with pytest.raises(SystemExit) as info:
        main(["calibrate", "smoke-lever", str(corr), "--estimate", POSE, f"--starts={value}"])
    assert info.value.code == 2
    assert "argument --starts:" in _last_error(capsys)


def test_all_clicks_at_one_pixel_are_refused_and_nothing_is_written(
    tmp_path: Path, clicks: dict, capsys: pytest.CaptureFixture[str]
) -> None:
    points = [{**p, "pixel": [300, 200]} for p in clicks["points"]]
    corr = _write(tmp_path, {**clicks, "points": points})
    out = tmp_path / "cal"
    code = main(["calibrate", "smoke-lever", str(corr), "--estimate", POSE, "--out", str(out)])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "8 clicks on 8 different features all lie within 1 px" in err[0]
    assert not (out / "scene.yaml").exists()


def test_an_unobservable_parameter_is_not_written_unless_forced(
    tmp_path: Path, clicks: dict, capsys: pytest.CaptureFixture[str]
) -> None:
    corr = _write(tmp_path, clicks)
    est = f"{POSE},fan.position.x"  # no fan point is clicked
    out = tmp_path / "cal"
    argv = ["calibrate", "smoke-lever", str(corr), "--estimate", est, "--out", str(out)]
    assert main(argv) == EXIT_NOT_TRUSTED == 3
    captured = capsys.readouterr()
    assert "NOT TRUSTED: fan.position.x: the clicked points cannot determine it" in captured.out
    err = captured.err.strip().splitlines()
    assert len(err) == 1
    assert err[0].startswith("teletwin: error: calibration not trusted (1 problem: fan.position.x")
    assert err[0].endswith(f"nothing written to {out} (--force writes it anyway)")
    assert not (out / "scene.yaml").exists() and not (out / "calibration.json").exists()

    assert main([*argv, "--force"]) == 3
    assert capsys.readouterr().err.strip().endswith(f"written to {out} anyway (--force)")
    written = load_scene(out / "scene.yaml")
    # Held at its design value (it used to move +18 mm from a random start).
    assert written.value("fan.position.x") == load_scene("smoke-lever").value("fan.position.x")
    assert written.value("lever.position.x") == pytest.approx(0.66 + 0.040, abs=0.006)


def test_json_report_says_whether_to_trust_it(
    tmp_path: Path, clicks: dict, capsys: pytest.CaptureFixture[str]
) -> None:
    corr = _write(tmp_path, clicks)
    assert main(["calibrate", "smoke-lever", str(corr), "--estimate", POSE, "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["trusted"] is True and report["problems"] == []
    assert report["parameters"]["lever.yaw"]["status"] == "ok"
    assert report["parameters"]["lever.yaw"]["prior_sigma"] == 0.1  # from the scene file


def test_a_sigma_typo_in_the_correspondences_is_an_error(
    tmp_path: Path, clicks: dict, capsys: pytest.CaptureFixture[str]
) -> None:
    points = [dict(p) for p in clicks["points"]]
    points[3]["sigma"] = points[3].pop("sigma_px")
    corr = _write(tmp_path, {**clicks, "points": points})
    assert main(["calibrate", "smoke-lever", str(corr), "--estimate", POSE]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [
        f"teletwin: error: {corr}: points[3]: unknown field(s) ['sigma']; "
        "valid: ['camera', 'feature', 'pixel', 'sigma_px']"
    ]


def test_bad_input_is_one_line_without_progress(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    corr = tmp_path / "corr.json"
    corr.write_text('{"points": []}')
    assert main(["calibrate", "smoke-lever", str(corr), "--estimate", "lever.yaw"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "click at least 1 more" in err[0]
