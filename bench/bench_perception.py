"""Issue 4, RGB-D perception: accuracy and speed of the ball fit, side by side with PCL 1.13
and pyransac3d on identical cloud files.

Inputs (all generated here, reproducible from the seeds):

* frames — seeds 0–99: ``render_ball_scene(default_rng(seed), distance_m=U(0.6, 1.0))``, a
  red 35 mm ball on a table with 4 clutter objects, 640×480 Kinect v1 (f = 580 px) with the
  Nguyen σ_z model and 1/8 px disparity quantisation.
* full pipeline (ours only, it needs the RGB-D frame): hue (340°–20°, s ≥ 0.5, 0.1 ≤ l ≤ 0.9)
  → bilateral → cloud → radius outliers (r = 1 cm, k = 8) → MSAC sphere (t = 5 mm,
  r ∈ [10, 200] mm, p = 0.99) → ray-aligned refinement on raw depth.
* 70 % outliers — the hue-selected pixels plus random valid non-ball pixels from a window of
  3× the ball's box (table, clutter), 7/3 as many as the ball's: 70 % of what RANSAC sees.
  Success: |Δr| ≤ 1 mm and |Δc| ≤ 2 mm.
* cloud files (what PCL and pyransac3d get, and ours from the same file): the raw,
  unfiltered hue-selected points of each frame as binary PCD, clean and with 70 % outliers;
  each tool runs radius outlier removal (r = 1 cm, k = 8) then its sphere RANSAC at
  t = 5 mm, radius limits [10, 200] mm. PCL: ``SACSegmentation`` SACMODEL_SPHERE, SAC_RANSAC,
  probability 0.99 (adaptive), optimised coefficients. pyransac3d (no adaptive stop, no ROR):
  the ROR-filtered points, ``maxIteration`` = the 0.99-confidence count for the file's true
  inlier ratio after ROR.
* 3,000 points — 20 frames (seeds 1000–1019) at 0.65 m: 3,000 of the ball's raw points, and
  900 ball + 2,100 outlier points (70 %).

* noise not of the estimator's model (issue 10) — seeds 0–29, the same scenes rendered
  without noise, then one of: the Kinect v1 model the ray-weighted fit assumes ("model");
  that model after *lateral* noise (each pixel reads the true depth of a pixel displaced by
  N(0, 0.8 px) per axis, rounded: Nguyen 2012's lateral σ at 1 m); *flying pixels* (that
  model, then half of the pixels at depth edges — a 4-neighbour differing by > 5 cm — take a
  depth drawn uniformly between the nearest and farthest of their 3×3 neighbours); or a
  *different σ_z law* (Gaussian σ_z = 3 mm at every depth, no quantisation: a ToF-like
  sensor, against Nguyen's 1.2 + 1.9 (z − 0.4)² mm). The full pipeline runs on each with the
  ray-aligned σ_z-weighted refinement (``noise="kinect-v1"``) and, beside it, the
  point-to-surface one (``noise="none"``). ``python -m bench.bench_perception noise`` runs
  this part alone and updates its key in the results file.

Timing: ``time.perf_counter``, single thread, median over repeats; PCL times itself in-process
(file reading excluded). Rerun on a quiet machine: the 2 cores here are shared.
"""

from __future__ import annotations

import os

# Single thread, set before numpy is imported (a bench run alone in its process).
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import json
import platform
import random
import shutil
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from teletwin.camera import add_kinect_noise
from teletwin.errors import FitError
from teletwin.perception.cloud import Cloud
from teletwin.perception.cloud_io import read_cloud, write_cloud
from teletwin.perception.fit import fit_sphere
from teletwin.perception.hue import hue_mask
from teletwin.perception.outliers import radius_outlier_mask
from teletwin.perception.pipeline import BallPipelineOptions, ball_from_mask, perceive_ball
from teletwin.perception.ransac import required_iterations
from teletwin.perception.synthetic import SyntheticFrame, render_ball_scene

HERE = Path(__file__).parent
RESULT = HERE / "results" / "perception.json"
SEEDS = range(100)
SPEED_SEEDS = range(1000, 1020)
OUTLIER_FRACTION = 0.7
THRESHOLD_M = 0.005
RADIUS_LIMITS_M = (0.01, 0.2)
ROR = (0.01, 8)
OPTS = BallPipelineOptions()
SUCCESS = (0.001, 0.002)  # |Δr|, |Δc| in metres
NOISE_SEEDS = range(30)
LATERAL_SIGMA_PX = 0.8
EDGE_JUMP_M = 0.05
TOF_SIGMA_M = 0.003


def _times(fn: Any, repeats: int) -> tuple[list[float], Any]:
    out, ts = None, []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
    return ts, out


def _median_time(fn: Any, repeats: int) -> tuple[float, Any]:
    ts, out = _times(fn, repeats)
    return float(np.median(ts)), out


def _outlier_mask(frame: SyntheticFrame, selected: npt.NDArray[np.bool_], rng: np.random.Generator):
    rows, cols = np.nonzero(frame.ball_mask)
    h, w = selected.shape
    r0, r1, c0, c1 = rows.min(), rows.max(), cols.min(), cols.max()
    hr, hc = r1 - r0 + 1, c1 - c0 + 1
    box = np.zeros_like(selected)
    box[max(r0 - hr, 0) : min(r1 + hr + 1, h), max(c0 - hc, 0) : min(c1 + hc + 1, w)] = True
    pool = np.flatnonzero((box & ~frame.ball_mask & ~selected & (frame.depth_m > 0)).ravel())
    n_sel = int(np.count_nonzero(selected & (frame.depth_m > 0)))
    n_out = min(len(pool), int(np.ceil(n_sel * OUTLIER_FRACTION / (1 - OUTLIER_FRACTION))))
    extra = np.zeros(selected.size, dtype=bool)
    extra[rng.choice(pool, n_out, replace=False)] = True
    return selected | extra.reshape(selected.shape)


def _raw_points(frame: SyntheticFrame, mask: npt.NDArray[np.bool_]):
    K = frame.intrinsics
    rows, cols = np.nonzero(mask & (frame.depth_m > 0))
    z = frame.depth_m[rows, cols].astype(np.float64)
    pts = np.column_stack([(cols - K.cx) / K.fx * z, (rows - K.cy) / K.fy * z, z])
    return pts, frame.ball_mask[rows, cols]


def _errors(center, radius, frame: SyntheticFrame) -> tuple[float, float]:
    return abs(radius - frame.ball_radius_m), float(
        np.linalg.norm(center - frame.ball_center_sensor)
    )


def _stats(errs: list[tuple[float, float] | None]) -> dict[str, Any]:
    ok = [e for e in errs if e is not None]
    succ = [e for e in ok if e[0] <= SUCCESS[0] and e[1] <= SUCCESS[1]]
    out: dict[str, Any] = {"n": len(errs), "success_rate": len(succ) / len(errs)}
    if ok:
        r = np.array([e[0] for e in ok]) * 1e3
        c = np.array([e[1] for e in ok]) * 1e3
        out |= {
            "radius_err_mm_median": float(np.median(r)),
            "radius_err_mm_p95": float(np.percentile(r, 95)),
            "center_err_mm_median": float(np.median(c)),
            "center_err_mm_p95": float(np.percentile(c, 95)),
        }
    return out


def _lateral(depth_true: npt.NDArray, rng: np.random.Generator) -> npt.NDArray:
    """Each pixel reads the true depth of a pixel displaced by N(0, σ) per axis (rounded)."""
    h, w = depth_true.shape
    r, c = np.mgrid[0:h, 0:w]
    dr = np.rint(rng.normal(0.0, LATERAL_SIGMA_PX, (h, w))).astype(int)
    dc = np.rint(rng.normal(0.0, LATERAL_SIGMA_PX, (h, w))).astype(int)
    return add_kinect_noise(depth_true[np.clip(r + dr, 0, h - 1), np.clip(c + dc, 0, w - 1)], rng)


