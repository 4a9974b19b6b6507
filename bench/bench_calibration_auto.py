"""Issue 13: calibration without clicks — model edges (and markers) against ViSP's tracker.

Per seed ``s`` (``SEEDS`` of them, ``TELETWIN_BENCH_SEEDS`` to change): the real lever is
smoke-lever's default error (4.5 cm along and 1 cm across the stereo line of sight, 3°)
plus N(0, 5 mm) per axis and N(0, 0.5°) of yaw, so every seed renders its own images of
smoke-lever's default world (the arm at home: it hides much of the lever from the right
camera, and it is not in the model). Each image gets a lighting change between the
model's colours and the image's (gain U(0.75, 0.95), offset U(0, 15) grey levels, drawn
per seed), a slight blur (Gaussian σ = 0.7 px) and sensor noise (σ = 2 grey levels).

* accuracy: the lever's position and yaw from the nominal design data by
  :func:`teletwin.calibrate.calibrate_edges`, stereo and left camera alone; errors along /
  across the line of sight (:mod:`teletwin.missions.pose_error`) and of yaw; reported σ
  against the observed spread and against the RMS error (trusted results only);
* convergence: the same images, the design data wrong by the paper's error in another
  direction (±4.5 cm along, 1 cm across in a uniform direction perpendicular to the line
  of sight, ±3°): converged = trusted and within 5 mm and 1° of the truth;
* time of one stereo calibration (single thread), wall and CPU (``time.process_time``;
  ViSP's the same, ``CLOCK_PROCESS_CPUTIME_ID``): CPU time is what a shared, loaded
  machine distorts least;
* peer: ViSP 3.5's vpMbGenericTracker (EDGE_TRACKER, stereo, the right camera tied to the
  left), given the same model (a .cao written from the scene: the lever's base box and
  handle cylinder), the same intrinsics, the same (grey) images and the same initial pose,
  ``VISP_TRACKS`` track() calls on the still images;
* markers: ``bench/calibration_markers.py``'s ``measure_markers`` when present.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import json
import platform
import shutil
import subprocess
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from teletwin.calibrate import calibrate_edges
from teletwin.clock import SimClock
from teletwin.geometry import SE3
from teletwin.missions.pose_error import LEVER_POSE, line_of_sight, pose_error
from teletwin.render import visible_edge_samples
from teletwin.scene import Scene, World, load_world
from teletwin.sim import SimSite

__all__ = ["cao_model", "main"]

FloatArray = npt.NDArray[np.float64]

HERE = Path(__file__).parent
RESULTS = HERE / "results" / "calibration_auto.json"
WORLD = "smoke-lever"
SEEDS = int(os.environ.get("TELETWIN_BENCH_SEEDS", "100"))
STEREO = ("left", "right")
JITTER_M, JITTER_YAW_RAD = 0.002, np.deg2rad(0.2)
BLUR_SIGMA_PX, NOISE_GREY = 0.7, 2.0
GAIN_RANGE, OFFSET_RANGE = (0.75, 0.95), (0.0, 15.0)
CONVERGED_M, CONVERGED_RAD = 0.005, np.deg2rad(1.0)
VISP_TRACKS = int(os.environ.get("TELETWIN_VISP_TRACKS", "10"))
_PART_TRUTH, _PART_IMAGE, _PART_DESIGN = 1, 2, 3


def degrade(rgb: npt.NDArray[np.uint8], rng: np.random.Generator) -> npt.NDArray[np.uint8]:
    gain, offset = rng.uniform(*GAIN_RANGE), rng.uniform(*OFFSET_RANGE)
    img = cv2.GaussianBlur(rgb.astype(np.float64), (0, 0), BLUR_SIGMA_PX)
    img = gain * img + offset + rng.normal(0.0, NOISE_GREY, img.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def _truth(base: World, seed: int) -> World:
    rng = np.random.default_rng([_PART_TRUTH, seed])
    errors = dict(base.errors)
    for n in LEVER_POSE[:3]:
        errors[n] = errors.get(n, 0.0) + float(rng.normal(0.0, JITTER_M))
    errors["lever.yaw"] = errors.get("lever.yaw", 0.0) + float(rng.normal(0.0, JITTER_YAW_RAD))
    return World(scene=base.scene, errors=errors, source=f"{WORLD}+seed{seed}")


def _images(world: World, seed: int) -> dict[str, npt.NDArray[np.uint8]]:
    clock = SimClock()
    site = SimSite(world, clock=clock, seed=seed)
    try:
        clock.advance(0.5)
        site.step()
        rng = np.random.default_rng([_PART_IMAGE, seed])
        return {c: degrade(site.render(c).rgb, rng) for c in STEREO}
    finally:
        site.close()


def _design(truth: Scene, nominal: Scene, seed: int) -> Scene:
    """Design data wrong by the paper's error in a random direction (see the module text)."""
    rng = np.random.default_rng([_PART_DESIGN, seed])
    los = line_of_sight(nominal, STEREO, truth.T_world_object("lever").translation())
    u = np.cross(los, [0.0, 0.0, 1.0])
    u /= np.linalg.norm(u)
    v = np.cross(los, u)
    a = rng.uniform(0.0, 2 * np.pi)
    d = rng.choice([-1.0, 1.0]) * 0.045 * los + 0.010 * (np.cos(a) * u + np.sin(a) * v)
    dyaw = rng.choice([-1.0, 1.0]) * np.deg2rad(3.0)
    return truth.with_offsets(
        {"lever.position.x": d[0], "lever.position.y": d[1], "lever.position.z": d[2],
         "lever.yaw": dyaw}
    )  # fmt: skip


