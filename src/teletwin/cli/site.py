"""``teletwin site render|capture|info|serve WORLD``: look at the simulated site, or serve it.

WORLD is a world file, or a built-in scene name for its default world. ``capture`` writes the
depth sensor's RGB-D frame as the ``.npz`` that ``teletwin perceive`` reads and, with
``--cloud``, its point cloud (sensor frame, metres) as a file ``teletwin fit`` reads.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from teletwin.cli import serve_cmd
from teletwin.cli.argtypes import (
    SEED_HELP,
    SMOKE_BETA_MAX_PER_M,
    ArgumentParser,
    bounded,
    output_file,
    seed,
    smoke_beta,
)
from teletwin.clock import SimClock
from teletwin.errors import RenderError, SimError
from teletwin.scene import load_world

__all__ = ["register", "run"]

_SETTLE_S = 0.2  # let free bodies come to rest before the picture
_IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
_CLOUD_SUFFIXES = (".pcd", ".ply", ".xyz", ".txt", ".npy")
_WORLD_HELP = "world file, or built-in scene name for its default world"
_hue = bounded(float, expected="an angle in degrees", name="hue", low=0.0, high=360.0, unit="°")


def _site(world: str, seed: int):
    from teletwin.sim import SimSite

    clock = SimClock()
    site = SimSite(load_world(world), clock=clock, seed=seed)
    clock.advance(_SETTLE_S)
    site.step()
    return site


def _depth_png(depth_m: np.ndarray) -> np.ndarray:
    import cv2

    valid = depth_m > 0
    scaled = np.clip((depth_m - 0.5) / (4.0 - 0.5), 0.0, 1.0)
    img = cv2.applyColorMap((255 * (1.0 - scaled)).astype(np.uint8), cv2.COLORMAP_TURBO)
    img[~valid] = 0
    return img


def _render(args: argparse.Namespace) -> int:
    import cv2

    site = _site(args.world, args.seed)
    try:
        if args.camera not in site.camera_names:
            raise SimError(
                f"camera {args.camera!r} is not in this world; cameras: {site.camera_names}"
            )
        if args.smoke is not None:
            site.set_smoke(args.smoke)
        if args.depth:
            if args.camera == "rgbd":
                depth = site.rgbd().depth_m
            else:
                depth = site.true_depth(args.camera).astype(np.float32)
                depth[depth > 4.0] = 0.0
            bgr = _depth_png(depth)
        else:
            bgr = site.render(args.camera).rgb[..., ::-1]
        out = Path(args.output)
        if not cv2.imwrite(str(out), np.ascontiguousarray(bgr)):
            raise RenderError(f"could not write {out}")
        what = "depth" if args.depth else "image"
        print(
            f"wrote {out}: {args.camera} {what} of {site.scene.name!r}, "
            f"smoke β={site.smoke_beta_per_m:g}/m"
        )
    finally:
        site.close()
    return 0


def _capture(args: argparse.Namespace) -> int:
    from teletwin.perception import BallPipelineOptions, depth_to_cloud, hue_mask, write_cloud

    site = _site(args.world, args.seed)
    try:
        frame = site.rgbd()
    finally:
        site.close()
    k = frame.camera.intrinsics
    if np.any(k.distortion):
        raise SimError(
            f"the depth sensor of {site.scene.name!r} has lens distortion {k.distortion.tolist()}; "
            "a frame file holds K only, so it cannot be captured faithfully"
        )
    K = np.array([[k.fx, 0.0, k.cx], [0.0, k.fy, k.cy], [0.0, 0.0, 1.0]])
    np.savez_compressed(
        args.output,
        rgb=frame.rgb,
        depth=frame.depth_m.astype(np.float32),
        K=K,
        T_world_sensor=frame.camera.T_world_camera.as_matrix(),
    )
    n_valid = int(np.count_nonzero(frame.depth_m > 0))
    print(
        f"wrote {args.output}: RGB-D frame {k.width}x{k.height} of {site.scene.name!r} "
        f"({n_valid} pixels with depth; rgb, depth [m], K, T_world_sensor)"
    )
    if args.cloud is not None:
        mask = None
        if args.hue is not None:  # the colour filter of `teletwin perceive`, at its limits
            opts = BallPipelineOptions()
            mask = hue_mask(
                frame.rgb,
                hue_deg=(args.hue[0], args.hue[1]),
                min_saturation=opts.min_saturation,
                lightness=opts.lightness,
            )
        cloud = depth_to_cloud(frame.depth_m, k, mask=mask)
        write_cloud(args.cloud, cloud.points)
        which = "all" if args.hue is None else f"hue {args.hue[0]:g}–{args.hue[1]:g}°"
        print(f"wrote {args.cloud}: {len(cloud.points)} points ({which}), sensor frame, metres")
    return 0


def _info(args: argparse.Namespace) -> int:
    site = _site(args.world, 0)
    try:
        _print_info(site)
    finally:
        site.close()
    return 0


def _print_info(site) -> None:
    from teletwin.sim import site_inventory

    inv = site_inventory(site)
    print(f"site {site.scene.name!r}: {len(inv.bodies)} bodies, {len(inv.joints)} joints, "
          f"{len(inv.actuators)} actuators, timestep {inv.timestep_s * 1e3:g} ms")  # fmt: skip
    print(f"bodies ({len(inv.bodies)}, besides the world):")
    for b in inv.bodies:
        x, y, z = b.p_world
        print(f"  {b.name:<26} mass {b.mass_kg:7.3f} kg  at [{x:+.3f} {y:+.3f} {z:+.3f}] m")
    print(f"joints ({len(inv.joints)}):")
    for j in inv.joints:
        value = {"hinge": f"{np.degrees(j.value or 0.0):+.1f}°",
                 "slide": f"{(j.value or 0.0) * 1e3:+.1f} mm",
                 "free": "6 DoF", "ball": "3 DoF"}[j.kind]  # fmt: skip
        print(f"  {j.name:<26} {j.kind:<6} {value}")
    print(f"actuators ({len(inv.actuators)}):")
    for a in inv.actuators:
        print(f"  {a}")
    print("cameras:")
    for name, cam in sorted(site.compiled.cameras.items()):
        k = cam.intrinsics
        print(f"  {name:<8} {k.width}x{k.height} f {k.fx:g} px at "
              f"{np.round(cam.position_world, 3).tolist()} m")  # fmt: skip
    obs = site.observe()
    print("sensors:")
    print(f"  arm joints q [rad]    {np.round(obs.q_rad, 3).tolist()}")
    print(f"  TCP [m]               {np.round(obs.T_world_tcp.translation(), 3).tolist()}")
    print(f"  wrist F/T [N, N·m]    {np.round(obs.wrist_wrench_ft, 2).tolist()}")
    print(f"  finger pads [N]       {np.round(obs.finger_force_n, 2).tolist()}")
    print(f"  gripper opening [m]   {obs.gripper_opening_m:.3f}")
    t = obs.task
    for name, a in t.lever_angle_rad.items():
        print(f"  lever {name}: {np.degrees(a):.1f}° shut={t.lever_shut[name]}")
    for name, dpt in t.button_depth_m.items():
        print(f"  button {name}: {dpt * 1e3:.1f} mm pressed={t.button_pressed[name]}")
    for name, on in t.fan_on.items():
        print(f"  fan {name}: on={on}")
    print("  RGB-D: " + ("camera 'rgbd'" if "rgbd" in site.camera_names else "none in this world"))


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add ``site render``, ``capture``, ``info`` and ``serve`` to the ``teletwin`` parser."""
    p = sub.add_parser("site", help="render, capture and inspect the simulated remote site")
    s = p.add_subparsers(dest="site_cmd", required=True, metavar="SITE_COMMAND")
    r = s.add_parser("render", help="render one camera of the site to an image file")
    r.add_argument("world", help=_WORLD_HELP)
    r.add_argument("--camera", choices=["left", "right", "rgbd"], default="left", help="camera")
    r.add_argument(
        "--smoke",
        type=smoke_beta,
        default=None,
        metavar="BETA",
        help=f"smoke density β, 1/m, 0 to {SMOKE_BETA_MAX_PER_M:g} (default: the world's, none)",
    )
    r.add_argument("--depth", action="store_true", help="write the depth image (colour-mapped)")
    r.add_argument("--seed", type=seed, default=0, help=SEED_HELP)
    r.add_argument(
        "-o",
        "--output",
        type=output_file(suffixes=_IMAGE_SUFFIXES),
        required=True,
        metavar="FILE.png",
        help="image to write (.png, .jpg); a missing folder is created",
    )
    r.set_defaults(func=_render)

    c = s.add_parser(
        "capture",
        help="write the depth sensor's RGB-D frame (for perceive) and its cloud (for fit)",
    )
    c.add_argument("world", help=_WORLD_HELP + " (with an RGB-D sensor, e.g. space-ball)")
    c.add_argument(
        "-o",
        "--output",
        type=output_file(suffixes=(".npz",)),
        required=True,
        metavar="FRAME.npz",
        help="frame file to write: rgb, depth [m], K, T_world_sensor; a missing folder is created",
    )
    c.add_argument(
        "--cloud",
        type=output_file(suffixes=_CLOUD_SUFFIXES),
        default=None,
        metavar="CLOUD.pcd",
        help="also write the frame's point cloud, sensor frame, metres (.pcd, .ply, .xyz, "
        ".npy; default: no cloud)",
    )
    c.add_argument(
        "--hue",
        type=_hue,
        nargs=2,
        default=None,
        metavar=("LO", "HI"),
        help="keep only the cloud's pixels of this HSL hue, degrees, as `perceive` selects them "
        "(LO > HI wraps through 0; 340 20 is the red ball; default: every pixel with depth)",
    )
    c.add_argument("--seed", type=seed, default=0, help=SEED_HELP)
    c.set_defaults(func=_capture)

    i = s.add_parser("info", help="print the site's bodies, joints, cameras and sensors")
    i.add_argument("world", help=_WORLD_HELP)
    i.set_defaults(func=_info)

    serve_cmd.register(s)


def run(argv: Sequence[str]) -> int:
    """Parse ``argv`` (after ``teletwin``) with only the site commands, and run it."""
    parser = ArgumentParser(prog="teletwin")
    register(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(list(argv))
    return int(args.func(args))