def _flying_pixels(depth_true: npt.NDArray, rng: np.random.Generator) -> npt.NDArray:
    """The Kinect model, then half the edge pixels take a depth between their neighbours'."""
    d = add_kinect_noise(depth_true, rng).astype(np.float64)
    pad = np.pad(np.where(d > 0, d, np.nan), 1, mode="edge")
    h, w = d.shape
    shifts = [pad[1 + i : 1 + i + h, 1 + j : 1 + j + w] for i in (-1, 0, 1) for j in (-1, 0, 1)]
    stack = np.stack(shifts)
    with warnings.catch_warnings():  # pixels with no valid neighbour: all-NaN, never edges
        warnings.simplefilter("ignore", RuntimeWarning)
        jump = np.nanmax(np.abs(stack[[1, 3, 5, 7]] - d), axis=0)
        lo, hi = np.nanmin(stack, axis=0), np.nanmax(stack, axis=0)
    edge = (d > 0) & (jump > EDGE_JUMP_M) & (rng.random(d.shape) < 0.5)
    d[edge] = lo[edge] + rng.random(int(edge.sum())) * (hi[edge] - lo[edge])
    return d.astype(np.float32)


def _tof(depth_true: npt.NDArray, rng: np.random.Generator) -> npt.NDArray:
    """Gaussian σ_z = 3 mm at every depth, no quantisation (another sensor's law)."""
    d = depth_true + TOF_SIGMA_M * rng.standard_normal(depth_true.shape)
    return np.where(depth_true > 0, d, 0.0).astype(np.float32)


NOISE_VARIANTS = {
    "model": lambda d, rng: add_kinect_noise(d, rng),
    "lateral": _lateral,
    "flying_pixels": _flying_pixels,
    "sigma_z_tof_3mm": _tof,
}


def noise_mismatch() -> dict[str, Any]:
    """Pipeline accuracy on frames whose noise is, and is not, the estimator's model."""
    out: dict[str, Any] = {}
    frames = []
    for seed in NOISE_SEEDS:
        rng = np.random.default_rng(seed)
        frames.append(render_ball_scene(rng, distance_m=float(rng.uniform(0.6, 1.0)), noise=False))
    for name, make in NOISE_VARIANTS.items():
        entry: dict[str, Any] = {}
        depths = [
            make(f.depth_true_m, np.random.default_rng(20_000 + i)) for i, f in enumerate(frames)
        ]
        for model in ("kinect-v1", "none"):
            opts = BallPipelineOptions(noise=model)  # type: ignore[arg-type]
            errs: list[tuple[float, float] | None] = []
            for seed, f, depth in zip(NOISE_SEEDS, frames, depths, strict=True):
                res = perceive_ball(f.rgb, depth, f.intrinsics, rng=np.random.default_rng(seed),
                                    options=opts)  # fmt: skip
                errs.append(
                    None if res.fit is None else _errors(res.fit.center_m, res.fit.radius_m, f)
                )
            entry[model] = _stats(errs)
        out[name] = entry
        print(f"  noise {name} done", flush=True)
    return out


def main_noise() -> dict[str, Any]:
    """Run :func:`noise_mismatch` alone and update its key in the results file."""
    result = json.loads(RESULT.read_text()) if RESULT.exists() else {}
    result["noise_mismatch"] = noise_mismatch()
    result.setdefault("inputs", {})["noise_mismatch"] = {
        "seeds": [NOISE_SEEDS.start, NOISE_SEEDS.stop - 1],
        "lateral_sigma_px": LATERAL_SIGMA_PX,
        "edge_jump_m": EDGE_JUMP_M,
        "flying_fraction_of_edge_pixels": 0.5,
        "tof_sigma_m": TOF_SIGMA_M,
    }
    RESULT.parent.mkdir(parents=True, exist_ok=True)
    RESULT.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result["noise_mismatch"], indent=1))
    return result


# --- issue 15: PCL's own captures, normals, the cylinder tutorial, large clouds ----------------

# PCL's test captures, taken at run time from a git directory of PointCloudLibrary/pcl (never
# committed here): TELETWIN_PCL_GIT_DIR, else the search tool's mirror if this machine has it.
PCL_GIT_DIRS = [
    os.environ.get("TELETWIN_PCL_GIT_DIR", ""),
    "/work/.mirror/PointCloudLibrary+pcl/repo",
]
CAPTURES = {
    # stereo, organised 640×480, the cylinder tutorial's own input (a mug on a table)
    "stereo_mug": "test/table_scene_mug_stereo_textured.pcd",
    # Kinect, organised 640×480: a milk carton and a Clorox bottle on a table
    "kinect_clorox": "test/milk_cartoon_all_small_clorox.pcd",
}
PASS_Z_M = (0.0, 1.5)
NORMALS_K = 50
SMOOTHING_PX, DEPTH_CHANGE = 10.0, 0.02
PLANE = {"threshold_m": 0.03, "weight": 0.1}
CYLINDER = {"threshold_m": 0.05, "weight": 0.1, "radius_m": (0.0, 0.1)}
PIPELINE_SEEDS = range(5)
# PCL cylinder RANSACs on shuffled clouds, beside its own order; ours runs as many seeds there.
PCL_DRAWS = 30
RADIUS_AGREEMENT_MM = 0.5  # the tolerance on the cylinder radius
_TUKEY_C = 4.685  # our refinement's biweight constant (perception.cylinder)
LARGE_N = 5_000_000


def _extract_captures(tmp: Path) -> tuple[dict[str, Path], str]:
    """PCL's captures as files in tmp, from the first git directory that has them."""
    for git_dir in [d for d in PCL_GIT_DIRS if d and Path(d).is_dir()]:
        out: dict[str, Path] = {}
        for name, path in CAPTURES.items():
            r = subprocess.run(
                ["git", "--git-dir", git_dir, "show", f"HEAD:{path}"],
                capture_output=True,
                check=False,
            )
            if r.returncode != 0 or r.stdout.startswith(b"version https://git-lfs"):
                continue
            (tmp / Path(path).name).write_bytes(r.stdout)
            out[name] = tmp / Path(path).name
        if out:
            rev = subprocess.run(
                ["git", "--git-dir", git_dir, "rev-parse", "HEAD"],
                capture_output=True,
                text=True,
                check=False,
            ).stdout.strip()
            return out, f"PointCloudLibrary/pcl {rev[:12]} (BSD-3-Clause), extracted at run time"
    return {}, "skipped: no git directory of PointCloudLibrary/pcl (set TELETWIN_PCL_GIT_DIR)"


def _finite(points: npt.NDArray[np.float64]) -> npt.NDArray[np.bool_]:
    # Column by column: np.all(np.isfinite(p), axis=1) takes 6 ms on 307,200 points, this 0.9.
    return np.isfinite(points[:, 0]) & np.isfinite(points[:, 1]) & np.isfinite(points[:, 2])


def _cloud(points: npt.NDArray[np.float64]) -> Cloud:
    """An unorganised Cloud of finite points (σ 1 mm: the fits here do not use it)."""
    return Cloud(points=points, sigma_z_m=np.full(len(points), 1e-3))


def _organised(cf: Any) -> Cloud:
    """The finite points of an organised file as an organised Cloud (pixel of each point)."""
    fin = np.flatnonzero(_finite(cf.points))
    rows, cols = np.divmod(fin, cf.width)
    return Cloud(
        points=np.take(cf.points, fin, axis=0),  # row gathers: 6× faster than cf.points[fin]
        sigma_z_m=np.full(len(fin), 1e-3),
        rows=rows,
        cols=cols,
        image_shape=(cf.height, cf.width),
    )