# --------------------------------------------------------------------------- ours
def _ours(nominal: Scene, truth: Scene, images: dict[str, Any], cams: Sequence[str]) -> dict:
    t_wall, t_cpu = time.perf_counter(), time.process_time()
    res = calibrate_edges(
        nominal, {c: images[c] for c in cams}, LEVER_POSE, sampler=visible_edge_samples
    )
    wall, cpu = time.perf_counter() - t_wall, time.process_time() - t_cpu
    los = line_of_sight(nominal, cams, truth.T_world_object("lever").translation())
    err = pose_error(res.apply(nominal), truth, "lever", los)
    C = np.asarray(res.covariance)
    delta = [res.estimate[n] - truth.value(n) for n in LEVER_POSE]
    return {
        "along_mm": 1e3 * err.along_m,
        "across_mm": 1e3 * err.across_m,
        "yaw_deg": float(np.degrees(abs(err.yaw_rad))),
        "delta": delta,
        "sigma": [res.sigma[n] for n in LEVER_POSE],
        "sigma_along_mm": 1e3 * float(np.sqrt(max(los @ C[:3, :3] @ los, 0.0))),
        "trusted": res.trusted,
        "converged": res.converged,
        "residual_scale": res.residual_scale,
        "wall_s": wall,
        "cpu_s": cpu,
    }


# --------------------------------------------------------------------------- ViSP
def cao_model(scene: Scene, obj: str = "lever") -> str:
    """ViSP .cao text of ``obj``'s boxes and cylinders, in the object's frame (metres).

    Box faces are listed counter-clockwise seen from outside (outward normals).
    """
    T_obj_world = scene.T_world_object(obj).inverse()
    points: list[FloatArray] = []
    faces: list[list[int]] = []
    cylinders: list[tuple[int, int, float]] = []
    for g in scene.expand(obj).geoms:
        T = T_obj_world @ g.T_world_geom
        if g.shape == "box":
            h = 0.5 * np.asarray(g.size)
            base = len(points)
            signs = [(sx, sy, sz) for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]
            points += [T.apply(np.array(s) * h) for s in signs]
            centre = T.apply(np.zeros(3))
            for quad in ((0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4),
                         (1, 5, 7, 3)):  # fmt: skip
                p = [points[base + i] for i in quad]
                n = np.cross(p[1] - p[0], p[2] - p[0])
                idx = [base + i for i in quad]
                faces.append(idx if n @ (p[0] - centre) > 0 else idx[::-1])
        elif g.shape == "cylinder":
            a = T.apply(np.array([0.0, 0.0, -0.5 * g.size[2]]))
            b = T.apply(np.array([0.0, 0.0, 0.5 * g.size[2]]))
            points += [a, b]
            cylinders.append((len(points) - 2, len(points) - 1, g.size[0]))
    lines = ["V1", "# 3D Points", str(len(points))]
    lines += [f"{p[0]:.9f} {p[1]:.9f} {p[2]:.9f}" for p in points]
    lines += ["# 3D Lines", "0", "# Faces from 3D lines", "0", "# Faces from 3D points"]
    lines += [str(len(faces))] + [f"{len(f)} " + " ".join(map(str, f)) for f in faces]
    lines += ["# 3D cylinders", str(len(cylinders))]
    lines += [f"{i} {j} {r:.9f}" for i, j, r in cylinders]
    lines += ["# 3D circles", "0"]
    return "\n".join(lines) + "\n"


