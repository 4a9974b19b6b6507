"""Issue 13: the smoke-lever lever's pose from fiducial markers in stereo, no clicks.

``measure_markers(seeds)`` is called by ``bench/bench_calibration_auto.py`` (which owns the
table); run alone with ``python -m bench.calibration_markers [SEEDS]``.

Per seed: the true lever is smoke-lever's error (4.5 cm along and 1 cm across the line of
sight, 3° of yaw) plus a draw of N(0, 5 mm) per axis and N(0, 0.5°) of yaw, so every seed
renders a different image; the arm is stowed behind the cameras; each image gets a slight
blur (Gaussian σ = 0.5 px), a lighting change (gain 0.9, offset +8 grey levels) and sensor
noise (σ = 2 grey levels). The markers' corners in both cameras are the correspondences;
the lever's position and yaw are estimated from the nominal design data with 8 starts.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import sys
import time
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from teletwin.calibrate import Correspondence, calibrate, marker_correspondences
from teletwin.clock import SimClock
from teletwin.missions.pose_error import LEVER_POSE, line_of_sight, pose_error
from teletwin.scene import World, load_world
from teletwin.sim import SimSite

__all__ = ["WORLD", "degrade", "measure_markers", "stow_arm"]

WORLD = "smoke-lever-markers"
CAMERAS = ("left", "right")
STOWED_Q_RAD = np.deg2rad([170.0, 90.0, 0.0, 0.0])  # arm turned back, below the cameras
BLUR_SIGMA_PX = 0.5
NOISE_GREY = 2.0
GAIN, OFFSET_GREY = 0.9, 8.0
JITTER_M, JITTER_YAW_RAD = 0.005, np.deg2rad(0.5)


def stow_arm(site: SimSite) -> None:
    """Put the arm out of the cameras' view (joint angles set, no physics step)."""
    import mujoco

    mj: Any = mujoco
    site.data.qpos[site.arm.qpos] = STOWED_Q_RAD
    mj.mj_forward(site.model, site.data)


def degrade(rgb: npt.NDArray[np.uint8], rng: np.random.Generator) -> npt.NDArray[np.uint8]:
    """Blur, lighting change and sensor noise of a real camera (see the module text)."""
    img = cv2.GaussianBlur(rgb.astype(np.float64), (0, 0), BLUR_SIGMA_PX)
    img = GAIN * img + OFFSET_GREY + rng.normal(0.0, NOISE_GREY, img.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def _one(seed: int) -> dict[str, Any]:
    base = load_world(WORLD)
    rng = np.random.default_rng(seed)
    errors = dict(base.errors)
    for n in LEVER_POSE[:3]:
        errors[n] = errors.get(n, 0.0) + float(rng.normal(0.0, JITTER_M))
    errors["lever.yaw"] = errors.get("lever.yaw", 0.0) + float(rng.normal(0.0, JITTER_YAW_RAD))
    world = World(scene=base.scene, errors=errors, source=f"{WORLD}+seed{seed}")
    site = SimSite(world, clock=SimClock(), seed=seed)
    try:
        stow_arm(site)
        images = {c: degrade(site.render(c).rgb, rng) for c in CAMERAS}
    finally:
        site.close()
    t0 = time.perf_counter()
    points: list[Correspondence] = []
    found = 0
    for cam, img in images.items():
        det = marker_correspondences(img, cam, world.scene)
        points += [p for p in det.points if p.feature.startswith("lever.")]
        found += sum(1 for f, _ in det.found)
    result = calibrate(world.scene, points, LEVER_POSE, starts=8, rng=np.random.default_rng(seed))
    elapsed = time.perf_counter() - t0
    nominal, truth = world.scene, world.true_scene()
    los = line_of_sight(nominal, CAMERAS, truth.T_world_object("lever").translation())
    err = pose_error(result.apply(nominal), truth, "lever", los)
    e = np.array([result.estimate[n] - world.true_value(n) for n in LEVER_POSE[:3]])
    return {
        "seed": seed,
        "points": len(points),
        "markers_found": found,
        "along_mm": 1e3 * err.along_m,
        "across_mm": 1e3 * err.across_m,
        "yaw_deg": float(np.degrees(abs(err.yaw_rad))),
        "residual_scale": result.residual_scale,
        "trusted": result.trusted,
        "sigma_along_mm": 1e3 * _sigma_along(result, los),
        "z_along": float(e @ los) / _sigma_along(result, los),
        "time_s": elapsed,
    }


def _sigma_along(result: Any, los: npt.NDArray[np.float64]) -> float:
    C = np.asarray(result.covariance)[:3, :3]
    return float(np.sqrt(max(los @ C @ los, 0.0)))


def measure_markers(seeds: int = 20) -> dict[str, Any]:
    """Markers-only stereo calibration of the lever over ``seeds`` seeds (0 … seeds − 1).

    Returns:
        ``{"runs": [...], "summary": {...}}`` with the median and p95 error across and along
        the line of sight (mm), the median yaw error (deg), the share of trusted results,
        the median residual scale (≈ 1 when the corners' σ is honest), the RMS of the along
        error in units of its reported σ (1 when honest) and the median time
        of detection + calibration of one stereo pair (s).
    """
    runs = [_one(s) for s in range(seeds)]

    def col(k: str) -> npt.NDArray[np.float64]:
        return np.array([r[k] for r in runs], dtype=np.float64)

    summary = {
        "seeds": seeds,
        "world": WORLD,
        "across_mm_median": float(np.median(col("across_mm"))),
        "along_mm_median": float(np.median(col("along_mm"))),
        "across_mm_p95": float(np.percentile(col("across_mm"), 95)),
        "along_mm_p95": float(np.percentile(col("along_mm"), 95)),
        "yaw_deg_median": float(np.median(col("yaw_deg"))),
        "trusted_share": float(np.mean(col("trusted"))),
        "residual_scale_median": float(np.median(col("residual_scale"))),
        "sigma_along_mm_median": float(np.median(col("sigma_along_mm"))),
        # RMS of (error along / reported σ along): 1 when the σ is honest, < 1 conservative.
        "z_along_rms": float(np.sqrt(np.mean(col("z_along") ** 2))),
        "points_median": float(np.median(col("points"))),
        "time_s_median": float(np.median(col("time_s"))),
    }
    return {"runs": runs, "summary": summary}


if __name__ == "__main__":
    out = measure_markers(int(sys.argv[1]) if len(sys.argv) > 1 else 20)
    for k, v in out["summary"].items():
        print(f"{k:24s} {v}")