def _pass_z(points: npt.NDArray[np.float64]) -> npt.NDArray[np.bool_]:
    with np.errstate(invalid="ignore"):
        return _finite(points) & (points[:, 2] >= PASS_Z_M[0]) & (points[:, 2] <= PASS_Z_M[1])


def _angles_deg(a: npt.NDArray, b: npt.NDArray) -> npt.NDArray:
    an = a / np.linalg.norm(a, axis=1, keepdims=True)
    bn = b / np.linalg.norm(b, axis=1, keepdims=True)
    return np.degrees(np.arccos(np.clip(np.abs(np.einsum("ij,ij->i", an, bn)), 0.0, 1.0)))


def _agreement(ours: npt.NDArray, ok: npt.NDArray, pcl: npt.NDArray) -> dict[str, Any]:
    pok = np.all(np.isfinite(pcl), axis=1) & (np.linalg.norm(pcl, axis=1) > 0)
    both = ok & pok
    ang = _angles_deg(ours[both], pcl[both])
    return {
        "defined_ours": int(ok.sum()),
        "defined_pcl": int(pok.sum()),
        "defined_both": int(both.sum()),
        "angle_deg_median": float(np.median(ang)),
        "angle_deg_p95": float(np.percentile(ang, 95)),
        "angle_deg_p99": float(np.percentile(ang, 99)),
    }


def _pcl_exe(build: Path | None, name: str) -> Path | None:
    return None if build is None or not (build.parent / name).exists() else build.parent / name


def normals_on_captures(tmp: Path, files: dict[str, Path], pcl_sphere: Path | None) -> dict:
    """k-NN normals (k = 50) on the pass-through cloud, integral-image normals on the grid.

    Ours and PCL's in turn, 3 rounds of 2 runs each, so both see the same load; the median
    and the best of the 6 runs of each are reported (PCL: the median of its rounds' medians).
    """
    from teletwin.perception.integral_normals import integral_image_normals
    from teletwin.perception.normals import estimate_normals

    exe = _pcl_exe(pcl_sphere, "pcl_normals")
    out: dict[str, Any] = {}
    for name, path in files.items():
        cf = read_cloud(path)
        pts = cf.points[_pass_z(cf.points)]
        pass_file = write_cloud(tmp / f"{name}_pass.pcd", pts)  # what both tools read
        cloud = Cloud.from_points(read_cloud(pass_file).points)
        org = _organised(cf)
        fin = np.flatnonzero(np.all(np.isfinite(cf.points), axis=1))
        estimate_normals(cloud.select(np.arange(min(len(cloud), 1000))), k=NORMALS_K)  # compile
        ours = {
            "knn": lambda c=cloud: estimate_normals(c, k=NORMALS_K),
            "integral": lambda c=org: integral_image_normals(
                c, smoothing_px=SMOOTHING_PX, max_depth_change_factor=DEPTH_CHANGE
            ),
        }
        peers = {
            "knn": ("kdtree", [str(NORMALS_K)], pass_file),
            "integral": ("integral-covariance", [str(SMOOTHING_PX), str(DEPTH_CHANGE)], path),
        }
        ts: dict[str, list[float]] = {"knn": [], "integral": []}
        pcl_best: dict[str, list[float]] = {"knn": [], "integral": []}
        pcl_med: dict[str, list[float]] = {"knn": [], "integral": []}
        got: dict[str, Any] = {}
        pcl_normals: dict[str, Any] = {}
        cpu: dict[str, list[float]] = {"knn": [], "integral": []}
        pcl_cpu: dict[str, list[float]] = {"knn": [], "integral": []}
        for _ in range(3):
            for kind in ("knn", "integral"):
                for _ in range(2):
                    c0, t0 = time.process_time(), time.perf_counter()
                    got[kind] = ours[kind]()
                    ts[kind].append(time.perf_counter() - t0)
                    cpu[kind].append(time.process_time() - c0)
                if exe is None:
                    continue
                method, args, src = peers[kind]
                dump = tmp / f"{name}_{method}.f32"
                r = subprocess.run(
                    [str(exe), str(src), method, "2", str(dump), *args],
                    capture_output=True,
                    text=True,
                    check=True,
                )
                d = json.loads(r.stdout)
                pcl_best[kind].append(d["best_s"])
                pcl_med[kind].append(d["time_s"])
                pcl_cpu[kind].append(d["cpu_s"])
                pcl_normals[kind] = np.fromfile(dump, dtype=np.float32).reshape(-1, 4)[:, :3]
        (n_knn, ok_knn), (n_ii, ok_ii) = got["knn"], got["integral"]
        entry: dict[str, Any] = {
            "pass_points": len(cloud),
            "organised_points": len(org),
            "threads": {"ours": 1, "pcl": 1},
            "ours_knn_s": float(np.median(ts["knn"])),
            "ours_knn_best_s": min(ts["knn"]),
            "ours_integral_s": float(np.median(ts["integral"])),
            "ours_integral_best_s": min(ts["integral"]),
            "ours_knn_cpu_s": float(np.median(cpu["knn"])),
            "ours_integral_cpu_s": float(np.median(cpu["integral"])),
        }
        if exe is not None:
            entry |= {
                "pcl_kdtree_s": float(np.median(pcl_med["knn"])),
                "pcl_kdtree_best_s": min(pcl_best["knn"]),
                "pcl_integral_covariance_s": float(np.median(pcl_med["integral"])),
                "pcl_integral_covariance_best_s": min(pcl_best["integral"]),
                "pcl_kdtree_cpu_s": float(np.median(pcl_cpu["knn"])),
                "pcl_integral_covariance_cpu_s": float(np.median(pcl_cpu["integral"])),
                "knn_vs_pcl_kdtree": _agreement(n_knn, ok_knn, pcl_normals["knn"].astype(float)),
                "integral_vs_pcl_integral_covariance": _agreement(
                    n_ii, ok_ii, pcl_normals["integral"].astype(float)[fin]
                ),
            }
            # PCL's other integral method, for reference (agreement only).
            dump = tmp / f"{name}_gradient.f32"
            subprocess.run(
                [str(exe), str(path), "integral-gradient", "1", str(dump), *peers["integral"][1]],
                capture_output=True,
                text=True,
                check=True,
            )
            grad = np.fromfile(dump, dtype=np.float32).reshape(-1, 4)[:, :3].astype(float)
            entry["integral_vs_pcl_integral_gradient"] = _agreement(n_ii, ok_ii, grad[fin])
            entry["ratios"] = {
                "pcl_kdtree_over_ours_knn": entry["pcl_kdtree_s"] / entry["ours_knn_s"],
                "best_pcl_kdtree_over_ours_knn": entry["pcl_kdtree_best_s"]
                / entry["ours_knn_best_s"],
                "pcl_integral_covariance_over_ours_integral": entry["pcl_integral_covariance_s"]
                / entry["ours_integral_s"],
                "best_pcl_integral_covariance_over_ours_integral": entry[
                    "pcl_integral_covariance_best_s"
                ]
                / entry["ours_integral_best_s"],
                "pcl_kdtree_over_ours_integral": entry["pcl_kdtree_s"] / entry["ours_integral_s"],
                "cpu_pcl_kdtree_over_ours_knn": entry["pcl_kdtree_cpu_s"] / entry["ours_knn_cpu_s"],
                "cpu_pcl_integral_covariance_over_ours_integral": entry[
                    "pcl_integral_covariance_cpu_s"
                ]
                / entry["ours_integral_cpu_s"],
            }
        out[name] = entry
        print(f"  normals {name}: {json.dumps(entry)}", flush=True)
    return out