def _build_visp() -> tuple[Path | None, str]:
    if shutil.which("cmake") is None or not Path("/usr/lib/x86_64-linux-gnu/cmake/visp").exists():
        return None, "skipped: ViSP (Debian libvisp-dev) or cmake is not installed"
    build = HERE / "visp" / "build"
    build.mkdir(parents=True, exist_ok=True)
    for cmd in (["cmake", "-S", str(HERE / "visp"), "-B", str(build)], ["make", "-C", str(build)]):
        r = subprocess.run(cmd, capture_output=True, text=True, check=False, timeout=900)
        if r.returncode != 0:
            return None, f"skipped: {' '.join(cmd[:2])} failed: {r.stderr.strip()[-300:]}"
    v = subprocess.run(
        ["dpkg-query", "-W", "-f=${Version}", "libvisp-dev"], capture_output=True, text=True
    ).stdout.strip()
    return build / "visp_edges", f"ViSP {v or '3.5'} (Debian libvisp-dev)"


def _rows(T: SE3) -> str:
    M = T.as_matrix() if hasattr(T, "as_matrix") else np.asarray(T)
    return " ".join(f"{v:.12g}" for v in np.asarray(M)[:3, :4].reshape(-1))


def _visp_trials(
    exe: Path, nominal: Scene, trials: list[tuple[Scene, dict[str, Any]]], tmp: Path
) -> list[dict[str, Any]]:
    """Run ViSP on ``trials`` (design data, images); the lever pose each ends at."""
    cao = tmp / "lever.cao"
    cao.write_text(cao_model(nominal))
    cl, cr = nominal.camera("left"), nominal.camera("right")
    intr = cl.intrinsics
    cRcL = cr.T_camera_world @ cl.T_world_camera
    jobs = [f"{cao} {intr.fx} {intr.fy} {intr.cx} {intr.cy} {intr.width} {intr.height} "
            f"{VISP_TRACKS}"]  # fmt: skip
    for k, (design, images) in enumerate(trials):
        paths = []
        for cam in STEREO:
            p = tmp / f"{k}_{cam}.pgm"
            cv2.imwrite(str(p), cv2.cvtColor(images[cam], cv2.COLOR_RGB2GRAY))
            paths.append(str(p))
        cLMo = cl.T_camera_world @ design.T_world_object("lever")
        jobs.append(f"{paths[0]} {paths[1]} {_rows(cLMo)} {_rows(cRcL)}")
    job_file = tmp / "jobs.txt"
    job_file.write_text("\n".join(jobs) + "\n")
    r = subprocess.run([str(exe), str(job_file)], capture_output=True, text=True, timeout=3600)
    if r.returncode != 0:
        raise RuntimeError(f"visp_edges failed: {r.stderr[-500:]}")
    out = []
    for line in r.stdout.splitlines():
        if not line.startswith("{"):  # ViSP's own messages
            continue
        d = json.loads(line)
        M = np.eye(4)
        M[:3, :4] = np.array(d["cMo"]).reshape(3, 4)
        T_world_lever = cl.T_world_camera.as_matrix() @ M
        out.append({"T_world_lever": T_world_lever, "time_s": d["time_s"],
                    "cpu_s": d["cpu_s"], "features": d["features"]})  # fmt: skip
    return out


def _visp_errors(T_world_lever: FloatArray, truth: Scene, nominal: Scene) -> dict[str, float]:
    T_true = truth.T_world_object("lever").as_matrix()
    los = line_of_sight(nominal, STEREO, T_true[:3, 3])
    e = T_world_lever[:3, 3] - T_true[:3, 3]
    along = float(e @ los)
    R = T_true[:3, :3].T @ T_world_lever[:3, :3]
    yaw = float(np.arctan2(R[1, 0], R[0, 0]))
    return {
        "along_mm": 1e3 * abs(along),
        "across_mm": 1e3 * float(np.linalg.norm(e - along * los)),
        "yaw_deg": float(np.degrees(abs(yaw))),
        "rotation_deg": float(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1)))),
    }


