import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from teletwin.cli.fit import DEFAULT_MAX_POINTS, run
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
    assert set(out) == {"model", "center", "radius", "inliers", "rms", "sigma", "points",
                        "warnings"}  # fmt: skip
    assert out["points"] == {"total": 800, "fitted": 800} and out["warnings"] == []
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
    assert "1 rows with NaN/inf dropped" in text and "d       +2.000000 ± 0.000000 m" in text
    assert "fitted on" not in text  # 299 points: nothing was subsampled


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


PCL_CYLINDER = (
    Path(__file__).parents[1] / "perception" / "data" / "pcl_cylinder_binary_compressed.pcd"
)


@pytest.mark.parametrize("weight", ["0", "0.1"])
def test_fit_cylinder_uses_the_normals_in_the_file(capsys, weight: str) -> None:
    # PCL's cylinder test case: 20 points + normals, expected axis (-0.5, 1.7), r 0.5 ± 1e-3.
    # Before, teletwin could not read the file; estimating normals from 16 neighbours of 20
    # sparse points it found 5 inliers and an axis 72° off.
    argv = ["cylinder", str(PCL_CYLINDER), "--threshold", "0.03", "--json",
            "--normal-distance-weight", weight]  # fmt: skip
    assert run(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["inliers"] == 20 and abs(out["radius"] - 0.5) < 1e-3
    assert abs(out["axis_point"][0] + 0.5) < 1e-3 and abs(out["axis_point"][1] - 1.7) < 1e-3


def test_uniform_noise_is_no_shape_and_says_how_to_accept_it(tmp_path, capsys) -> None:
    # Before: "plane … inliers 39" and exit 0 on 3,000 points of uniform noise.
    pts = np.random.default_rng(0).uniform(-0.5, 0.5, (3000, 3)) + np.array([0, 0, 1.5])
    path = write_cloud(tmp_path / "noise.pcd", pts)
    for model in ("plane", "cylinder"):
        assert run([model, str(path)]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and f"no {model} found: the best {model} has" in err
        assert "points with no surface" in err and "--min-support 1.5 × chance" in err
    assert run(["plane", str(path), "--min-support", "0"]) == 0


def test_as_many_points_as_parameters_warns_and_reports_null_sigma(tmp_path, capsys) -> None:
    # Before: rms 8.6e-17 and σ ≈ 1e-15, as if four points measured a sphere exactly.
    v = np.random.default_rng(1).normal(size=(4, 3))
    path = write_cloud(
        tmp_path / "four.xyz", [0, 0, 1] + 0.1 * v / np.linalg.norm(v, axis=1)[:, None]
    )
    assert run(["sphere", str(path), "--noise", "none", "--json"]) == 0
    captured = capsys.readouterr()
    out = json.loads(captured.out)
    assert out["sigma"] == {"center": [None, None, None], "radius": None}
    warning = captured.err.strip()
    assert len(warning.splitlines()) == 1
    assert warning.startswith("teletwin: warning: ") and "four.xyz: undetermined" in warning
    assert run(["sphere", str(path), "--noise", "none"]) == 0
    assert "± inf" in capsys.readouterr().out


def test_a_large_cloud_is_subsampled_and_the_output_says_so(tmp_path, capsys) -> None:
    rng = np.random.default_rng(2)
    path = write_cloud(
        tmp_path / "ball.ply", _ball(rng, 3000) + 0.0005 * rng.standard_normal((3000, 3))
    )
    assert run(["sphere", str(path), "--threshold", "0.002", "--max-points", "1000"]) == 0
    text = capsys.readouterr().out
    assert ("fitted on 1000 of 3000 points (seeded random subsample, --max-points 1000; σ from "
            "those); "
            "inliers and rms over all 3000") in text  # fmt: skip
    assert run(["sphere", str(path), "--threshold", "0.002", "--max-points", "1000", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["points"] == {"total": 3000, "fitted": 1000}


def test_the_cli_default_is_the_library_default() -> None:
    from teletwin.perception.fit import DEFAULT_MAX_POINTS as LIBRARY

    assert DEFAULT_MAX_POINTS == LIBRARY


@pytest.mark.parametrize(
    ("option", "message"),
    [
        (
            ["--normal-distance-weight", "2"],
            "argument --normal-distance-weight: the weight must be between 0 and 1",
        ),
        (["--max-points", "5"], "argument --max-points: --max-points must be between 10 and"),
        (["--threshold", "0"], "argument --threshold: --threshold must be between"),
        (["--min-support", "-1"], "argument --min-support: --min-support must be between 0 and"),
        (["--radius-max", "nan"], "argument --radius-max: expected a finite number"),
    ],
)
def test_bad_options_are_one_line_errors(tmp_path, capsys, option, message) -> None:
    path = write_cloud(tmp_path / "b.pcd", _ball(np.random.default_rng(3)))
    with pytest.raises(SystemExit) as exc:
        run(["sphere", str(path), *option])
    assert exc.value.code == 2 and message in capsys.readouterr().err


def test_fit_on_a_small_file_imports_nothing_heavy(tmp_path) -> None:
    # Start-up: `teletwin fit` on a small file must not load OpenCV, matplotlib, MuJoCo or
    # SciPy (0.2 s alone); which modules load does not depend on the machine's speed.
    path = write_cloud(tmp_path / "b.pcd", _ball(np.random.default_rng(4)))
    code = (
        "import sys; from teletwin.cli.main import main; "
        f"rc = main(['fit', 'sphere', {str(path)!r}, '--threshold', '0.002']); "
        "print(sorted({m.split('.')[0] for m in sys.modules} & "
        "{'cv2', 'matplotlib', 'mujoco', 'scipy', 'viser'}), rc)"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.stdout.strip().splitlines()[-1] == "[] 0", done.stderr