def _ours_tutorial(cf: Any, method: str, seed: int) -> dict[str, Any]:
    """PCL's cylinder tutorial with our fits; each stage timed (file reading excluded)."""
    from teletwin.perception.fit import fit_cylinder, fit_plane
    from teletwin.perception.integral_normals import integral_image_normals
    from teletwin.perception.normals import estimate_normals

    rng = np.random.default_rng(seed)
    c0 = time.process_time()
    t0 = time.perf_counter()
    if method == "knn":
        keep = _pass_z(cf.points)
        cloud = _cloud(np.compress(keep, cf.points, axis=0))  # 4.5× faster than [keep]
        t1 = time.perf_counter()
        nrm, ok = estimate_normals(cloud, k=NORMALS_K)
    else:
        org = _organised(cf)
        z = org.points[:, 2]  # finite: _organised kept only finite points
        keep = (z >= PASS_Z_M[0]) & (z <= PASS_Z_M[1])
        t1 = time.perf_counter()
        nrm, ok = integral_image_normals(
            org, smoothing_px=SMOOTHING_PX, max_depth_change_factor=DEPTH_CHANGE, which=keep
        )
        use = np.flatnonzero(keep & ok)
        cloud = _cloud(np.take(org.points, use, axis=0))
        nrm = np.take(nrm, use, axis=0)
    t2 = time.perf_counter()
    plane = fit_plane(
        cloud,
        threshold_m=PLANE["threshold_m"],
        rng=rng,
        normals=nrm,
        normal_distance_weight=PLANE["weight"],
    )
    t3 = time.perf_counter()
    rest = ~plane.inliers
    rest_cloud = cloud.select(rest)
    t4 = time.perf_counter()
    cyl = fit_cylinder(
        rest_cloud,
        threshold_m=CYLINDER["threshold_m"],
        rng=rng,
        radius_min_m=CYLINDER["radius_m"][0],
        radius_max_m=CYLINDER["radius_m"][1],
        normals=nrm[rest],
        normal_distance_weight=CYLINDER["weight"],
    )
    t5 = time.perf_counter()
    c5 = time.process_time()
    return {
        "_rest": (rest_cloud.points, nrm[rest]),  # for the cylinder check; not written out
        "pass_points": len(cloud),
        "rest_points": len(rest_cloud),
        "plane": [*plane.normal.tolist(), plane.d_m],
        "plane_inliers": int(plane.inliers.sum()),
        "cylinder": [*cyl.axis_point_m.tolist(), *cyl.axis_direction.tolist(), cyl.radius_m],
        "cylinder_inliers": int(cyl.inliers.sum()),
        "pass_s": t1 - t0,
        "normals_s": t2 - t1,
        "plane_s": t3 - t2,
        "extract_s": t4 - t3,
        "cylinder_s": t5 - t4,
        "total_s": t5 - t0,
        "total_cpu_s": c5 - c0,
    }


def _surface_counts(pts: npt.NDArray, m: list) -> dict[str, Any]:
    """Points within 2 and 5 mm of the cylinder m's surface, and their rms within 5 mm."""
    from teletwin.perception.cylinder import _distances

    c = np.array(m, dtype=np.float64)
    c[3:6] /= np.linalg.norm(c[3:6])
    d = _distances(c[None], pts)[0]
    return {f"within_{t}mm": int(np.count_nonzero(np.abs(d) < t * 1e-3)) for t in (2, 5)} | {
        "rms_within_5mm_mm": float(np.sqrt(np.mean(d[np.abs(d) < 5e-3] ** 2)) * 1e3)
    }


def _geometric_lsq(pts: npt.NDArray, start: npt.NDArray) -> npt.NDArray:
    """Plain least squares of the surface distance d − r (no weights), from start."""
    from scipy.optimize import least_squares

    def res(x: npt.NDArray) -> npt.NDArray:
        u = x[3:6] / np.linalg.norm(x[3:6])
        v = pts - x[:3]
        return np.linalg.norm(v - np.outer(v @ u, u), axis=1) - x[6]

    x = least_squares(res, start, method="lm").x
    x[3:6] /= np.linalg.norm(x[3:6])
    return x


def _costs(pts: npt.NDArray, nrm: npt.NDArray, pcl_inl: npt.NDArray, cyls: dict) -> dict:
    """Each cylinder under each side's objective: PCL's Σ (d² − r²)² and plain Σ (d − r)² on
    PCL's inliers, and ours — Tukey's biweight ρ at 4.685 σ (σ = 1.4826·MAD of our cylinder's
    distances) summed over our inliers (our weighted score under 5 cm on PCL's cloud)."""
    from teletwin.perception.cylinder import CylinderModel

    def dist(m: npt.NDArray, q: npt.NDArray) -> npt.NDArray:
        u = m[3:6] / np.linalg.norm(m[3:6])
        v = q - m[:3]
        return np.linalg.norm(v - np.outer(v @ u, u), axis=1)

    ours = np.asarray(cyls["ours"], dtype=np.float64)
    score = CylinderModel(pts, nrm, normal_weight=CYLINDER["weight"]).residuals(ours[None], None)
    our_inl = pts[score[0] < CYLINDER["threshold_m"]]
    c = _TUKEY_C * 1.4826 * float(np.median(np.abs(dist(ours, our_inl) - ours[6])))
    out: dict[str, Any] = {"our_inliers": len(our_inl), "tukey_c_mm": c * 1e3}
    for name, m in cyls.items():
        m = np.asarray(m, dtype=np.float64)
        d_pcl, d_ours = dist(m, pts[pcl_inl]), dist(m, our_inl)
        q = np.minimum(np.abs(d_ours - m[6]) / c, 1.0)
        out[name] = {
            "pcl_objective_on_pcl_inliers": float(np.sum((d_pcl**2 - m[6] ** 2) ** 2)),
            "sum_squared_distance_on_pcl_inliers": float(np.sum((d_pcl - m[6]) ** 2)),
            "our_tukey_cost_on_our_inliers": float(np.sum(c * c / 6 * (1 - (1 - q * q) ** 3))),
        }
    return out


def _pcl_stage(exe: Path, *args: str) -> dict[str, Any]:
    r = subprocess.run([str(exe), *args], capture_output=True, text=True, check=True, timeout=600)
    return json.loads(r.stdout)


def _load_stage(prefix: Path) -> tuple[npt.NDArray, npt.NDArray, npt.NDArray]:
    """PCL's cloud after the plane (points, normals) and its RANSAC inliers, as written."""
    rest = np.fromfile(f"{prefix}.rest", np.float32).reshape(-1, 6).astype(np.float64)
    return rest[:, :3], rest[:, 3:], np.fromfile(f"{prefix}.inliers", np.int32)


def _self_agreement(pcl_mm: list[float], ours_mm: list[float]) -> dict[str, Any]:
    """How often each side agrees with itself within the issue's radius tolerance.

    PCL's first draw is the tutorial's own order (the number the goal compares with); the
    others are the same cloud shuffled. Ours are seeds on the same cloud, compared with seed 0
    (as PCL's with its own order) and with their median. Draws more than 5 mm from their
    side's median are counted apart (10× the tolerance).
    """
    p, o = np.asarray(pcl_mm), np.asarray(ours_mm)
    tol = RADIUS_AGREEMENT_MM
    p_med, o_med = float(np.median(p)), float(np.median(o))
    return {
        "tolerance_mm": tol,
        "pcl_draws": len(p),
        "pcl_own_order_mm": float(p[0]),
        "pcl_median_mm": p_med,
        "pcl_range_mm": [float(p.min()), float(p.max())],
        "pcl_shuffles_within_tol_of_own_order": int(np.sum(np.abs(p[1:] - p[0]) <= tol)),
        "pcl_draws_within_tol_of_median": int(np.sum(np.abs(p - p_med) <= tol)),
        "ours_seeds": len(o),
        "ours_median_mm": o_med,
        "ours_range_mm": [float(o.min()), float(o.max())],
        "ours_seeds_within_tol_of_median": int(np.sum(np.abs(o - o_med) <= tol)),
        "ours_seeds_within_tol_of_seed_0": int(np.sum(np.abs(o[1:] - o[0]) <= tol)),
        "ours_seeds_over_5mm_from_median": int(np.sum(np.abs(o - o_med) > 5.0)),
        "pcl_draws_over_5mm_from_median": int(np.sum(np.abs(p - p_med) > 5.0)),
    }


