"""Simulated operator clicks: the true projection of visible features plus pixel noise.

For tests, demos and benchmarks. The "real" image positions come from the *true* scene
(a world's real site); the names are the model's features, as an operator would pick them.
"""

from __future__ import annotations

import fnmatch
from collections.abc import Sequence

import numpy as np

from teletwin.calibrate.correspondences import Correspondence, Correspondences
from teletwin.errors import CalibrationError
from teletwin.scene import Scene, visible_features

__all__ = ["simulate_clicks"]


def simulate_clicks(
    true_scene: Scene,
    *,
    cameras: Sequence[str],
    rng: np.random.Generator,
    features: str | Sequence[str] = "*",
    sigma_px: float = 0.5,
    click_sigma_px: float | None = None,
    estimate: Sequence[str] = (),
    max_per_camera: int | None = None,
) -> Correspondences:
    """Clicks on every visible feature matching ``features`` (glob or list) in each camera.

    Args:
        sigma_px: the sigma written into the correspondences (what the operator claims).
        click_sigma_px: the actual scatter of the clicks (defaults to ``sigma_px``).
        max_per_camera: keep at most this many features per camera (first in name order).

    Raises:
        CalibrationError: an unknown camera, or no feature matches / is visible.
    """
    scatter = sigma_px if click_sigma_px is None else click_sigma_px
    patterns = [features] if isinstance(features, str) else list(features)
    all_features = true_scene.features()
    chosen = {n: f for n, f in all_features.items() if any(fnmatch.fnmatch(n, p) for p in patterns)}
    if not chosen:
        raise CalibrationError(f"no feature matches {patterns}; e.g. {sorted(all_features)[:6]}")
    points: list[Correspondence] = []
    for cam_name in cameras:
        if cam_name not in true_scene.cameras:
            raise CalibrationError(
                f"unknown camera {cam_name!r}; valid: {sorted(true_scene.cameras)}"
            )
        cam = true_scene.cameras[cam_name]
        seen = sorted(visible_features(chosen, cam), key=lambda f: f.name)
        if max_per_camera is not None:
            seen = seen[:max_per_camera]
        if not seen:
            continue
        pix = cam.project(np.stack([f.p_world for f in seen])).pixels
        pix = pix + rng.normal(0.0, scatter, pix.shape)
        for f, uv in zip(seen, pix, strict=True):
            points.append(Correspondence(cam_name, f.name, (float(uv[0]), float(uv[1])), sigma_px))
    if not points:
        raise CalibrationError(f"none of {patterns} is visible in cameras {list(cameras)}")
    return Correspondences(tuple(points), tuple(estimate))
