import json

import numpy as np

from teletwin.cli.fit import run
from teletwin.perception.cloud_io import write_cloud


def _ball(rng, n=800):
    v = rng.standard_normal((n, 3))
    v[:, 2] = -np.abs(v[:, 2])
    return np.array([0.05, 0.0, 0.8]) + 0.035 * v / np.linalg.norm(v, axis=1, keepdims=True)


def test_fit_sphere_json(tmp_path, capsys) -> None:
    rng = np.random.default_rng(0)
    pts = _ball(rng) + 0.0005 * rng.standard_normal((800, 3))
    path = write_cloud(tmp_path / "ball.pcd", pts)
    assert run(["sphere", str(path), "--threshold", "0.002", "--radius-max", "0.1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == {"model", "center", "radius", "inliers", "rms", "sigma"}
    assert out["model"] == "sphere" and abs(out["radius"] - 0.035) < 3e-4
    assert np.linalg.norm(np.array(out["center"]) - [0.05, 0, 0.8]) < 3e-4


def test_fit_plane_text_and_nan_rows(tmp_path, capsys) -> None:
    rng = np.random.default_rng(1)
    pts = np.column_stack([rng.uniform(-1, 1, (300, 2)), np.full(300, 2.0)])
    pts[5] = np.nan
    path = tmp_path / "wall.xyz"
    np.savetxt(path, pts)
    assert run(["plane", str(path), "--threshold", "0.01"]) == 0
    text = capsys.readouterr().out
    assert "1 rows with NaN/inf dropped" in text and "d       +2.000000 m" in text


def test_fit_failures_are_one_line_errors(tmp_path, capsys) -> None:
    path = write_cloud(tmp_path / "three.pcd", np.array([[0, 0, 1], [0, 1, 1], [1, 0, 1.0]]))
    assert run(["sphere", str(path)]) == 2
    assert "no sphere found: 3 points, need ≥ 4" in capsys.readouterr().err
    (tmp_path / "bad.pcd").write_text("FIELDS x y z\nSIZE 4 4\n")
    assert run(["sphere", str(tmp_path / "bad.pcd")]) == 2
    assert "bad.pcd:" in capsys.readouterr().err


def test_fit_cylinder_json(tmp_path, capsys) -> None:
    rng = np.random.default_rng(2)
    ang = rng.uniform(-1.2, 1.2, 1500)
    y = rng.uniform(-0.15, 0.15, 1500)
    pts = np.column_stack([0.05 * np.sin(ang), y, 0.8 - 0.05 * np.cos(ang)])
    path = write_cloud(tmp_path / "pipe.ply", pts + 0.0003 * rng.standard_normal(pts.shape))
    assert run(["cylinder", str(path), "--threshold", "0.002", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["model"] == "cylinder" and abs(out["radius"] - 0.05) < 5e-4
    assert abs(abs(out["axis_direction"][1]) - 1.0) < 1e-3