def _cylinder_check(
    stages: Path, path: Path, pcl_m: str, rest: tuple[npt.NDArray, npt.NDArray], ours: list
) -> dict[str, Any]:
    """PCL's cylinder stage taken apart (``pcl_cylinder_stages``), beside ours on its input.

    PCL 1.13 keeps the RANSAC hypothesis with the most points whose ``0.1·θ + 0.9·|d|`` is
    under 5 cm and refines it (``optimizeModelCoefficients``) by float Levenberg–Marquardt on
    the algebraic residual d² − r² over exactly that hypothesis's inliers. Measured here:
    its radius over draws (the cloud after its plane shuffled: its generator is seeded 12345
    and cannot be reseeded), ours on the same cloud over our seeds; on PCL's own inliers and
    start, its float refinement against the same objective converged in double, plain least
    squares of d − r, and our refinement; and a cylinder of known radius (the geometric fit's)
    sampled where PCL's inliers are, with their noise σ (1.4826·MAD), and again with their
    points beyond 3σ left as far off as they were, refined by PCL's code and by ours; and
    each cylinder's cost under each side's objective (:func:`_costs`).
    """
    from teletwin.perception.cylinder import refine_cylinder
    from teletwin.perception.fit import fit_cylinder

    tmp = path.parent
    out: dict[str, Any] = {
        "ours_on_ours": _surface_counts(rest[0], ours),
    }
    draws: list[dict[str, Any]] = []
    for seed in (-1, *range(PCL_DRAWS)):  # -1: the tutorial's own order
        draws.append(
            _pcl_stage(stages, "split", str(path), pcl_m, str(tmp / f"st{seed}"), str(seed))
        )
    pts, nrm, inl = _load_stage(tmp / "st-1")
    pcl = draws[0]["refined"]
    out["pcl_on_ours"] = _surface_counts(rest[0], pcl)
    out["pcl_radius_mm_over_draws"] = [d["refined"][6] * 1e3 for d in draws]
    out["pcl_ransac_radius_mm_over_draws"] = [d["ransac"][6] * 1e3 for d in draws]
    out["ours_radius_mm_on_pcl_rest_over_seeds"] = [
        fit_cylinder(
            pts,
            threshold_m=CYLINDER["threshold_m"],
            rng=np.random.default_rng(seed),
            radius_min_m=CYLINDER["radius_m"][0],
            radius_max_m=CYLINDER["radius_m"][1],
            normals=nrm,
            normal_distance_weight=CYLINDER["weight"],
        ).radius_m
        * 1e3
        for seed in range(PCL_DRAWS + 1)
    ]
    out["self_agreement"] = _self_agreement(
        out["pcl_radius_mm_over_draws"], out["ours_radius_mm_on_pcl_rest_over_seeds"]
    )
    start = np.array(draws[0]["ransac"], dtype=np.float64)
    ref = _pcl_stage(
        stages,
        "refine",
        str(tmp / "st-1.rest"),
        str(tmp / "st-1.inliers"),
        *map(repr, start.tolist()),
    )
    geo = _geometric_lsq(pts[inl], start)
    out["on_pcl_inliers"] = {
        "points": len(inl),
        "pcl_ransac_radius_mm": float(start[6] * 1e3),
        "pcl_refined_radius_mm": ref["pcl_refined"][6] * 1e3,
        "pcl_objective_converged_in_double_radius_mm": ref["double_lm_radius"] * 1e3,
        "geometric_least_squares_radius_mm": float(geo[6] * 1e3),
        "our_refinement_radius_mm": float(refine_cylinder(pts[inl], start).params[6] * 1e3),
    }
    out["costs"] = _costs(
        pts, nrm, inl, {"pcl": pcl, "ours": ours, "geometric_least_squares": geo.tolist()}
    )
    # A cylinder of known radius seen where PCL's inliers are: axial and angular positions
    # kept, the radial distance replaced by truth + noise (and the far points kept as they are).
    u = geo[3:6]
    v = pts[inl] - geo[:3]
    t = v @ u
    w = v - np.outer(t, u)
    dist = np.linalg.norm(w, axis=1)
    e = dist - geo[6]
    sigma = 1.4826 * float(np.median(np.abs(e)))
    far = np.abs(e) > 3 * sigma
    rng = np.random.default_rng(0)
    known: dict[str, Any] = {
        "truth_mm": float(geo[6] * 1e3),
        "noise_sigma_mm": sigma * 1e3,
        "far_points": int(far.sum()),
    }
    for case, keep_far in (("noise_only", False), ("noise_and_far_points", True)):
        radial = geo[6] + sigma * rng.standard_normal(len(inl))
        if keep_far:
            radial = np.where(far, dist, radial)
        syn = (geo[:3] + np.outer(t, u) + w / dist[:, None] * radial[:, None]).astype(np.float32)
        np.hstack([syn, nrm[inl].astype(np.float32)]).tofile(tmp / "known.rest")
        np.arange(len(syn), dtype=np.int32).tofile(tmp / "known.inliers")
        r = _pcl_stage(
            stages,
            "refine",
            str(tmp / "known.rest"),
            str(tmp / "known.inliers"),
            *map(repr, start.tolist()),
        )
        known[case] = {
            "pcl_radius_mm": r["pcl_refined"][6] * 1e3,
            "pcl_objective_converged_in_double_radius_mm": r["double_lm_radius"] * 1e3,
            "ours_radius_mm": float(refine_cylinder(syn.astype(np.float64), start).params[6] * 1e3),
        }
    out["known_radius_at_pcl_inliers"] = known
    return out


def _plane_diff(a: list[float], b: list[float]) -> tuple[float, float]:
    na, nb = np.array(a[:3]), np.array(b[:3])
    sign = 1.0 if na @ nb >= 0 else -1.0
    ang = float(
        np.degrees(np.arccos(np.clip(abs(na @ nb) / np.linalg.norm(na) / np.linalg.norm(nb), 0, 1)))
    )
    return ang, abs(a[3] - sign * b[3]) * 1e3


def _axis_diff(a: list[float], b: list[float]) -> tuple[float, float]:
    """Angle between the axes (deg) and distance of b's axis point from a's axis (mm)."""
    ua, ub = np.array(a[3:6]), np.array(b[3:6])
    ua, ub = ua / np.linalg.norm(ua), ub / np.linalg.norm(ub)
    ang = float(np.degrees(np.arccos(np.clip(abs(ua @ ub), 0, 1))))
    v = np.array(b[:3]) - np.array(a[:3])
    return ang, float(np.linalg.norm(v - (v @ ua) * ua)) * 1e3


