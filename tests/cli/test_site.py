"""``teletwin site render`` / ``site info`` called through their handler."""

from __future__ import annotations

from pathlib import Path

import cv2
import pytest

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
