"""``teletwin site render`` / ``capture`` / ``info``, through their handler and ``main``."""

from __future__ import annotations

import json
import re
from pathlib import Path

import cv2
import numpy as np
import pytest

from teletwin.cli.main import main
from teletwin.cli.site import run
from teletwin.errors import SceneError, SimError


def test_render_writes_a_png_of_the_right_size(tmp_path: Path) -> None:
    out = tmp_path / "left.png"
    assert run(["site", "render", "space-ball", "--camera", "rgbd", "--depth", "-o", str(out)]) == 0
    img = cv2.imread(str(out))
    assert img is not None and img.shape == (480, 640, 3)
    assert (img.sum(axis=2) == 0).mean() < 0.5  # mostly valid depth, coloured


def test_info_lists_bodies_cameras_and_sensors(capsys: pytest.CaptureFixture[str]) -> None:
    assert run(["site", "info", "smoke-lever"]) == 0
    text = capsys.readouterr().out
    for expected in ("robot/gripper", "lever/handle", "left", "wrist F/T", "fan fan: on=False"):
        assert expected in text


def test_bad_world_and_camera_raise_typed_errors(tmp_path: Path) -> None:
    bad = tmp_path / "w.yaml"
    bad.write_text("scene: smoke-lever\nerrors: {lever.positon.x: 0.01}\n")
    with pytest.raises(SceneError, match="unknown parameter"):
        run(["site", "info", str(bad)])
    with pytest.raises(SimError, match="cameras"):
        run(["site", "render", "smoke-lever", "--camera", "rgbd", "-o", str(tmp_path / "x.png")])


def test_capture_writes_what_perceive_and_fit_read(tmp_path: Path, capsys) -> None:
    frame, cloud = tmp_path / "out" / "frame.npz", tmp_path / "out" / "ball.pcd"
    argv = ["site", "capture", "space-ball", "-o", str(frame), "--cloud", str(cloud)]
    assert main([*argv, "--hue", "340", "20"]) == 0
    capsys.readouterr()
    assert main(["perceive", str(frame), "--json"]) == 0
    seen = json.loads(capsys.readouterr().out)
    assert seen["sphere_sensor"]["radius"] == pytest.approx(0.035, abs=1e-3)  # the 35 mm ball
    assert main(["fit", "sphere", str(cloud), "--json"]) == 0
    fitted = json.loads(capsys.readouterr().out)
    assert fitted["radius"] == pytest.approx(0.035, abs=1e-3)
    # The cloud is the frame's red pixels in the sensor frame: both see the same ball.
    assert np.allclose(fitted["center"], seen["sphere_sensor"]["center"], atol=2e-3)


def test_capture_needs_an_rgbd_sensor(tmp_path: Path, capsys) -> None:
    assert main(["site", "capture", "smoke-lever", "-o", str(tmp_path / "f.npz")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "rgbd" in err[0]


def test_info_counts_what_it_lists(capsys) -> None:
    assert run(["site", "info", "space-ball"]) == 0
    text = capsys.readouterr().out
    head = re.search(r"(\d+) bodies, (\d+) joints, (\d+) actuators", text)
    assert head is not None
    listed = {
        section: len(
            re.search(rf"^{section} \(\d+.*?\):\n((?:  .*\n)*)", text, re.M)[1].splitlines()
        )
        for section in ("bodies", "joints", "actuators")
    }
    # space-ball: 8 robot links, table, ball, box, cylinder; 6 arm/finger joints + the ball's free
    assert listed == {"bodies": 12, "joints": 7, "actuators": 6}
    assert tuple(int(g) for g in head.groups()) == (12, 7, 6)
    assert "ball/free" in text
