"""Attacks on ``teletwin fit`` and ``teletwin perceive`` (issue 10 §3, "Point clouds").

Every input file is made here with numpy and ``struct`` alone (never with the reader under
test), so the same bytes go to every tree: truncated, renamed and 0-byte files, headers that
lie about their bodies, ascii garbage, PLY with negative counts, PCL's ``binary_compressed``
(an LZF stream of literal runs, the simplest valid one), PCL's own 20-point cylinder test case
with its normals, uniform noise that holds no shape, as many points as parameters, and clouds
of 1–5 M points. A command that exits 0 on a file it should refuse, "finds" a shape in noise,
reports an undetermined fit as exact, or gets a correct file wrong, is silent-wrong; one that
runs past its timeout on a large cloud is a hang.
"""

from __future__ import annotations

import json
import struct
import subprocess
from collections.abc import Callable
from pathlib import Path

import numpy as np

from bench.hardening.harness import Case

__all__ = ["cases"]

Check = Callable[[subprocess.CompletedProcess[str]], bool]
PCL_CYLINDER = (
    Path(__file__).parents[2]
    / "tests"
    / "perception"
    / "data"
    / "pcl_cylinder_binary_compressed.pcd"
)


def _err_names(*words: str) -> Check:
    def check(proc: subprocess.CompletedProcess[str]) -> bool:
        lines = proc.stderr.strip().splitlines()
        return bool(lines) and all(w in lines[-1] for w in words) and len(lines[-1]) < 600

    return check


def _json_ok(test: Callable[[dict], bool]) -> Check:
    def check(proc: subprocess.CompletedProcess[str]) -> bool:
        try:
            return bool(test(json.loads(proc.stdout.strip().splitlines()[-1])))
        except (ValueError, IndexError, KeyError, TypeError):
            return False

    return check


def _pcd_head(fields: str, sizes: str, types: str, n: int, data: str, extra: str = "") -> bytes:
    k = len(fields.split())
    return (
        f"VERSION 0.7\nFIELDS {fields}\nSIZE {sizes}\nTYPE {types}\nCOUNT {' '.join(['1'] * k)}\n"
        f"WIDTH {n}\nHEIGHT 1\n{extra}VIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA {data}\n"
    ).encode()


def _binary_pcd(points: np.ndarray, n_declared: int | None = None) -> bytes:
    n = len(points) if n_declared is None else n_declared
    return (
        _pcd_head("x y z", "4 4 4", "F F F", n, "binary")
        + np.ascontiguousarray(points, "<f4").tobytes()
    )


def _ascii_pcd(points: np.ndarray) -> bytes:
    rows = "".join(" ".join(f"{v:.7g}" for v in p) + "\n" for p in points)
    return _pcd_head("x y z", "4 4 4", "F F F", len(points), "ascii") + rows.encode()


def _lzf_literals(raw: bytes) -> bytes:
    """A valid LZF stream of literal runs only (control byte len − 1, then ≤ 32 bytes)."""
    out = bytearray()
    for i in range(0, len(raw), 32):
        chunk = raw[i : i + 32]
        out.append(len(chunk) - 1)
        out += chunk
    return bytes(out)


def _compressed_pcd(points: np.ndarray) -> bytes:
    p = np.ascontiguousarray(points, "<f4")
    raw = b"".join(np.ascontiguousarray(p[:, i]).tobytes() for i in range(3))  # field-major
    packed = _lzf_literals(raw)
    head = _pcd_head("x y z", "4 4 4", "F F F", len(p), "binary_compressed")
    return head + struct.pack("<II", len(packed), len(raw)) + packed


def _ball(rng: np.random.Generator, n: int, noise_m: float = 0.0005) -> np.ndarray:
    v = rng.standard_normal((n, 3))
    v[:, 2] = -np.abs(v[:, 2])
    p = np.array([0.05, 0.0, 0.8]) + 0.035 * v / np.linalg.norm(v, axis=1, keepdims=True)
    return p + noise_m * rng.standard_normal((n, 3))


