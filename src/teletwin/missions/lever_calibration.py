"""The smoke-lever calibration step: clicks on both cameras → lever pose → before/after.

This is the main job of the foundation stage (`teletwin demo`): the design data puts the
lever 4.5 cm off along the cameras' line of sight; stereo model-based image measurement
brings it back. Errors are reported against the world's truth, split along and across the
line of sight from the stereo pair's midpoint.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from teletwin.calibrate import CalibrationResult, Correspondences, calibrate, simulate_clicks
from teletwin.render import render_virtual
from teletwin.report import overlay_figure, save_png
from teletwin.scene import Scene, World

__all__ = [
    "LEVER_POSE",
    "PoseError",
    "line_of_sight",
    "pose_error",
    "run_lever_calibration",
]

FloatArray = npt.NDArray[np.float64]
Image = npt.NDArray[np.uint8]

LEVER_POSE = ("lever.position.x", "lever.position.y", "lever.position.z", "lever.yaw")


@dataclass(frozen=True)
class PoseError:
    """Position error split along/across the line of sight (m) and the yaw error (rad)."""

    along_m: float
    across_m: float
    yaw_rad: float

    def to_json(self) -> dict[str, float]:
        return {
            "along_mm": 1000 * self.along_m,
            "across_mm": 1000 * self.across_m,
            "yaw_deg": float(np.degrees(self.yaw_rad)),
        }


def line_of_sight(scene: Scene, cameras: Sequence[str], target_world: FloatArray) -> FloatArray:
    """Unit vector from the cameras' midpoint to ``target_world``."""
    mid = np.mean([scene.cameras[c].position_world for c in cameras], axis=0)
    d = np.asarray(target_world) - mid
    return d / np.linalg.norm(d)


def pose_error(model: Scene, truth: Scene, obj: str, los: FloatArray) -> PoseError:
    keys = ("position.x", "position.y", "position.z")
    e = np.array([model.value(f"{obj}.{k}") - truth.value(f"{obj}.{k}") for k in keys])
    along = float(e @ los)
    across = float(np.linalg.norm(e - along * los))
    dyaw = model.value(f"{obj}.yaw") - truth.value(f"{obj}.yaw")
    return PoseError(abs(along), across, float(np.angle(np.exp(1j * dyaw))))


def _real_image(truth: Scene, camera: str) -> Image:
    # Until a site renders, the "real" image is the true world drawn by the master's own
    # rasteriser on a dark background.
    return render_virtual(truth, truth.cameras[camera], background=(38, 40, 46))


def run_lever_calibration(
    world: World,
    *,
    rng: np.random.Generator,
    out_dir: Path,
    cameras: Sequence[str] = ("left", "right"),
    sigma_px: float = 0.5,
    starts: int = 8,
    real_image: Callable[[Scene, str], Image] = _real_image,
) -> dict[str, Any]:
    """Run the calibration step and write ``calibration.json`` and the overlay figures.

    Returns:
        metrics: RMS before/after, pose errors before/after, estimate ± sigma, timings.
    """
    truth = world.true_scene()
    model = world.scene
    los = line_of_sight(model, cameras, truth.T_world_object("lever").translation())
    corr: Correspondences = simulate_clicks(
        truth, cameras=cameras, features="lever.*", sigma_px=sigma_px, rng=rng
    )
    result: CalibrationResult = calibrate(model, corr.points, LEVER_POSE, starts=starts, rng=rng)
    calibrated = result.apply(model)
    before = pose_error(model, truth, "lever", los)
    after = pose_error(calibrated, truth, "lever", los)
    (out_dir / "calibration.json").write_text(
        json.dumps(
            {
                "result": result.to_json(),
                "correspondences": corr.to_json(),
                "error_before": before.to_json(),
                "error_after": after.to_json(),
            },
            indent=2,
        )
        + "\n"
    )
    cam = cameras[0]
    real = real_image(truth, cam)
    pix = np.array([p.pixel for p in corr.points if p.camera == cam])
    save_png(
        overlay_figure(
            real,
            model,
            model.cameras[cam],
            points=pix,
            caption=f"before calibration: RMS {result.rms_px_before:.1f} px",
        ),
        out_dir / "overlay_before.png",
    )
    save_png(
        overlay_figure(
            real,
            calibrated,
            model.cameras[cam],
            points=pix,
            caption=f"after calibration: RMS {result.rms_px_after:.2f} px",
        ),
        out_dir / "overlay_after.png",
    )
    return {
        "points": len(corr.points),
        "rms_px_before": result.rms_px_before,
        "rms_px_after": result.rms_px_after,
        "converged": result.converged,
        "outliers": list(result.outliers),
        "error_before": before.to_json(),
        "error_after": after.to_json(),
        "parameters": result.to_json()["parameters"],
        "truth": {n: world.true_value(n) for n in LEVER_POSE},
        "unobservable": [u.text for u in result.unobservable],
    }
