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


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda p: p.write_bytes(b""), "x.npz: is empty (0 bytes); valid: np.savez"),
        (lambda p: np.save(p.with_suffix(".npy"), np.zeros((4, 4))) or
         p.with_suffix(".npy").rename(p), "is a single .npy array, not an .npz archive"),
        (lambda p: p.write_text("rgb depth K\n"), "cannot read as .npz"),
        (lambda p: np.savez(p, rgb=np.zeros((4, 4, 3), np.uint8), depth=np.zeros((4, 4), bool),
                            K=np.eye(3)), "depth must be H×W real numbers"),
        (lambda p: np.savez(p, rgb=np.zeros((4, 4, 3), np.uint8), depth=np.zeros((4, 4)),
                            K=np.array(["a"] * 9).reshape(3, 3)), "K must be a finite 3×3 real"),
        (lambda p: np.savez(p, rgb=np.zeros((4, 4, 3), np.uint8), depth=np.zeros((4, 4)),
                            K=np.eye(3), T_world_sensor=np.eye(3)),
         "T_world_sensor must be a 4×4 real matrix"),
    ],
)  # fmt: skip
def test_perceive_refuses_files_that_are_not_frames(tmp_path, capsys, make, message) -> None:
    # Before: a 0-byte file was EOFError and a renamed .npy a TypeError, both tracebacks.
    path = tmp_path / "x.npz"
    make(path)
    assert run([str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err


@pytest.mark.parametrize(
    "content", [b'{"points": []}\n', b"\x80\x04K\x01.", b"PK"], ids=["json", "pickle", "short"]
)
def test_perceive_names_a_file_that_is_no_numpy_file_without_pickle_advice(
    tmp_path, capsys, content
) -> None:
    # Before: np.load took the README's out/corr.json for a pickle and the one line said
    # "If you trust the file you can load it unsafely using the `allow_pickle=` keyword".
    path = tmp_path / "corr.json"
    path.write_bytes(content)
    assert run([str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (
        f"teletwin: error: {path}: cannot read as .npz: it is neither a zip archive "
        "(np.savez) nor a .npy array; valid: np.savez(path, rgb=…, depth=…, K=…)"
    )
