"""``teletwin site render WORLD …`` and ``teletwin site info WORLD``: look at the simulated site.

WORLD is a world file, or a built-in scene name for its default world.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from teletwin.clock import SimClock
from teletwin.errors import RenderError, SimError
from teletwin.scene import load_world

__all__ = ["register", "run"]

_SETTLE_S = 0.2  # let free bodies come to rest before the picture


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
    if args.camera not in site.camera_names:
        raise SimError(f"camera {args.camera!r} is not in this world; cameras: {site.camera_names}")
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
        raise RenderError(f"could not write {out}; use a .png path in an existing folder")
    what = "depth" if args.depth else "image"
    print(
        f"wrote {out}: {args.camera} {what} of {site.scene.name!r}, "
        f"smoke β={site.smoke_beta_per_m:g}/m"
    )
    site.close()
    return 0


def _info(args: argparse.Namespace) -> int:
    from teletwin.sim._mj import mujoco

    site = _site(args.world, 0)
    m = site.model
    print(f"site {site.scene.name!r}: {m.nbody} bodies, {m.njnt} joints, {m.nu} actuators, "
          f"timestep {m.opt.timestep * 1e3:g} ms")  # fmt: skip
    print("bodies:")
    for i in range(1, m.nbody):
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, i)
        x, y, z = site.data.xpos[i]
        print(f"  {name:<26} mass {m.body_mass[i]:7.3f} kg  at [{x:+.3f} {y:+.3f} {z:+.3f}] m")
    print("cameras:")
    for name, cam in sorted(site.compiled.cameras.items()):
        k = cam.intrinsics
        print(f"  {name:<8} {k.width}x{k.height} f {k.fx:g} px at "
              f"{np.round(cam.position_world, 3).tolist()} m")  # fmt: skip
    obs = site.observe()
    print("sensors:")
    print(f"  joints q [rad]        {np.round(obs.q_rad, 3).tolist()}")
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
    site.close()
    return 0


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add ``site render`` and ``site info`` to the ``teletwin`` parser."""
    p = sub.add_parser("site", help="render and inspect the simulated remote site")
    s = p.add_subparsers(dest="site_cmd", required=True)
    r = s.add_parser("render", help="render one camera of the site to a PNG")
    r.add_argument("world", help="world file, or built-in scene name for its default world")
    r.add_argument("--camera", choices=["left", "right", "rgbd"], default="left")
    r.add_argument("--smoke", type=float, default=None, metavar="BETA", help="density, 1/m")
    r.add_argument("--depth", action="store_true", help="write the depth image (colour-mapped)")
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("-o", "--output", required=True, metavar="FILE.png")
    r.set_defaults(func=_render)
    i = s.add_parser("info", help="print the site's bodies, cameras and sensors")
    i.add_argument("world", help="world file, or built-in scene name for its default world")
    i.set_defaults(func=_info)


def run(argv: Sequence[str]) -> int:
    """Parse ``argv`` (after ``teletwin``) with only the site commands, and run it."""
    parser = argparse.ArgumentParser(prog="teletwin")
    register(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(list(argv))
    return int(args.func(args))
