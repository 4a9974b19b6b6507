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


# ----------------------------------------------------------------------------- --auto (issue 13)
@pytest.fixture(scope="module")
def site_images(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The simulated site's left and right images, from ``teletwin site render``."""
    folder = tmp_path_factory.mktemp("site")
    out = {}
    for cam in ("left", "right"):
        out[cam] = folder / f"{cam}.png"
        assert main(["site", "render", "smoke-lever", "--camera", cam, "-o", str(out[cam])]) == 0
    return out


def test_calibrate_from_images_by_edges(
    tmp_path: Path, site_images: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    images = f"left={site_images['left']},right={site_images['right']}"
    out = tmp_path / "cal"
    argv = ["calibrate", "smoke-lever", "--images", images, "--auto", "edges", "--estimate",
            POSE, "--out", str(out), "--json"]  # fmt: skip
    assert main(argv) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["trusted"] is True
    est = {k: v["estimate"] for k, v in report["parameters"].items()}
    # The default world's error (smoke-lever world file): +40.03, +15.10, −17.19 mm, +3°.
    nominal = load_scene("smoke-lever")
    for name, err in (("lever.position.x", 0.04003), ("lever.position.y", 0.0151),
                      ("lever.position.z", -0.01719)):  # fmt: skip
        assert est[name] - nominal.value(name) == pytest.approx(err, abs=1.5e-3)
    assert est["lever.yaw"] - nominal.value("lever.yaw") == pytest.approx(0.05236, abs=3e-3)
    written = load_scene(out / "scene.yaml")
    assert written.value("lever.position.x") == pytest.approx(est["lever.position.x"], abs=1e-9)


@pytest.mark.parametrize(
    ("images", "says"),
    [
        ("middle=IMG", "--images: unknown camera 'middle'; cameras of 'smoke-lever'"),
        ("left", "--images: 'left' is not CAMERA=FILE"),
        ("left=/nonexistent/x.png", "--images: /nonexistent/x.png: not a readable image file"),
        ("left=SMALL", "is 32x24, camera 'left' is 640x480"),
        ("left=IMG,left=IMG", "--images: camera 'left' given twice"),
    ],
)
def test_bad_images_are_refused(
    images: str, says: str, tmp_path: Path, site_images: dict[str, Path],
    capsys: pytest.CaptureFixture[str],
) -> None:  # fmt: skip
    import cv2
    import numpy as np

    small = tmp_path / "small.png"
    cv2.imwrite(str(small), np.zeros((24, 32, 3), np.uint8))
    arg = images.replace("IMG", str(site_images["left"])).replace("SMALL", str(small))
    argv = ["calibrate", "smoke-lever", "--images", arg, "--auto", "edges", "--estimate", POSE]
    assert main(argv) == 2
    assert says in _last_error(capsys)


def test_auto_needs_images_and_markers_need_a_scene_with_markers(
    site_images: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["calibrate", "smoke-lever", "--auto", "edges", "--estimate", POSE]) == 2
    assert "--auto and --images go together" in _last_error(capsys)
    assert main(["calibrate", "smoke-lever", "--estimate", POSE]) == 2
    assert "give a correspondences file (clicked points), or --images" in _last_error(capsys)
    argv = ["calibrate", "smoke-lever", "--images", f"left={site_images['left']}", "--auto",
            "markers", "--estimate", POSE]  # fmt: skip
    assert main(argv) == 2
    assert "scene 'smoke-lever' has no markers" in _last_error(capsys)


def test_markers_and_edges_join_one_problem(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    paths = {}
    for cam in ("left", "right"):
        paths[cam] = tmp_path / f"{cam}.png"
        argv = ["site", "render", "smoke-lever-markers", "--camera", cam, "-o", str(paths[cam])]
        assert main(argv) == 0
    capsys.readouterr()
    images = f"left={paths['left']},right={paths['right']}"
    argv = ["calibrate", "smoke-lever-markers", "--images", images, "--auto", "both",
            "--estimate", POSE, "--json"]  # fmt: skip
    assert main(argv) == 0
    report = json.loads(capsys.readouterr().out)
    # 16 marker corners (two markers, both cameras) in the points, edges in the solver.
    assert len(report["points"]) == 16 and report["trusted"] is True
    nominal = load_scene("smoke-lever-markers")
    # Measured +40.06 mm (true +40.03 mm).
    est_x = report["parameters"]["lever.position.x"]["estimate"]
    assert est_x - nominal.value("lever.position.x") == pytest.approx(0.04003, abs=1.5e-3)


def test_an_edges_only_report_names_the_next_best_point(
    site_images: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    # Issue 13: "the CLI report and the console show it" — with no clicked point too. From
    # the left image alone, a point seen by the right camera adds the stereo baseline.
    images = f"left={site_images['left']}"
    assert main(["calibrate", "smoke-lever", "--images", images, "--auto", "edges",
                 "--estimate", POSE]) == 0  # fmt: skip
    lines = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("next best")]
    assert len(lines) == 1 and "in camera right at [" in lines[0] and "lever." in lines[0]