def _pipe(rng: np.random.Generator, n: int) -> np.ndarray:
    ang = rng.uniform(-1.2, 1.2, n)
    pts = np.column_stack(
        [0.05 * np.sin(ang), rng.uniform(-0.15, 0.15, n), 0.8 - 0.05 * np.cos(ang)]
    )
    return pts + 0.0003 * rng.standard_normal((n, 3))


def _sphere_ok(r: float = 0.035, tol: float = 5e-4) -> Check:
    return _json_ok(lambda d: abs(d["radius"] - r) < tol)


def _pcl_cylinder_ok(d: dict) -> bool:
    ax = d["axis_point"]
    return abs(ax[0] + 0.5) < 1e-3 and abs(ax[1] - 1.7) < 1e-3 and abs(d["radius"] - 0.5) < 1e-3


def _write(tmp: Path, name: str, data: bytes | str) -> str:
    path = tmp / name
    path.write_bytes(data.encode() if isinstance(data, str) else data)
    return str(path)


def _file_cases(tmp: Path, rng: np.random.Generator) -> list[Case]:
    ball = _ball(rng, 800)
    good = _binary_pcd(ball)
    ply_head = "ply\nformat ascii 1.0\nelement vertex %s\nproperty float x\nproperty float y\n"
    ply_head += "property float z\nend_header\n"
    bad: list[tuple[str, str, bytes | str, tuple[str, ...]]] = [
        ("truncated binary PCD", "cut.pcd", good[: len(good) // 2], ("cut.pcd",)),
        ("binary PCD: POINTS 10 over 3,000 points", "lie.pcd",
         _binary_pcd(_ball(rng, 3000), n_declared=10), ("lie.pcd", "POINTS")),
        ("binary PCD: POINTS 10^12", "huge.pcd", _binary_pcd(ball, n_declared=10**12),
         ("huge.pcd",)),
        ("WIDTH 1.5", "w.pcd", _ascii_pcd(ball[:3]).replace(b"WIDTH 3", b"WIDTH 1.5"),
         ("w.pcd", "WIDTH")),
        ("WIDTH × HEIGHT ≠ POINTS", "wh.pcd",
         _ascii_pcd(ball[:4]).replace(b"WIDTH 4\nHEIGHT 1", b"WIDTH 2\nHEIGHT 3"),
         ("wh.pcd", "WIDTH")),
        ("POINTS -3", "neg.pcd", _ascii_pcd(ball[:3]).replace(b"POINTS 3", b"POINTS -3"),
         ("neg.pcd", "POINTS")),
        ("a non-number in an ascii row", "nan.pcd",
         _pcd_head("x y z", "4 4 4", "F F F", 2, "ascii") + b"1 2 3\n1 zz 3\n", ("nan.pcd",)),
        ("a short ascii row", "short.pcd",
         _pcd_head("x y z", "4 4 4", "F F F", 2, "ascii") + b"1 2 3\n1 2\n", ("short.pcd",)),
        ("ascii garbage as PCD", "garbage.pcd", bytes(rng.integers(32, 127, 4000, np.uint8)),
         ("garbage.pcd",)),
        ("binary garbage as PCD", "bin.pcd", bytes(rng.integers(0, 256, 4000, np.uint8)),
         ("bin.pcd",)),
        ("0-byte .pcd", "e.pcd", b"", ("e.pcd",)),
        ("0-byte .ply", "e.ply", b"", ("e.ply",)),
        ("0-byte .xyz", "e.xyz", b"", ("e.xyz",)),
        ("0-byte .npy", "e.npy", b"", ("e.npy",)),
        ("a PLY renamed .pcd", "ply.pcd", ply_head % 1 + "1 2 3\n", ("ply.pcd",)),
        ("a PCD renamed .ply", "pcd.ply", good, ("pcd.ply",)),
        ("PLY element vertex -1", "neg.ply", ply_head % -1 + "1 2 3\n", ("neg.ply", "-1")),
        ("binary PLY element vertex -5", "negb.ply",
         (ply_head % -5).replace("ascii", "binary_little_endian").encode()
         + np.zeros(60, "<f4").tobytes(), ("negb.ply", "-5")),
        ("PLY vertex count 'many'", "many.ply", ply_head % "many", ("many.ply",)),
        ("PLY big-endian", "be.ply", (ply_head % 1).replace("ascii", "binary_big_endian"),
         ("be.ply", "binary_little_endian")),
        ("PLY with a non-number", "nn.ply", ply_head % 2 + "1 2 3\n4 x 6\n", ("nn.ply",)),
        ("PLY duplicate property", "dup.ply",
         (ply_head % 1).replace("float y", "float x") + "1 2 3\n", ("dup.ply",)),
        ("PCD duplicate field", "dup.pcd",
         _pcd_head("x y z x", "4 4 4 4", "F F F F", 1, "ascii") + b"1 2 3 4\n", ("dup.pcd",)),
        ("PCD TYPE F SIZE 2", "f2.pcd", _pcd_head("x y z", "2 2 2", "F F F", 0, "binary"),
         ("f2.pcd", "SIZE")),
        ("PCD VIEWPOINT nan", "vp.pcd",
         _ascii_pcd(ball[:4]).replace(b"VIEWPOINT 0 0 0 1 0 0 0", b"VIEWPOINT 0 0 nan 1 0 0 0"),
         ("vp.pcd", "VIEWPOINT")),
        ("binary_compressed cut short", "cc.pcd", _compressed_pcd(ball)[:-100], ("cc.pcd",)),
        ("binary_compressed lying sizes", "cl.pcd",
         _pcd_head("x y z", "4 4 4", "F F F", 800, "binary_compressed")
         + struct.pack("<II", 10, 10) + _lzf_literals(b"0123456789"), ("cl.pcd",)),
        ("binary_compressed bad back-reference", "cb.pcd",
         _pcd_head("x y z", "4 4 4", "F F F", 1, "binary_compressed")
         + struct.pack("<II", 3, 12) + bytes([0x20, 0x40, 0]), ("cb.pcd",)),
        ("DATA binary_packed", "bp.pcd", _pcd_head("x y z", "4 4 4", "F F F", 0, "binary_packed"),
         ("bp.pcd", "valid")),
        ("no DATA line", "nd.pcd", b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS 0\n",
         ("nd.pcd", "DATA")),
        ("header of 10,000 lines", "long.pcd", b"# c\n" * 10_000, ("long.pcd",)),
        ("xyz with two columns", "two.xyz", "1 2\n3 4\n", ("two.xyz",)),
        ("xyz with words", "words.xyz", "one two three\n", ("words.xyz",)),
    ]  # fmt: skip
    out = [
        Case(f"fit sphere: {name}", ("fit", "sphere", _write(tmp, fname, data)),
             check=_err_names(*words))
        for name, fname, data, words in bad
    ]  # fmt: skip
    npz = tmp / "z.npz"
    np.savez(npz, a=np.zeros((5, 3)))
    out.append(Case("fit: an .npz renamed .npy", ("fit", "sphere", str(npz.rename(tmp / "z.npy"))),
                    check=_err_names("z.npy")))  # fmt: skip
    obj = tmp / "obj.npy"
    np.save(obj, np.array([{"a": 1}] * 4, dtype=object), allow_pickle=True)
    out.append(
        Case("fit: a pickled .npy", ("fit", "sphere", str(obj)), check=_err_names("obj.npy"))
    )
    one_d = tmp / "flat.npy"
    np.save(one_d, np.zeros(12))
    out.append(Case("fit: a 1-D .npy", ("fit", "sphere", str(one_d)), check=_err_names("flat.npy")))
    out += [
        Case("fit: unknown extension", ("fit", "sphere", _write(tmp, "a.las", b"x")),
             check=_err_names("a.las", ".pcd")),
        Case("fit: a folder", ("fit", "sphere", str(tmp)), check=_err_names(tmp.name)),
        Case("fit: a missing file", ("fit", "sphere", str(tmp / "nope.pcd")),
             check=_err_names("nope.pcd")),
    ]  # fmt: skip
    return out


def _fit_cases(tmp: Path, rng: np.random.Generator) -> list[Case]:
    ball = _ball(rng, 800)
    noise = rng.uniform(-0.5, 0.5, (3000, 3)) + np.array([0.0, 0.0, 1.5])
    noise_path = _write(tmp, "noise.pcd", _binary_pcd(noise))
    v = rng.standard_normal((4, 3))
    four = np.array([0.0, 0.0, 1.0]) + 0.1 * v / np.linalg.norm(v, axis=1, keepdims=True)
    wall = np.column_stack([rng.uniform(-1, 1, (400, 2)), np.full(400, 2.0)])
    wall[7] = np.nan
    pcl_ascii = tmp / "pcl_ascii.pcd"
    pcl_pts, pcl_nrm = _pcl_cylinder()
    rows = "".join(
        " ".join(f"{v:.6f}" for v in (*p, *n)) + "\n" for p, n in zip(pcl_pts, pcl_nrm, strict=True)
    )
    pcl_ascii.write_bytes(
        _pcd_head("x y z normal_x normal_y normal_z", "4 4 4 4 4 4", "F F F F F F", 20, "ascii")
        + rows.encode()
    )
    padded = _pcd_head("x y z _ _", "4 4 4 1 1", "F F F U U", len(ball), "binary")
    rec = np.zeros(
        len(ball), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("a", "u1"), ("b", "u1")]
    )
    rec["x"], rec["y"], rec["z"] = ball.T
    ball_pcd = _write(tmp, "ball.pcd", _binary_pcd(ball))
    wall_xyz = _write(tmp, "wall.xyz", "\n".join(" ".join(map(str, r)) for r in wall))
    line_pcd = _write(tmp, "line.pcd", _binary_pcd(np.outer(np.arange(9.0), [1, 2, 3])))
    t = ("--threshold", "0.002")
    return [
        Case("fit sphere: a ball (binary PCD)", ("fit", "sphere", ball_pcd, *t, "--json"),
             expect="ok", check=_sphere_ok()),
        Case("fit sphere: a ball (ascii PCD)",
             ("fit", "sphere", _write(tmp, "ball_a.pcd", _ascii_pcd(ball)), *t, "--json"),
             expect="ok", check=_sphere_ok()),
        Case("fit sphere: a ball (binary_compressed PCD)",
             ("fit", "sphere", _write(tmp, "ball_c.pcd", _compressed_pcd(ball)), *t, "--json"),
             expect="ok", check=_sphere_ok()),
        Case("fit sphere: PCL's '_' padding fields",
             ("fit", "sphere", _write(tmp, "pad.pcd", padded + rec.tobytes()), *t, "--json"),
             expect="ok", check=_sphere_ok()),
        Case("fit plane: a wall with a NaN row (xyz)",
             ("fit", "plane", wall_xyz,
              "--json"), expect="ok", check=_json_ok(lambda d: abs(abs(d["d"]) - 2.0) < 1e-6)),
        Case("fit cylinder: PCL's test case (binary_compressed, normals)",
             ("fit", "cylinder", str(PCL_CYLINDER), "--threshold", "0.03", "--json"),
             expect="ok", check=_json_ok(_pcl_cylinder_ok)),
        Case("fit cylinder: PCL's test case (ascii, normals)",
             ("fit", "cylinder", str(pcl_ascii), "--threshold", "0.03", "--json"),
             expect="ok", check=_json_ok(_pcl_cylinder_ok)),
        Case("fit cylinder: PCL's case, --normal-distance-weight 0.1",
             ("fit", "cylinder", str(pcl_ascii), "--threshold", "0.03", "--json",
              "--normal-distance-weight", "0.1"), expect="ok", check=_json_ok(_pcl_cylinder_ok)),
        Case("fit plane: uniform noise", ("fit", "plane", noise_path),
             check=_err_names("no plane found")),
        Case("fit cylinder: uniform noise", ("fit", "cylinder", noise_path),
             check=_err_names("no cylinder found")),
        Case("fit sphere: uniform noise", ("fit", "sphere", noise_path),
             check=_err_names("no sphere found")),
        Case("fit sphere: 4 points (as many as parameters)",
             ("fit", "sphere", _write(tmp, "four.pcd", _binary_pcd(four)), "--noise", "none",
              "--json"), expect="ok",
             check=_json_ok(lambda d: d["sigma"]["radius"] is None)),
        Case("fit plane: 3 points (as many as parameters)",
             ("fit", "plane", _write(tmp, "three.pcd", _binary_pcd(four[:3])), "--json"),
             expect="ok", check=_json_ok(lambda d: d["sigma"]["d"] is None)),
        Case("fit sphere: 3 points", ("fit", "sphere", _write(tmp, "3.pcd", _binary_pcd(four[:3]))),
             check=_err_names("3 points")),
        Case("fit plane: collinear points",
             ("fit", "plane", line_pcd),
             check=_err_names("no plane found")),
        Case("fit sphere: all rows NaN",
             ("fit", "sphere", _write(tmp, "allnan.pcd", _binary_pcd(np.full((9, 3), np.nan)))),
             check=_err_names("0 points")),
        *[Case(f"fit sphere {' '.join(o)}", ("fit", "sphere", ball_pcd, *o),
               check=_err_names(o[0].lstrip("-").split("-")[0]))
          for o in (("--threshold", "0"), ("--threshold", "-1"), ("--threshold", "nan"),
                    ("--radius-max", "-1"), ("--radius-min", "inf"), ("--max-points", "0"),
                    ("--min-support", "-1"), ("--normal-distance-weight", "2"),
                    ("--origin", "nan", "0", "0"))],
    ]  # fmt: skip


def _pcl_cylinder() -> tuple[np.ndarray, np.ndarray]:
    """PCL's 20 points and normals (test_sample_consensus_quadric_models.cpp), as printed."""
    p = [
        (-0.499902, 2.199701, 0.000008),
        (-0.875397, 2.030177, 0.050104),
        (-0.995875, 1.635973, 0.099846),
        (-0.779523, 1.285527, 0.149961),
        (-0.373285, 1.216488, 0.199959),
        (-0.052893, 1.475973, 0.250101),
        (-0.036558, 1.887591, 0.299839),
        (-0.335048, 2.171994, 0.350001),
        (-0.745456, 2.135528, 0.400072),
        (-0.989282, 1.803311, 0.449983),
        (-0.900651, 1.400701, 0.500126),
        (-0.539658, 1.201468, 0.550079),
        (-0.151875, 1.340951, 0.599983),
        (-0.000724, 1.724373, 0.649882),
        (-0.188573, 2.090983, 0.699854),
        (-0.587925, 2.192257, 0.749956),
        (-0.927724, 1.958846, 0.800008),
        (-0.976888, 1.549655, 0.849970),
        (-0.702003, 1.242707, 0.899954),
        (-0.289916, 1.246296, 0.950075),
    ]
    n = [(0.000098, 1.000098, 0.000008), (-0.750891, 0.660413, 0.000104),
         (-0.991765, -0.127949, -0.000154), (-0.558918, -0.829439, -0.000039),
         (0.253627, -0.967447, -0.000041), (0.894105, -0.447965, 0.000101),
         (0.926852, 0.375543, -0.000161), (0.329948, 0.943941, 0.000001),
         (-0.490966, 0.871203, 0.000072), (-0.978507, 0.206425, -0.000017),
         (-0.801227, -0.598534, 0.000126), (-0.079447, -0.996697, 0.000079),
         (0.696154, -0.717889, -0.000017), (0.998685, 0.048502, -0.000118),
         (0.622933, 0.782133, -0.000146), (-0.175948, 0.984480, -0.000044),
         (-0.855476, 0.517824, 0.000008), (-0.953769, -0.300571, -0.000030),
         (-0.404035, -0.914700, -0.000046), (0.420154, -0.907445, 0.000075)]  # fmt: skip
    return np.array(p), np.array(n)


def _large_cases(tmp: Path, rng: np.random.Generator) -> list[Case]:
    """Millions of points; a fit must finish within the timeout (a quarter-speed machine)."""
    big_ball = _write(tmp, "ball5m.pcd", _binary_pcd(_ball(rng, 5_000_000)))
    big_pipe = _write(tmp, "pipe1m.pcd", _binary_pcd(_pipe(rng, 1_000_000)))
    wall = np.column_stack(
        [rng.uniform(-1, 1, (5_000_000, 2)), 2.0 + 0.001 * rng.standard_normal(5_000_000)]
    )
    big_wall = _write(tmp, "wall5m.pcd", _binary_pcd(wall))
    said = _json_ok(lambda d: d["points"]["fitted"] < d["points"]["total"])
    return [
        Case("fit sphere: 5 M points", ("fit", "sphere", big_ball, "--threshold", "0.002",
             "--json"), expect="ok", check=_sphere_ok(), timeout_s=60.0),
        Case("fit sphere: 5 M points, subsample stated", ("fit", "sphere", big_ball,
             "--threshold", "0.002", "--json"), expect="ok", check=said, timeout_s=60.0),
        Case("fit plane: 5 M points", ("fit", "plane", big_wall, "--threshold", "0.003", "--json"),
             expect="ok", check=_json_ok(lambda d: abs(abs(d["d"]) - 2.0) < 1e-4), timeout_s=60.0),
        Case("fit cylinder: 1 M points", ("fit", "cylinder", big_pipe, "--threshold", "0.002",
             "--json"), expect="ok", check=_json_ok(lambda d: abs(d["radius"] - 0.05) < 5e-4),
             timeout_s=60.0),
    ]  # fmt: skip


def _perceive_cases(tmp: Path) -> list[Case]:
    from teletwin.perception.synthetic import render_ball_scene

    f = render_ball_scene(np.random.default_rng(3), distance_m=0.75)
    frame = tmp / "frame.npz"
    np.savez(frame, rgb=f.rgb, depth=f.depth_m, K=f.intrinsics.K,
             T_world_sensor=f.T_world_sensor.as_matrix())  # fmt: skip
    truth = f.ball_center_world

    def found(d: dict) -> bool:
        return (
            bool(d["found"])
            and float(np.linalg.norm(np.array(d["ball_world"]["center"]) - truth)) < 2e-3
        )

    rgb, depth, K = f.rgb, f.depth_m, f.intrinsics.K
    (tmp / "empty.npz").write_bytes(b"")
    np.save(tmp / "arr.npy", np.zeros((4, 4)))
    (tmp / "arr.npy").rename(tmp / "arr.npz")
    (tmp / "text.npz").write_text("rgb depth K\n")
    variants = {
        "nodepth.npz": {"rgb": rgb, "K": K},
        "shape.npz": {"rgb": rgb, "depth": depth[:10], "K": K},
        "kstr.npz": {"rgb": rgb, "depth": depth, "K": np.array(["a"] * 9).reshape(3, 3)},
        "knan.npz": {"rgb": rgb, "depth": depth, "K": np.full((3, 3), np.nan)},
        "rgbf.npz": {"rgb": rgb.astype(float), "depth": depth, "K": K},
        "t33.npz": {"rgb": rgb, "depth": depth, "K": K, "T_world_sensor": np.eye(3)},
        "dbool.npz": {"rgb": rgb, "depth": depth > 0, "K": K},
    }
    for name, arrays in variants.items():
        np.savez(tmp / name, **arrays)
    return [
        Case("perceive: a rendered frame", ("perceive", str(frame), "--json"), expect="ok",
             check=_json_ok(found)),
        Case("perceive: 0-byte .npz", ("perceive", str(tmp / "empty.npz")),
             check=_err_names("empty.npz")),
        Case("perceive: a .npy renamed .npz", ("perceive", str(tmp / "arr.npz")),
             check=_err_names("arr.npz")),
        Case("perceive: text renamed .npz", ("perceive", str(tmp / "text.npz")),
             check=_err_names("text.npz")),
        Case("perceive: missing file", ("perceive", str(tmp / "none.npz")),
             check=_err_names("none.npz")),
        *[Case(f"perceive: {name}", ("perceive", str(tmp / name)), check=_err_names(name))
          for name in variants],
        Case("perceive --hue 400 0", ("perceive", str(frame), "--hue", "400", "0"),
             check=_err_names("--hue")),
    ]  # fmt: skip


def cases(tmp: Path) -> list[Case]:
    rng = np.random.default_rng(0)
    return [
        *_file_cases(tmp, rng),
        *_fit_cases(tmp, rng),
        *_perceive_cases(tmp),
        *_large_cases(tmp, rng),
    ]
