"""The Kinect-like RGB-D sensor's depth: true depth → what the sensor reports.

Noise and disparity quantisation come from :func:`teletwin.camera.kinect.add_kinect_noise`
(Nguyen et al. 2012, simulated in disparity units; out-of-range pixels → 0). The simulator
adds what depends on the scene: drop-outs at depth edges (the projector/camera baseline
leaves a shadow and mixed pixels there) and drop-outs in smoke (:func:`depth_survival`).
Invalid depth is 0, never NaN.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from teletwin.camera import add_kinect_noise
from teletwin.sim.smoke import depth_survival

__all__ = ["EDGE_JUMP_FRACTION", "depth_edges", "simulate_kinect_depth"]

EDGE_JUMP_FRACTION = 0.04
"""A neighbour nearer or farther by more than this fraction of the depth marks an edge."""


def depth_edges(
    depth_m: npt.ArrayLike, *, jump_fraction: float = EDGE_JUMP_FRACTION
) -> npt.NDArray[np.bool_]:
    """Pixels (H, W) within one pixel of a depth discontinuity."""
    z = np.asarray(depth_m, dtype=np.float64)
    pad = np.pad(z, 1, mode="edge")
    h, w = z.shape
    edge = np.zeros((h, w), dtype=bool)
    for dy, dx in ((0, 1), (2, 1), (1, 0), (1, 2), (0, 0), (0, 2), (2, 0), (2, 2)):
        neighbour = pad[dy : dy + h, dx : dx + w]
        edge |= np.abs(neighbour - z) > jump_fraction * np.minimum(neighbour, z)
    return edge


def simulate_kinect_depth(
    true_depth_m: npt.ArrayLike,
    range_m: npt.ArrayLike,
    rng: np.random.Generator,
    *,
    beta_per_m: float = 0.0,
    min_m: float = 0.5,
    max_m: float = 4.0,
) -> npt.NDArray[np.float32]:
    """Simulated Kinect depth (H, W) float32 metres, 0 where invalid.

    Args:
        true_depth_m: (H, W) rendered camera-z depth, m.
        range_m: (H, W) distance along each pixel's ray, m (for the smoke's path length).
        rng: the site's random generator.
        beta_per_m: smoke density, 1/m.
        min_m, max_m: working range.
    """
    z = np.asarray(true_depth_m, dtype=np.float64)
    noisy = add_kinect_noise(z, rng, min_m=min_m, max_m=max_m)
    noisy[depth_edges(z)] = 0.0
    if beta_per_m > 0.0:
        survive = rng.random(z.shape) < depth_survival(range_m, beta_per_m)
        noisy[~survive] = 0.0
    return noisy