# --------------------------------------------------------------------------- solver speed
SPEED_SEEDS, SPEED_N = 60, 12


def solver_speed(seeds: int = SPEED_SEEDS) -> dict[str, Any]:
    """The general solver per start against OpenCV SQPnP + refineLM (issue 13's goal ≤ 5×).

    bench_calibration's PnP peer problem (a box with 3 buttons, 6-DOF pose, first 12
    features, σ 0.5 px): per seed, interleaved, OpenCV's two calls alone, our
    ``calibrate(starts=1)`` (model set-up, one robust LM start, the polish and the
    covariance) and ``starts=8``; CPU time (``time.process_time``, less hurt by a loaded
    machine than wall time) and wall time. Per start = (t₈ − t₁) / 7; error ratio as in
    bench_calibration (median position error, ours over OpenCV).
    """
    from bench.bench_calibration import POSE6, peer_features, peer_scene
    from teletwin.calibrate import calibrate, simulate_clicks
    from teletwin.geometry import SO3

    nominal = peer_scene()
    names = peer_features(nominal)[:SPEED_N]
    sigma = np.array([nominal.parameters[n].sigma for n in POSE6])
    keys = ("cv_cpu", "cv_wall", "o1_cpu", "o1_wall", "o8_cpu", "o8_wall", "e_cv", "e_o1")
    rows: dict[str, list[float]] = {k: [] for k in keys}
    cam = nominal.camera("left")
    K = cam.intrinsics.K
    dist = np.asarray(cam.intrinsics.distortion, dtype=np.float64)
    for seed in range(-3, seeds):
        off = np.random.default_rng([11, seed + 3]).normal(0.0, sigma)
        truth = nominal.with_offsets(dict(zip(POSE6, off.tolist(), strict=True)))
        corr = simulate_clicks(truth, cameras=["left"], features=names, sigma_px=0.5,
                               rng=np.random.default_rng([12, seed + 3]))  # fmt: skip
        T_ow = truth.T_world_object("target").inverse()
        p_obj = np.stack([T_ow.apply(truth.feature(p.feature).p_world) for p in corr.points])
        pix = np.array([p.pixel for p in corr.points])
        c0, w0 = time.process_time(), time.perf_counter()
        _, rvec, tvec = cv2.solvePnP(p_obj, pix, K, dist, flags=cv2.SOLVEPNP_SQPNP)
        rvec, tvec = cv2.solvePnPRefineLM(p_obj, pix, K, dist, rvec, tvec)
        c1, w1 = time.process_time(), time.perf_counter()
        r1 = calibrate(nominal, corr.points, POSE6, starts=1, rng=np.random.default_rng(seed + 3))
        c2, w2 = time.process_time(), time.perf_counter()
        calibrate(nominal, corr.points, POSE6, starts=8, rng=np.random.default_rng(seed + 3))
        c3, w3 = time.process_time(), time.perf_counter()
        if seed < 0:
            continue
        R = cv2.Rodrigues(rvec)[0]
        T_cv = cam.T_world_camera @ SE3.from_rotation_and_translation(
            SO3.from_matrix(R), tvec.reshape(3)
        )
        t_true = truth.T_world_object("target").translation()
        t_o1 = r1.apply(nominal).T_world_object("target").translation()
        for k, v in (("cv_cpu", c1 - c0), ("cv_wall", w1 - w0), ("o1_cpu", c2 - c1),
                     ("o1_wall", w2 - w1), ("o8_cpu", c3 - c2), ("o8_wall", w3 - w2),
                     ("e_cv", float(np.linalg.norm(T_cv.translation() - t_true))),
                     ("e_o1", float(np.linalg.norm(t_o1 - t_true)))):  # fmt: skip
            rows[k].append(v)
    med = {k: float(np.median(v)) for k, v in rows.items()}
    per_start_cpu = (med["o8_cpu"] - med["o1_cpu"]) / 7
    per_start_wall = (med["o8_wall"] - med["o1_wall"]) / 7
    return {
        "seeds": seeds,
        "features": SPEED_N,
        "opencv_ms": {"cpu": 1e3 * med["cv_cpu"], "wall": 1e3 * med["cv_wall"]},
        "ours_1_start_ms": {"cpu": 1e3 * med["o1_cpu"], "wall": 1e3 * med["o1_wall"]},
        "ours_8_starts_ms": {"cpu": 1e3 * med["o8_cpu"], "wall": 1e3 * med["o8_wall"]},
        "ours_per_extra_start_ms": {"cpu": 1e3 * per_start_cpu, "wall": 1e3 * per_start_wall},
        "ratio_1_start_over_opencv": {
            "cpu": med["o1_cpu"] / med["cv_cpu"],
            "wall": med["o1_wall"] / med["cv_wall"],
        },
        "ratio_per_start_over_opencv": {
            "cpu": per_start_cpu / med["cv_cpu"],
            "wall": per_start_wall / med["cv_wall"],
        },
        "error_ratio_ours_over_opencv": med["e_o1"] / med["e_cv"],
    }


