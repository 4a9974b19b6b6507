"""Synthetic RGB-D frames: a ball on a table among clutter, ray-cast analytically.

The sensor is a registered Kinect v1 (640×480, f = 580 px): one pixel-center ray per pixel,
intersected in closed form with a sphere (the ball), a table plane (world z = 0) and vertical
cylinders and spheres of other colours (clutter). Colour is Lambertian under one light plus
pixel noise; depth is the exact z of the hit, then :func:`add_kinect_noise`. Used by the tests,
the benchmark and, through :func:`kinect_v1_intrinsics`, anyone needing the sensor's model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from teletwin.camera import Intrinsics, add_kinect_noise, look_at
from teletwin.geometry import SE3

__all__ = ["SyntheticFrame", "kinect_v1_intrinsics", "render_ball_scene"]

FloatArray = npt.NDArray[np.float64]

BALL_RGB = (200.0, 28.0, 24.0)  # red: hue ≈ 1.4°, so pixel noise wraps it through 0°/360°
TABLE_RGB = (150.0, 125.0, 100.0)
CLUTTER_RGB = ((40.0, 160.0, 60.0), (40.0, 70.0, 190.0), (210.0, 190.0, 40.0))
_LIGHT_WORLD = np.array([0.3, -0.4, 0.87]) / np.linalg.norm([0.3, -0.4, 0.87])


@dataclass(frozen=True)
class SyntheticFrame:
    """One rendered RGB-D frame with its ground truth.

    Attributes:
        rgb: (H, W, 3) uint8, registered to the depth image.
        depth_m: (H, W) float32 metres with Kinect v1 noise (or exact if noise was off), 0 = none.
        depth_true_m: (H, W) float32 exact depth, metres, 0 = no surface.
        intrinsics: the sensor's pinhole model.
        T_world_sensor: sensor pose in the world (world z up, table at z = 0).
        ball_center_sensor: (3,) true ball center, metres, sensor frame.
        ball_center_world: (3,) true ball center, metres, world frame.
        ball_radius_m: true ball radius, metres.
        ball_mask: (H, W) bool, pixels whose ray hits the ball first.
    """

    rgb: npt.NDArray[np.uint8]
    depth_m: npt.NDArray[np.float32]
    depth_true_m: npt.NDArray[np.float32]
    intrinsics: Intrinsics
    T_world_sensor: SE3
    ball_center_sensor: FloatArray
    ball_center_world: FloatArray
    ball_radius_m: float
    ball_mask: npt.NDArray[np.bool_]


def kinect_v1_intrinsics() -> Intrinsics:
    """The Kinect v1 depth camera: 640×480 px, fx = fy = 580 px, center (319.5, 239.5)."""
    return Intrinsics(580.0, 580.0, 319.5, 239.5, 640, 480)


def _sphere_hit(o: FloatArray, d: FloatArray, c: FloatArray, r: float) -> FloatArray:
    """Ray parameter of the first hit of rays o + t d (d: (N, 3)) with a sphere; inf if none."""
    oc = o - c
    a = np.einsum("ij,ij->i", d, d)
    b = d @ oc
    disc = b * b - a * (oc @ oc - r * r)
    t = (-b - np.sqrt(np.maximum(disc, 0.0))) / a
    return np.where((disc >= 0) & (t > 0), t, np.inf)


def _cylinder_hit(o: FloatArray, d: FloatArray, xy: FloatArray, r: float, h: float) -> FloatArray:
    """First hit with a closed vertical cylinder standing on z = 0 (side wall or top cap)."""
    oc = o[:2] - xy
    dxy = d[:, :2]
    a = np.einsum("ij,ij->i", dxy, dxy)
    b = dxy @ oc
    disc = b * b - a * (oc @ oc - r * r)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_side = (-b - np.sqrt(np.maximum(disc, 0.0))) / a
        z_side = o[2] + t_side * d[:, 2]
        t_side = np.where(
            (disc >= 0) & (t_side > 0) & (z_side >= 0) & (z_side <= h), t_side, np.inf
        )
        t_top = (h - o[2]) / d[:, 2]
    p_top = o[:2] + t_top[:, None] * dxy
    on_top = (t_top > 0) & (np.sum((p_top - xy) ** 2, axis=1) <= r * r)
    return np.minimum(t_side, np.where(on_top, t_top, np.inf))


def render_ball_scene(
    rng: np.random.Generator,
    *,
    distance_m: float = 0.8,
    ball_radius_m: float = 0.035,
    elevation_rad: float | None = None,
    n_clutter: int = 4,
    noise: bool = True,
    rgb_noise: float = 3.0,
    intrinsics: Intrinsics | None = None,
) -> SyntheticFrame:
    """Render a red ball on a table, seen from ``distance_m`` (sensor origin to ball center).

    The azimuth, the elevation (when not given: 25°–55°), where in the image the ball lands
    (within the central 60 %), and the clutter (green, blue, yellow cylinders and spheres,
    at least 8 cm from the ball) are drawn from ``rng``.

    Args:
        rng: random generator (pose, clutter, colour and depth noise).
        distance_m: distance from the sensor origin to the ball center, metres.
        ball_radius_m: ball radius, metres.
        elevation_rad: angle of the line of sight below horizontal, rad.
        n_clutter: number of clutter objects.
        noise: apply Kinect v1 depth noise and quantisation.
        rgb_noise: standard deviation of the colour noise, in 0–255 units.
        intrinsics: sensor model (Kinect v1 when None).

    Returns:
        The frame and its ground truth.
    """
    K = intrinsics or kinect_v1_intrinsics()
    center_w = np.array([0.0, 0.0, ball_radius_m])
    az = rng.uniform(0, 2 * np.pi)
    el = rng.uniform(np.radians(25), np.radians(55)) if elevation_rad is None else elevation_rad
    eye = center_w + distance_m * np.array(
        [np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)]
    )
    # Aim so the ball lands off-center: pick its pixel, then look at the point on that ray's
    # complement. Done by looking at a target displaced perpendicular to the line of sight.
    T0 = look_at(eye, center_w)
    shift_px = rng.uniform(-0.3, 0.3, size=2) * np.array([K.width, K.height])
    shift_sensor = np.array([shift_px[0] / K.fx, shift_px[1] / K.fy, 0.0]) * distance_m
    target = center_w - T0.rotation().apply(shift_sensor)
    T_world_sensor = look_at(eye, target)

    v, u = np.mgrid[0 : K.height, 0 : K.width]
    pix = np.stack([u.ravel(), v.ravel()], axis=1).astype(np.float64)
    d_sensor = K.rays(pix)  # z = 1, so the ray parameter is the depth
    R = T_world_sensor.rotation().as_matrix()
    d_world = d_sensor @ R.T

    hits = [_sphere_hit(eye, d_world, center_w, ball_radius_m)]
    colours = [BALL_RGB]
    with np.errstate(divide="ignore"):
        t_table = np.where(d_world[:, 2] < 0, -eye[2] / d_world[:, 2], np.inf)
    hits.append(t_table)
    colours.append(TABLE_RGB)
    shapes: list[tuple[str, FloatArray, float, float]] = []
    for k in range(n_clutter):
        toward_eye = eye[:2] / np.linalg.norm(eye[:2])
        while True:
            xy = rng.uniform(-0.35, 0.35, size=2)
            lateral = abs(xy[0] * toward_eye[1] - xy[1] * toward_eye[0])
            in_front = xy @ toward_eye > 0 and lateral < 0.15  # would hide the ball
            if np.linalg.norm(xy) > 0.08 + ball_radius_m + 0.06 and not in_front:
                break
        size = rng.uniform(0.025, 0.06)
        if k % 2 == 0:
            height = rng.uniform(0.05, 0.2)
            hits.append(_cylinder_hit(eye, d_world, xy, size, height))
            shapes.append(("cylinder", xy, size, height))
        else:
            hits.append(_sphere_hit(eye, d_world, np.array([*xy, size]), size))
            shapes.append(("sphere", np.array([*xy, size]), size, 0.0))
        colours.append(CLUTTER_RGB[k % len(CLUTTER_RGB)])
    t_all = np.stack(hits)
    first = np.argmin(t_all, axis=0)
    t = t_all[first, np.arange(t_all.shape[1])]
    hit = np.isfinite(t)
    depth_true = np.where(hit, t, 0.0).reshape(K.height, K.width)

    p_world = eye + t[:, None] * d_world
    normals = np.zeros_like(p_world)
    normals[:, 2] = 1.0
    ball = hit & (first == 0)
    normals[ball] = (p_world[ball] - center_w) / ball_radius_m
    for k, (kind, c, size, _height) in enumerate(shapes):
        sel = hit & (first == k + 2)
        if kind == "sphere":
            normals[sel] = (p_world[sel] - c) / size
        else:
            radial = p_world[sel, :2] - c
            rn = np.linalg.norm(radial, axis=1, keepdims=True)
            is_side = np.abs(rn[:, 0] - size) < 1e-6
            n = np.zeros((int(sel.sum()), 3))
            n[is_side, :2] = radial[is_side] / rn[is_side]
            n[~is_side, 2] = 1.0
            normals[sel] = n
    shade = 0.35 + 0.65 * np.clip(normals @ _LIGHT_WORLD, 0.0, 1.0)
    base = np.asarray(colours)[first]
    rgb = np.where(hit[:, None], base * shade[:, None], 20.0)
    rgb = rgb + rgb_noise * rng.standard_normal(rgb.shape)
    rgb_img = np.clip(np.round(rgb), 0, 255).astype(np.uint8).reshape(K.height, K.width, 3)

    depth_true32 = depth_true.astype(np.float32)
    depth = add_kinect_noise(depth_true32, rng) if noise else depth_true32.copy()
    center_s = T_world_sensor.inverse().apply(center_w)
    return SyntheticFrame(
        rgb=rgb_img,
        depth_m=depth,
        depth_true_m=depth_true32,
        intrinsics=K,
        T_world_sensor=T_world_sensor,
        ball_center_sensor=center_s,
        ball_center_world=center_w,
        ball_radius_m=ball_radius_m,
        ball_mask=ball.reshape(K.height, K.width),
    )