def tutorial_on_captures(files: dict[str, Path], pcl_sphere: Path | None) -> dict[str, Any]:
    """The cylinder-segmentation tutorial, ours and PCL's, on each capture and normal method."""
    exe = _pcl_exe(pcl_sphere, "pcl_cylinder")
    stages = _pcl_exe(pcl_sphere, "pcl_cylinder_stages")
    out: dict[str, Any] = {}
    for name, path in files.items():
        cf = read_cloud(path)
        for ours_m, pcl_m in (("knn", "kdtree"), ("integral", "integral")):
            runs, pcl_runs = [], []
            for seed in PIPELINE_SEEDS:  # ours and PCL's in turn, so both see the same load
                if exe is not None:
                    r = subprocess.run(
                        [str(exe), str(path), pcl_m, "3", str(seed)],
                        capture_output=True,
                        text=True,
                        check=True,
                    )
                    pcl_runs.append(json.loads(r.stdout))
                try:
                    best = min(
                        (_ours_tutorial(cf, ours_m, seed) for _ in range(3)),
                        key=lambda r: r["total_s"],
                    )
                except FitError as exc:
                    best = {"error": str(exc)}
                runs.append(best)
            ok_runs = [r for r in runs if "error" not in r]
            rest = ok_runs[0]["_rest"] if ok_runs else None
            for r in ok_runs:
                r.pop("_rest")
            entry: dict[str, Any] = {
                "ours": ok_runs[0] if ok_runs else runs[0],
                "ours_failures": len(runs) - len(ok_runs),
            }
            if ok_runs:
                entry["ours_total_s_median"] = float(np.median([r["total_s"] for r in ok_runs]))
                entry["ours_total_cpu_s_median"] = float(
                    np.median([r["total_cpu_s"] for r in ok_runs])
                )
                entry["ours_radius_mm_over_seeds"] = [r["cylinder"][6] * 1e3 for r in ok_runs]
            if pcl_runs:
                entry["pcl"] = pcl_runs[0]
                entry["pcl_total_s_median"] = float(np.median([r["total_s"] for r in pcl_runs]))
                entry["pcl_total_best_s_median"] = float(
                    np.median([r["total_best_s"] for r in pcl_runs])
                )
                entry["pcl_total_cpu_s_median"] = float(
                    np.median([r["total_cpu_s"] for r in pcl_runs])
                )
                entry["pcl_radius_mm_over_seeds"] = [
                    r["cylinder"][6] * 1e3 for r in pcl_runs if "cylinder" in r
                ]
                if ok_runs and "plane" in pcl_runs[0] and "cylinder" in pcl_runs[0]:
                    o, p = entry["ours"], pcl_runs[0]
                    pa, pd = _plane_diff(o["plane"], p["plane"])
                    aa, ad = _axis_diff(p["cylinder"], o["cylinder"])
                    med_o = float(np.median(entry["ours_radius_mm_over_seeds"]))
                    med_p = float(np.median(entry["pcl_radius_mm_over_seeds"]))
                    entry["vs_pcl"] = {
                        "plane_angle_deg": pa,
                        "plane_offset_mm": pd,
                        "cylinder_radius_mm_diff": abs(o["cylinder"][6] - p["cylinder"][6]) * 1e3,
                        "cylinder_radius_mm_diff_of_seed_medians": abs(med_o - med_p),
                        "cylinder_axis_angle_deg": aa,
                        "cylinder_axis_offset_mm": ad,
                        "time_pcl_over_ours": entry["pcl_total_s_median"]
                        / entry["ours_total_s_median"],
                        "time_pcl_best_over_ours_best": entry["pcl_total_best_s_median"]
                        / entry["ours_total_s_median"],
                        "cpu_pcl_over_ours": entry["pcl_total_cpu_s_median"]
                        / entry["ours_total_cpu_s_median"],
                    }
                    if rest is not None and stages is not None:
                        entry["cylinder_check"] = _cylinder_check(
                            stages, path, pcl_m, rest, o["cylinder"]
                        )
            out[f"{name}/{ours_m}"] = entry
            print(
                f"  tutorial {name}/{ours_m}: {json.dumps(entry.get('vs_pcl'))} "
                f"ours {entry.get('ours_total_s_median')} pcl {entry.get('pcl_total_s_median')}",
                flush=True,
            )
    return out


_LARGE_SCRIPT = """
import json, sys, time
import numpy as np
from teletwin.perception.cloud_io import read_cloud
from teletwin.perception import fit_sphere, fit_plane, fit_cylinder
shape, path = sys.argv[1], sys.argv[2]
t0 = time.perf_counter(); pts = read_cloud(path).points; t1 = time.perf_counter()
rng = np.random.default_rng(0)
if shape == "sphere":
    r = fit_sphere(pts, threshold_m=0.005, rng=rng, radius_max_m=1.0)
    got = r.radius_m
elif shape == "plane":
    r = fit_plane(pts, threshold_m=0.005, rng=rng)
    got = r.d_m
else:
    r = fit_cylinder(pts, threshold_m=0.005, rng=rng, radius_max_m=1.0)
    got = r.radius_m
t2 = time.perf_counter()
# VmHWM, not ru_maxrss: Linux carries ru_maxrss over exec from the forking (bench) process.
hwm = [ln for ln in open("/proc/self/status") if ln.startswith("VmHWM")][0].split()[1]
print(json.dumps({"read_s": t1 - t0, "fit_s": t2 - t1, "n_fitted": r.n_fitted,
                  "inliers": int(r.inliers.sum()), "value": got, "max_rss_mb": int(hwm) / 1024}))
"""


def _large_cloud(shape: str, rng: np.random.Generator) -> tuple[npt.NDArray, float]:
    """5 M points: 80 % on the shape (1 mm noise), 20 % uniform in its box; its true value."""
    n_on = int(LARGE_N * 0.8)
    if shape == "sphere":
        v = rng.standard_normal((n_on, 3))
        v[:, 2] = -np.abs(v[:, 2])  # the half facing the sensor
        on = np.array([0.0, 0.0, 2.0]) + 0.3 * v / np.linalg.norm(v, axis=1, keepdims=True)
        truth = 0.3
    elif shape == "plane":
        xy = rng.uniform(-1.0, 1.0, (n_on, 2))
        on = np.column_stack([xy, np.full(n_on, 2.0)])
        truth = -2.0
    else:
        a = rng.uniform(-np.pi, 0.0, n_on)
        on = np.column_stack([0.2 * np.cos(a), rng.uniform(-0.5, 0.5, n_on), 2.0 + 0.2 * np.sin(a)])
        truth = 0.2
    on = on + 0.001 * rng.standard_normal(on.shape)
    lo, hi = on.min(axis=0), on.max(axis=0)
    off = rng.uniform(lo, hi, (LARGE_N - n_on, 3))
    return np.vstack([on, off]), truth


def large_clouds(tmp: Path) -> dict[str, Any]:
    """5 M-point sphere / plane / cylinder: the fit in its own process (time, peak RSS), and
    the whole ``teletwin fit`` command (start-up, reading, fit, output) apart."""
    out: dict[str, Any] = {}
    rng = np.random.default_rng(5)
    exe = shutil.which("teletwin") or str(Path(sys.executable).parent / "teletwin")
    for shape in ("sphere", "plane", "cylinder"):
        pts, truth = _large_cloud(shape, rng)
        path = write_cloud(tmp / f"large_{shape}.pcd", pts)
        del pts
        r = subprocess.run(
            [sys.executable, "-c", _LARGE_SCRIPT, shape, str(path)],
            capture_output=True,
            text=True,
            check=True,
            timeout=600,
        )
        entry = json.loads(r.stdout.strip().splitlines()[-1]) | {"truth": truth}
        cmd = [
            "/usr/bin/time",
            "-f",
            "%e %M",
            exe,
            "fit",
            shape,
            str(path),
            "--threshold",
            "0.005",
            "--radius-max",
            "1.0",
        ]
        if shape == "plane":
            cmd = cmd[:-2]
        r = subprocess.run(cmd, capture_output=True, text=True, check=False, timeout=600)
        wall, rss_kb = r.stderr.strip().splitlines()[-1].split()
        entry |= {
            "command_s": float(wall),
            "command_max_rss_mb": int(rss_kb) / 1024,
            "command_exit": r.returncode,
            "command_stdout": r.stdout.strip().splitlines()[:4],
        }
        out[shape] = entry
        path.unlink()
        print(f"  large {shape}: {json.dumps(entry)}", flush=True)
    return out