# --------------------------------------------------------------------------- summary
def _pct(v: Sequence[float], q: float) -> float:
    return float(np.percentile(np.asarray(v, dtype=np.float64), q))


def _summary(runs: list[dict[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k in ("along_mm", "across_mm", "yaw_deg"):
        vals = [r[k] for r in runs]
        out[f"{k}_median"], out[f"{k}_p95"] = _pct(vals, 50), _pct(vals, 95)
    if "wall_s" in runs[0]:
        out["wall_s_median"] = _pct([r["wall_s"] for r in runs], 50)
        out["wall_s_p90"] = _pct([r["wall_s"] for r in runs], 90)
        out["cpu_s_median"] = _pct([r["cpu_s"] for r in runs], 50)
        out["trusted_share"] = float(np.mean([r["trusted"] for r in runs]))
        # trusted, yet more than 5 mm or 1° from the truth: the worst outcome (believed, wrong)
        out["trusted_but_wrong"] = int(sum(r["trusted"] and not _converged(r) for r in runs))
    if "time_s" in runs[0]:
        out["time_s_median"] = _pct([r["time_s"] for r in runs], 50)
        out["cpu_s_median"] = _pct([r["cpu_s"] for r in runs], 50)
    return out


def _sigma_check(runs: list[dict[str, Any]]) -> dict[str, Any]:
    delta = np.array([r["delta"] for r in runs])
    sigma = np.array([r["sigma"] for r in runs])
    out = {}
    for j, name in enumerate(LEVER_POSE):
        reported = float(np.median(sigma[:, j]))
        std = float(np.std(delta[:, j], ddof=1))
        rms = float(np.sqrt(np.mean(delta[:, j] ** 2)))
        out[name] = {
            "reported_sigma_median": reported,
            "observed_std": std,
            "observed_rms_error": rms,
            "ratio_reported_over_std": reported / std,
            "ratio_reported_over_rms": reported / rms,
        }
    return out


def _converged(r: dict[str, Any]) -> bool:
    pos_mm = float(np.hypot(r["along_mm"], r["across_mm"]))
    return pos_mm < 1e3 * CONVERGED_M and r["yaw_deg"] < np.degrees(CONVERGED_RAD)


def _table(out: dict[str, Any]) -> str:
    s, m, c = out["edges_stereo"], out["edges_mono"], out["convergence"]
    v = out.get("visp", {})
    lines = [
        "| measure | ours (edges) | goal | ViSP vpMbGenericTracker |",
        "|---|---|---|---|",
        f"| stereo across / along median (mm) | {s['across_mm_median']:.2f} / "
        f"{s['along_mm_median']:.2f} | ≤ 0.3 / ≤ 1.0 | "
        + (
            f"{v['stereo']['across_mm_median']:.2f} / {v['stereo']['along_mm_median']:.2f}"
            if "stereo" in v
            else v.get("note", "–")
        )
        + " |",
        f"| stereo across / along p95 (mm) | {s['across_mm_p95']:.2f} / {s['along_mm_p95']:.2f} "
        "| ≤ 0.8 / ≤ 2.5 | "
        + (
            f"{v['stereo']['across_mm_p95']:.2f} / {v['stereo']['along_mm_p95']:.2f}"
            if "stereo" in v
            else "–"
        )
        + " |",
        f"| stereo yaw median / p95 (°) | {s['yaw_deg_median']:.3f} / {s['yaw_deg_p95']:.3f} "
        "| ≤ 0.1 median | "
        + (
            f"{v['stereo']['yaw_deg_median']:.3f} / {v['stereo']['yaw_deg_p95']:.3f}"
            if "stereo" in v
            else "–"
        )
        + " |",
        f"| left camera alone across / along median (mm), yaw (°); trusted | "
        f"{m['across_mm_median']:.2f} / {m['along_mm_median']:.2f}, {m['yaw_deg_median']:.3f}; "
        f"{100 * m['trusted_share']:.0f} % ({m['trusted_but_wrong']} trusted but wrong) | report "
        "| – |",
        f"| converged from the paper's error in a random direction | "
        f"{100 * c['ours_rate']:.0f} % | ≥ 99 % | "
        + (f"{100 * c['visp_rate']:.0f} %" if "visp_rate" in c else "–")
        + " |",
        f"| time of one stereo calibration, wall median (p90); CPU median | "
        f"{s['wall_s_median']:.3f} s ({s['wall_s_p90']:.3f}); {s['cpu_s_median']:.3f} s | ≤ 1 s; "
        "≤ ViSP's | "
        + (
            f"{v['stereo']['time_s_median']:.3f} s; {v['stereo']['cpu_s_median']:.3f} s "
            f"({VISP_TRACKS} track() calls)"
            if "stereo" in v
            else "–"
        )
        + " |",
        f"| trusted (stereo accuracy runs) | {100 * s['trusted_share']:.0f} % | – | – |",
    ]
    sig = out["sigma_check_stereo"]
    lines.append(
        "| reported σ / observed spread (x y z yaw), stereo | "
        + " ".join(f"{sig[n]['ratio_reported_over_std']:.2f}" for n in LEVER_POSE)
        + " (over RMS error: "
        + " ".join(f"{sig[n]['ratio_reported_over_rms']:.2f}" for n in LEVER_POSE)
        + ") | 0.7–1.3 | – |"
    )
    mk = out.get("markers", {}).get("summary")
    if mk:
        lines.append(
            f"| markers, stereo: across / along median (mm) | {mk['across_mm_median']:.2f} / "
            f"{mk['along_mm_median']:.2f} ({mk['seeds']} seeds) | ≤ 0.2 / ≤ 0.6 | – |"
        )
    return "\n".join(lines)


def main(seeds: int = SEEDS) -> dict[str, Any]:
    """Run every part, write ``bench/results/calibration_auto.json`` and return it."""
    cv2.setNumThreads(1)
    t_start = time.perf_counter()
    base = load_world(WORLD)
    nominal = base.scene
    exe, visp_note = _build_visp()
    stereo, mono, conv_ours, conv_visp = [], [], [], []
    visp_trials: list[tuple[Scene, dict[str, Any]]] = []
    truths: list[Scene] = []
    designs: list[Scene] = []
    first_call: dict[str, Any] = {}
    for seed in range(-2, seeds):  # two warm-up trials, not recorded
        key = abs(seed) + 10_000 if seed < 0 else seed
        world = _truth(base, key)
        truth = world.true_scene()
        images = _images(world, key)
        s = _ours(nominal, truth, images, STEREO)
        mo = _ours(nominal, truth, images, ("left",))
        design = _design(truth, nominal, key)
        cv = _ours(design, truth, images, STEREO)
        if seed == -2:
            # The process's first calibration: numba compiles the edge loops (or loads
            # them from its on-disk cache), not counted in the medians.
            first_call = {"cpu_s": s["cpu_s"], "wall_s": s["wall_s"]}
        if seed < 0:
            continue
        stereo.append(s)
        mono.append(mo)
        conv_ours.append(cv)
        truths.append(truth)
        designs.append(design)
        visp_trials += [(nominal, images), (design, images)]
        print(f"seed {seed}: stereo along {s['along_mm']:.2f} across {s['across_mm']:.2f} mm "
              f"yaw {s['yaw_deg']:.3f}° {s['wall_s']:.2f} s", flush=True)  # fmt: skip
    out: dict[str, Any] = {
        "benchmark": "calibration_auto (issue 13)",
        "inputs": {
            "world": WORLD,
            "seeds": seeds,
            "truth": f"default errors {dict(base.errors)} + N(0, {JITTER_M} m) per axis, "
            f"N(0, {np.degrees(JITTER_YAW_RAD):.1f}°) yaw per seed",
            "images": f"MuJoCo render, arm at home; gain U{GAIN_RANGE}, offset U{OFFSET_RANGE} "
            f"grey, Gaussian blur σ {BLUR_SIGMA_PX} px, noise σ {NOISE_GREY} grey",
            "estimate": list(LEVER_POSE),
            "convergence_design_error": "±4.5 cm along, 1 cm across (uniform direction), ±3°",
            "converged_if": "trusted and < 5 mm, < 1° from the truth (ours); < 5 mm, < 1° (ViSP)",
            "machine": f"{platform.machine()}, {os.cpu_count()} cores, python "
            f"{platform.python_version()}",
        },
        "edges_stereo": _summary(stereo),
        "edges_stereo_first_call": first_call
        | {
            "note": "the process's first stereo calibration (a warm-up, not in the medians): "
            "numba compiles the compiled loops of calibrate/render edges on first use, or "
            "loads them from its cache (cache=True, __pycache__)"
        },
        "edges_mono": _summary(mono),
        "sigma_check_stereo": _sigma_check([r for r in stereo if r["trusted"]]),
        "sigma_check_mono": _sigma_check([r for r in mono if r["trusted"]]),
        "sigma_along_mm_median_stereo": _pct([r["sigma_along_mm"] for r in stereo], 50),
        "convergence": {
            "trials": seeds,
            "ours_rate": float(np.mean([r["trusted"] and _converged(r) for r in conv_ours])),
            "ours_within_rate": float(np.mean([_converged(r) for r in conv_ours])),
            "ours_trusted_but_wrong": int(
                sum(r["trusted"] and not _converged(r) for r in conv_ours)
            ),
        },
        "runs": {"stereo": stereo, "mono": mono, "convergence": conv_ours},
    }
    if exe is not None:
        with tempfile.TemporaryDirectory() as tmp:
            res = _visp_trials(exe, nominal, visp_trials, Path(tmp))
        vs = [
            _visp_errors(r["T_world_lever"], truths[k // 2], nominal)
            | {"time_s": r["time_s"], "cpu_s": r["cpu_s"], "features": r["features"]}
            for k, r in enumerate(res)
        ]
        v_acc, v_conv = vs[0::2], vs[1::2]
        conv_visp = [_converged(r) for r in v_conv]
        out["visp"] = {"note": visp_note, "stereo": _summary(v_acc), "runs": vs,
                       "tracks": VISP_TRACKS}  # fmt: skip
        out["convergence"]["visp_rate"] = float(np.mean(conv_visp))
        e, vv = out["edges_stereo"], out["visp"]["stereo"]
        out["ratios_ours_over_visp"] = {
            k: e[k] / vv[k] if vv[k] > 0 else None
            for k in ("along_mm_median", "across_mm_median", "yaw_deg_median", "along_mm_p95")
        } | {
            "time_median": e["wall_s_median"] / vv["time_s_median"],
            "cpu_median": e["cpu_s_median"] / vv["cpu_s_median"],
        }
    else:
        out["visp"] = {"note": visp_note}
        print(visp_note)
    try:
        from bench.calibration_markers import measure_markers
    except ImportError:
        out["markers"] = {"note": "skipped: bench/calibration_markers.py not present"}
    else:
        out["markers"] = measure_markers(seeds)
    out["solver_speed"] = solver_speed()
    out["runtime_s"] = time.perf_counter() - t_start
    out["note"] = "timings on a shared, busy 2-core machine"
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(out, indent=2, default=float) + "\n")
    print(_table(out))
    return out


if __name__ == "__main__":
    import sys

    if sys.argv[1:] == ["speed"]:  # the solver-speed part alone, into the existing results
        done = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
        done["solver_speed"] = solver_speed()
        RESULTS.write_text(json.dumps(done, indent=2, default=float) + "\n")
        print(json.dumps(done["solver_speed"], indent=2))
    else:
        main()
