"""The teletwin command: subcommands, errors as messages, --help everywhere."""

import json
from pathlib import Path

import pytest

from teletwin.cli.main import build_parser, main


def test_help_everywhere(capsys: pytest.CaptureFixture[str]) -> None:
    for argv in (
        ["--help"],
        ["scene", "--help"],
        ["scene", "check", "--help"],
        ["clicks", "--help"],
        ["calibrate", "--help"],
        ["demo", "--help"],
    ):
        with pytest.raises(SystemExit) as info:
            main(argv)
        assert info.value.code == 0
    assert "calibrate" in capsys.readouterr().out
    assert build_parser().prog == "teletwin"


def test_scene_check_and_show(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["scene", "check", "smoke-lever"]) == 0
    out = capsys.readouterr().out
    assert "is valid" in out and "lever.position.x" in out
    assert main(["scene", "show", "smoke-lever"]) == 0
    out = capsys.readouterr().out
    assert "lever.handle_tip" in out and "seen by left,right" in out


def test_clicks_then_calibrate(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    corr = tmp_path / "corr.json"
    assert (
        main(["clicks", "smoke-lever", "--features", "lever.*", "--seed", "2", "-o", str(corr)])
        == 0
    )
    assert "simulated clicks" in capsys.readouterr().out
    est = "lever.position.x,lever.position.y,lever.position.z,lever.yaw"
    assert (
        main(
            [
                "calibrate",
                "smoke-lever",
                str(corr),
                "--estimate",
                est,
                "--json",
                "--out",
                str(tmp_path / "cal"),
            ]
        )
        == 0
    )
    report = json.loads(capsys.readouterr().out)
    assert set(report) >= {
        "parameters",
        "rms_px_before",
        "rms_px_after",
        "points",
        "outliers",
        "unobservable",
        "converged",
    }
    assert report["rms_px_after"] < report["rms_px_before"]
    assert (tmp_path / "cal" / "scene.yaml").is_file()
    # The updated scene is a valid scene with the lever moved by about 4.5 cm.
    assert main(["scene", "check", str(tmp_path / "cal" / "scene.yaml")]) == 0


def test_errors_are_messages_not_tracebacks(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["scene", "check", "nowhere"]) == 2
    assert "neither a built-in scene" in capsys.readouterr().err
    corr = tmp_path / "corr.json"
    corr.write_text('{"points": []}')
    assert main(["calibrate", "smoke-lever", str(corr), "--estimate", "lever.yaw"]) == 2
    assert "click at least 1 more" in capsys.readouterr().err
