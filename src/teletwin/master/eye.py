"""The scripted operator's eye: click model features where they appear in a real image.

A person looks at the real image and clicks where a corner of the lever *is*, then the
nearest visible model feature on the virtual image is taken as its partner (Oyama §3.2).
The scripted operator finds that place from the image alone, by model-based edge matching
(the paper's future work): around each visible feature it takes the twin's wireframe edges
(drawn where the twin predicts them) and slides them over the real image's edge map,
keeping the shift with the smallest truncated chamfer distance. The click is the predicted
pixel plus that shift, with a person's scatter — and now and then a gross mis-click. It
uses only the image and the twin, never the true world.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np
import numpy.typing as npt

from teletwin.calibrate import Correspondence
from teletwin.camera import Camera
from teletwin.render import visible_segments
from teletwin.scene import Scene, visible_features

__all__ = ["click_features", "edge_distance_map", "model_edge_pixels"]

FloatArray = npt.NDArray[np.float64]
_TRUNCATE_PX = 6.0


def edge_distance_map(rgb: npt.NDArray[np.uint8]) -> npt.NDArray[np.float32]:
    """(H, W) distance in px to the nearest image edge (Canny), truncated."""
    gray = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY)
    gray = cv2.GaussianBlur(gray, (3, 3), 0)
    edges = cv2.Canny(gray, 20, 60)
    dt = cv2.distanceTransform(255 - edges, cv2.DIST_L2, 3)
    return np.minimum(dt, _TRUNCATE_PX).astype(np.float32)


def model_edge_pixels(twin: Scene, camera: Camera, *, step_px: float = 1.0) -> FloatArray:
    """(N, 2) pixels sampled along the twin's visible wireframe edges."""
    out = []
    for _, a, b in visible_segments(twin, camera):
        p_cam = camera.to_camera(np.stack([a, b]))
        if np.any(p_cam[:, 2] <= camera.near_m):
            continue
        uv = camera.intrinsics.project_camera(p_cam)
        n = max(2, int(np.linalg.norm(uv[1] - uv[0]) / step_px) + 1)
        t = np.linspace(0.0, 1.0, n)[:, None]
        out.append(uv[0] + t * (uv[1] - uv[0]))
    return np.vstack(out) if out else np.zeros((0, 2))


def _bilinear(img: npt.NDArray[np.float32], uv: FloatArray) -> FloatArray:
    h, w = img.shape
    u = np.clip(uv[..., 0], 0, w - 1.001)
    v = np.clip(uv[..., 1], 0, h - 1.001)
    u0, v0 = np.floor(u).astype(int), np.floor(v).astype(int)
    fu, fv = u - u0, v - v0
    a = img[v0, u0] * (1 - fu) + img[v0, u0 + 1] * fu
    b = img[v0 + 1, u0] * (1 - fu) + img[v0 + 1, u0 + 1] * fu
    return a * (1 - fv) + b * fv


def _best_shift(
    dt: npt.NDArray[np.float32], pts: FloatArray, search_px: float
) -> tuple[FloatArray, float]:
    """Integer grid search then a 0.1 px refinement of the mean truncated chamfer."""
    r = int(np.ceil(search_px))
    grid = np.arange(-r, r + 1, dtype=np.float64)
    du, dv = np.meshgrid(grid, grid)
    shifts = np.column_stack([du.ravel(), dv.ravel()])
    costs = _bilinear(dt, pts[None, :, :] + shifts[:, None, :]).mean(axis=1)
    best = shifts[int(np.argmin(costs))]
    fine = np.arange(-1.0, 1.0001, 0.1)
    fu, fv = np.meshgrid(fine, fine)
    cand = best + np.column_stack([fu.ravel(), fv.ravel()])
    c2 = _bilinear(dt, pts[None, :, :] + cand[:, None, :]).mean(axis=1)
    k = int(np.argmin(c2))
    return cand[k], float(c2[k])


def click_features(
    rgb: npt.NDArray[np.uint8],
    twin: Scene,
    camera: Camera,
    *,
    features: Sequence[str],
    rng: np.random.Generator,
    scatter_px: float = 0.7,
    sigma_px: float = 1.0,
    misclick_prob: float = 0.03,
    search_px: float = 15.0,
    window_px: float = 22.0,
    max_chamfer_px: float = 1.5,
    coherence_px: float = 4.0,
) -> list[Correspondence]:
    """Clicks for the twin's visible ``features`` as they appear in ``rgb`` from ``camera``.

    A feature is skipped when its neighbourhood has too few model edges, no good match
    (occluded, or in smoke), or a match whose shift disagrees with the other features' by
    more than ``coherence_px``: a person would not click what they cannot see.
    """
    feats = {n: twin.feature(n) for n in features}
    seen = visible_features(feats, camera, margin_px=6.0)
    if not seen:
        return []
    dt = edge_distance_map(rgb)
    edges = model_edge_pixels(twin, camera)
    pred = camera.project(np.stack([f.p_world for f in seen])).pixels
    h, w = rgb.shape[:2]
    found: list[tuple[int, FloatArray]] = []
    for i, p in enumerate(pred):
        near = edges[np.linalg.norm(edges - p, axis=1) < window_px]
        if len(near) < 12:
            continue
        shift, cost = _best_shift(dt, near, search_px)
        if cost <= max_chamfer_px:
            found.append((i, shift))
    if not found:
        return []
    # The design error moves the object rigidly, so its corners all appear shifted alike in
    # the image; a corner whose best shift disagrees with the others matched some other edge
    # (the robot, a neighbour) and a person would not click there.
    median = np.median(np.stack([s for _, s in found]), axis=0)
    clicks: list[Correspondence] = []
    for i, shift in found:
        if np.linalg.norm(shift - median) > coherence_px:
            continue
        uv = pred[i] + shift + rng.normal(0.0, scatter_px, 2)
        if rng.random() < misclick_prob:
            angle = rng.uniform(0, 2 * np.pi)
            uv = uv + rng.uniform(20.0, 40.0) * np.array([np.cos(angle), np.sin(angle)])
        uv = np.clip(uv, 0.0, [w - 1.0, h - 1.0])
        clicks.append(
            Correspondence(camera.name, seen[i].name, (float(uv[0]), float(uv[1])), sigma_px)
        )
    return clicks