def main_captures(parts: tuple[str, ...] = ("normals", "tutorial", "large")) -> dict[str, Any]:
    """Run the issue-15 measurements alone and update their keys in the results file."""
    result = json.loads(RESULT.read_text()) if RESULT.exists() else {}
    tmp = Path(tempfile.mkdtemp(prefix="teletwin_bench_captures_"))
    try:
        exe, note = _build_pcl()
        files, origin = _extract_captures(tmp)
        print(f"  PCL: {note}; captures: {origin}", flush=True)
        result.setdefault("inputs", {})["captures"] = {
            "origin": origin,
            "files": {k: CAPTURES[k] for k in files},
            "pass_through_z_m": list(PASS_Z_M),
            "normals_k": NORMALS_K,
            "integral": {
                "method": "COVARIANCE_MATRIX",
                "smoothing_px": SMOOTHING_PX,
                "max_depth_change_factor": DEPTH_CHANGE,
            },
            "plane": PLANE,
            "cylinder": {**CYLINDER, "radius_m": list(CYLINDER["radius_m"])},
            "seeds": [PIPELINE_SEEDS.start, PIPELINE_SEEDS.stop - 1],
            "pcl_cylinder_draws": PCL_DRAWS + 1,
            "large_points": LARGE_N,
            "load_average_at_start": list(os.getloadavg()),
        }
        if "normals" in parts and files:
            result["normals"] = normals_on_captures(tmp, files, exe)
        if "tutorial" in parts and files:
            result["cylinder_tutorial"] = tutorial_on_captures(files, exe)
        if "large" in parts:
            result["large_clouds"] = large_clouds(tmp)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    RESULT.parent.mkdir(parents=True, exist_ok=True)
    RESULT.write_text(json.dumps(result, indent=2) + "\n")
    return result


def _ours_on_points(pts: npt.NDArray[np.float64], seed: int):
    """(fit, ROR seconds, fit seconds), each the median of 3 runs."""

    def ror():
        cloud = Cloud.from_points(pts)
        return cloud.select(radius_outlier_mask(cloud, radius_m=ROR[0], min_neighbours=ROR[1]))

    t_ror, kept = _median_time(ror, 3)

    def fit():
        return fit_sphere(
            kept,
            threshold_m=THRESHOLD_M,
            rng=np.random.default_rng(seed),
            radius_min_m=RADIUS_LIMITS_M[0],
            radius_max_m=RADIUS_LIMITS_M[1],
        )

    t_fit, result = _median_time(fit, 3)
    return result, t_ror, t_fit


def _pyransac3d(pts: npt.NDArray[np.float64], on_ball: npt.NDArray[np.bool_], seed: int):
    import pyransac3d  # pyright: ignore[reportMissingImports]

    cloud = Cloud.from_points(pts)
    keep = radius_outlier_mask(cloud, radius_m=ROR[0], min_neighbours=ROR[1])
    p = pts[keep]
    iters = min(required_iterations(float(np.mean(on_ball[keep])), 4, 0.99), 100_000)
    random.seed(seed)  # pyransac3d samples with the random module
    t0 = time.perf_counter()
    res = pyransac3d.Sphere().fit(p, thresh=THRESHOLD_M, maxIteration=iters)
    dt = time.perf_counter() - t0
    center, radius = (res.center, res.radius) if hasattr(res, "center") else (res[0], res[1])
    return np.asarray(center, dtype=np.float64), float(radius), dt, iters


def _build_pcl() -> tuple[Path | None, str]:
    if shutil.which("cmake") is None or not Path("/usr/include/pcl-1.13").exists():
        return None, "skipped: PCL 1.13 (Debian libpcl-dev) or cmake is not installed"
    build = HERE / "pcl" / "build"
    build.mkdir(parents=True, exist_ok=True)
    for cmd in (["cmake", "-S", str(HERE / "pcl"), "-B", str(build)], ["make", "-C", str(build)]):
        r = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if r.returncode != 0:
            return None, f"skipped: {' '.join(cmd[:2])} failed: {r.stderr.strip()[-300:]}"
    return build / "pcl_sphere", "PCL " + _pcl_version()


def _pcl_version() -> str:
    r = subprocess.run(
        ["dpkg-query", "-W", "-f=${Version}", "libpcl-dev"], capture_output=True, text=True
    )
    return r.stdout.strip() or "1.13"


def _run_pcl(exe: Path, files: list[Path], repeats: int, tmp: Path) -> dict[str, dict]:
    lst = tmp / f"list_{len(files)}_{files[0].stem}.txt"
    lst.write_text("\n".join(str(f) for f in files) + "\n")
    args = [
        str(exe),
        str(lst),
        str(THRESHOLD_M),
        *map(str, RADIUS_LIMITS_M),
        str(ROR[0]),
        str(ROR[1]),
        str(repeats),
        "1",
    ]
    r = subprocess.run(args, capture_output=True, text=True, check=True)
    out = {}
    for line in r.stdout.splitlines():
        d = json.loads(line)
        out[d["file"]] = d
    return out


