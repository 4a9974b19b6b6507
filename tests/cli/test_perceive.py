import json

import numpy as np
import pytest

from teletwin.cli.perceive import run
from teletwin.perception.synthetic import render_ball_scene


@pytest.fixture(scope="module")
def frame_file(tmp_path_factory):
    f = render_ball_scene(np.random.default_rng(3), distance_m=0.75)
    path = tmp_path_factory.mktemp("frames") / "frame.npz"
    np.savez(path, rgb=f.rgb, depth=f.depth_m, K=f.intrinsics.K,
             T_world_sensor=f.T_world_sensor.as_matrix())  # fmt: skip
    return path, f


def test_perceive_json_finds_the_ball(frame_file, capsys) -> None:
    path, f = frame_file
    assert run([str(path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["found"] and abs(out["ball_world"]["radius"] - 0.035) < 3e-4
    assert np.linalg.norm(np.array(out["ball_world"]["center"]) - f.ball_center_world) < 1e-3
    assert set(out["timings_ms"]) >= {"hue", "bilateral", "outliers", "sphere", "total"}


def test_perceive_text_with_a_hue_that_matches_nothing(frame_file, capsys) -> None:
    path, _ = frame_file
    assert run([str(path), "--hue", "170", "190"]) == 1  # cyan: nothing in the scene
    assert "no ball:" in capsys.readouterr().out


def test_perceive_bad_file(tmp_path, capsys) -> None:
    np.savez(tmp_path / "x.npz", rgb=np.zeros((4, 4, 3), np.uint8))
    assert run([str(tmp_path / "x.npz")]) == 2
    assert "missing array 'depth'" in capsys.readouterr().err