def main() -> dict[str, Any]:
    cv2.setNumThreads(1)
    tmp = Path(tempfile.mkdtemp(prefix="teletwin_bench_perception_"))
    exe, pcl_note = _build_pcl()
    print(f"  PCL: {pcl_note}", flush=True)
    acc: dict[str, list] = {k: [] for k in ("pipeline", "pipeline_outliers")}
    t_frame: list[float] = []
    t_frame_out: list[float] = []
    files: dict[str, list[Path]] = {"clean": [], "outliers": []}
    truth: dict[str, tuple[SyntheticFrame, npt.NDArray[np.bool_]]] = {}
    distances = []
    for seed in SEEDS:
        rng = np.random.default_rng(seed)
        dist = float(rng.uniform(0.6, 1.0))
        distances.append(dist)
        f = render_ball_scene(rng, distance_m=dist)

        def run(f=f, seed=seed):
            return perceive_ball(f.rgb, f.depth_m, f.intrinsics, rng=np.random.default_rng(seed))

        dt, res = _median_time(run, 5)
        t_frame.append(dt)
        acc["pipeline"].append(
            None if res.fit is None else _errors(res.fit.center_m, res.fit.radius_m, f)
        )
        sel = hue_mask(
            f.rgb,
            hue_deg=OPTS.hue_deg,
            min_saturation=OPTS.min_saturation,
            lightness=OPTS.lightness,
        )
        noisy = _outlier_mask(f, sel, np.random.default_rng(10_000 + seed))

        def run_out(f=f, seed=seed, noisy=noisy):
            return ball_from_mask(f.depth_m, f.intrinsics, noisy, rng=np.random.default_rng(seed))

        dt, res = _median_time(run_out, 3)
        t_frame_out.append(dt)
        acc["pipeline_outliers"].append(
            None if res.fit is None else _errors(res.fit.center_m, res.fit.radius_m, f)
        )
        for kind, m in (("clean", sel), ("outliers", noisy)):
            pts, on_ball = _raw_points(f, m)
            path = write_cloud(tmp / f"{kind}_{seed:03d}.pcd", pts)
            files[kind].append(path)
            truth[str(path)] = (f, on_ball)
    print("  frames done", flush=True)

    peers: dict[str, Any] = {}
    for kind in ("clean", "outliers"):
        ours_err, ours_t, ours_fit_t, py_err, py_t, py_iters = [], [], [], [], [], []
        for path in files[kind]:
            f, on_ball = truth[str(path)]
            pts = read_cloud(path).points
            seed = int(path.stem.split("_")[1])
            try:
                found, t_ror, t_fit = _ours_on_points(pts, seed)
                ours_err.append(_errors(found.center_m, found.radius_m, f))
                ours_t.append(t_ror + t_fit)
                ours_fit_t.append(t_fit)
            except FitError:  # a failure counts as such
                ours_err.append(None)
            c, r, dt, iters = _pyransac3d(pts, on_ball, seed)
            py_err.append(_errors(c, r, f))
            py_t.append(dt)
            py_iters.append(iters)
        entry: dict[str, Any] = {
            "ours": _stats(ours_err)
            | {
                "time_ms_median": float(np.median(ours_t)) * 1e3,
                "fit_ms_median": float(np.median(ours_fit_t)) * 1e3,
            },
            "pyransac3d": _stats(py_err)
            | {
                "time_ms_median": float(np.median(py_t)) * 1e3,
                "max_iterations_median": float(np.median(py_iters)),
            },
        }
        if exe is not None:
            pcl = _run_pcl(exe, files[kind], 5 if kind == "clean" else 3, tmp)
            pe, pt, ps = [], [], []
            for path in files[kind]:
                d = pcl.get(str(path), {})
                if "radius" in d:
                    pe.append(_errors(np.array(d["center"]), d["radius"], truth[str(path)][0]))
                    pt.append(d["total_s"])
                    ps.append(d["sac_s"])
                else:
                    pe.append(None)
            entry["pcl"] = _stats(pe) | {
                "time_ms_median": float(np.median(pt)) * 1e3 if pt else None,
                "sac_ms_median": float(np.median(ps)) * 1e3 if ps else None,
            }
        o = entry["ours"]
        entry["ratios"] = {
            "pyransac3d_fit_time_over_ours_fit": entry["pyransac3d"]["time_ms_median"]
            / o["fit_ms_median"],
            "pyransac3d_fit_time_over_ours_total": entry["pyransac3d"]["time_ms_median"]
            / o["time_ms_median"],
            "ours_radius_err_over_pyransac3d": o["radius_err_mm_median"]
            / entry["pyransac3d"]["radius_err_mm_median"],
        }
        if "pcl" in entry and entry["pcl"].get("time_ms_median"):
            entry["ratios"] |= {
                "pcl_time_over_ours": entry["pcl"]["time_ms_median"] / o["time_ms_median"],
                "pcl_sac_time_over_ours_fit": entry["pcl"]["sac_ms_median"] / o["fit_ms_median"],
                "ours_radius_err_over_pcl": o["radius_err_mm_median"]
                / entry["pcl"]["radius_err_mm_median"],
            }
        peers[kind] = entry
        print(f"  peers {kind} done", flush=True)

    speed: dict[str, Any] = {}
    sets: dict[str, list[tuple[Path, SyntheticFrame]]] = {"3000_clean": [], "3000_outliers": []}
    for seed in SPEED_SEEDS:
        rng = np.random.default_rng(seed)
        f = render_ball_scene(rng, distance_m=0.65)
        sel = hue_mask(
            f.rgb,
            hue_deg=OPTS.hue_deg,
            min_saturation=OPTS.min_saturation,
            lightness=OPTS.lightness,
        )
        ball_pts, _ = _raw_points(f, sel & f.ball_mask)
        other, _ = _raw_points(f, _outlier_mask(f, sel, rng) & ~f.ball_mask)
        clean = ball_pts[rng.choice(len(ball_pts), 3000, replace=len(ball_pts) < 3000)]
        mixed = np.vstack(
            [
                ball_pts[rng.choice(len(ball_pts), 900, replace=False)],
                other[rng.choice(len(other), 2100, replace=len(other) < 2100)],
            ]
        )
        for kind, pts in (("3000_clean", clean), ("3000_outliers", mixed)):
            sets[kind].append((write_cloud(tmp / f"{kind}_{seed}.pcd", pts), f))
    for kind, items in sets.items():
        ts, errs = [], []
        for path, f in items:
            pts = read_cloud(path).points
            cloud = Cloud.from_points(pts)

            seed = len(ts)

            def fit(cloud=cloud, seed=seed):
                return fit_sphere(
                    cloud,
                    threshold_m=THRESHOLD_M,
                    rng=np.random.default_rng(seed),
                    radius_min_m=RADIUS_LIMITS_M[0],
                    radius_max_m=RADIUS_LIMITS_M[1],
                )

            dt, res = _median_time(fit, 7)
            ts.append(dt)
            errs.append(_errors(res.center_m, res.radius_m, f))
        entry = {"ours_ransac_refine_ms_median": float(np.median(ts)) * 1e3} | {
            f"ours_{k}": v for k, v in _stats(errs).items()
        }
        if exe is not None:
            pcl = _run_pcl(exe, [p for p, _ in items], 5, tmp)
            sac = [pcl[str(p)]["sac_s"] for p, _ in items if "sac_s" in pcl.get(str(p), {})]
            entry["pcl_sac_ms_median"] = float(np.median(sac)) * 1e3 if sac else None
        speed[kind] = entry
    shutil.rmtree(tmp, ignore_errors=True)

    result = {
        "issue": 4,
        "machine": {
            "python": platform.python_version(),
            "numpy": np.__version__,
            "opencv": cv2.__version__,
            "cpu_count": os.cpu_count(),
            "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS"),
        },
        "inputs": {
            "seeds": [SEEDS.start, SEEDS.stop - 1],
            "distances_m": {"min": min(distances), "max": max(distances), "draw": "U(0.6, 1.0)"},
            "ball_radius_m": 0.035,
            "sensor": "640x480, f=580 px, Kinect v1 sigma_z + 1/8 px disparity quantisation",
            "outlier_fraction": OUTLIER_FRACTION,
            "threshold_m": THRESHOLD_M,
            "radius_limits_m": list(RADIUS_LIMITS_M),
            "radius_outlier_removal": {"radius_m": ROR[0], "min_neighbours": ROR[1]},
            "success": {"radius_err_m_max": SUCCESS[0], "center_err_m_max": SUCCESS[1]},
            "speed_seeds": [SPEED_SEEDS.start, SPEED_SEEDS.stop - 1],
            "pcl": pcl_note,
        },
        "pipeline": {
            "clean": _stats(acc["pipeline"]) | {"frame_ms_median": float(np.median(t_frame)) * 1e3},
            "outliers_70pct": _stats(acc["pipeline_outliers"])
            | {"after_hue_ms_median": float(np.median(t_frame_out)) * 1e3},
        },
        "files": peers,
        "speed": speed,
        "goals": {
            "radius_err_mm_median": 0.1,
            "radius_err_mm_p95": 0.3,
            "center_err_mm_p95": 1.0,
            "success_rate_70pct_outliers": 0.99,
            "frame_ms_median": 10.0,
            "ransac_refine_3000_ms": 2.0,
            "pcl": "time <= PCL, radius error <= PCL/2",
            "pyransac3d": ">= 20x faster, better accuracy",
        },
    }
    RESULT.parent.mkdir(parents=True, exist_ok=True)
    RESULT.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps({"pipeline": result["pipeline"], "speed": speed}, indent=1))
    main_noise()
    return main_captures()


if __name__ == "__main__":
    import sys

    args = tuple(sys.argv[1:])
    if args == ("noise",):
        main_noise()
    elif args and set(args) <= {"normals", "tutorial", "large"}:
        main_captures(args)
    else:
        main()
