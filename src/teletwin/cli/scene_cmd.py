"""``teletwin scene check FILE`` and ``teletwin scene show NAME|FILE``."""

from __future__ import annotations

import argparse

import numpy as np

from teletwin.scene import load_scene, visible_features

__all__ = ["register"]


def _check(args: argparse.Namespace) -> int:
    scene = load_scene(args.scene)
    print(f"{scene.source}: scene {scene.name!r} is valid")
    print(
        f"  {len(scene.objects)} objects, {len(scene.parameters)} parameters, "
        f"{len(scene.features())} features, cameras: {', '.join(scene.cameras) or 'none'}"
    )
    for obj in scene.objects.values():
        extra = f" on {obj.parent}{obj.face}" if obj.parent else ""
        print(
            f"  {obj.name:<12} {obj.kind:<8}{extra}  mass {obj.mass_kg:g} kg  "
            f"μ {obj.friction:g}  K {obj.stiffness_n_per_m:g} N/m"
        )
    print("  parameters (nominal ± prior sigma):")
    for p in scene.parameters.values():
        print(f"    {p.name:<28} {p.nominal:+.4f} ± {p.sigma:.4f} {p.unit}")
    return 0


def _show(args: argparse.Namespace) -> int:
    scene = load_scene(args.scene)
    print(f"scene {scene.name!r} ({scene.source})")
    feats = scene.features()
    seen = {c: {f.name for f in visible_features(feats, cam)} for c, cam in scene.cameras.items()}
    print(f"features ({len(feats)}), with the cameras that see them:")
    for name, f in feats.items():
        cams = ",".join(c for c in scene.cameras if name in seen[c]) or "-"
        x, y, z = np.round(f.p_world, 4)
        print(f"  {name:<34} [{x:+.4f} {y:+.4f} {z:+.4f}] m  seen by {cams}")
    print(f"parameters ({len(scene.parameters)}):")
    for p in scene.parameters.values():
        print(f"  {p.name:<28} {p.nominal:+.4f} ± {p.sigma:.4f} {p.unit}")
    for cam in scene.cameras.values():
        i = cam.intrinsics
        print(
            f"camera {cam.name}: {i.width}x{i.height} fx {i.fx:g} fy {i.fy:g} "
            f"cx {i.cx:g} cy {i.cy:g} at {np.round(cam.position_world, 3).tolist()} m"
        )
    return 0


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("scene", help="validate and inspect scene files")
    s = p.add_subparsers(dest="scene_cmd", required=True)
    c = s.add_parser("check", help="validate a scene file; print its objects and parameters")
    c.add_argument("scene", help="built-in scene name or path to a scene YAML")
    c.set_defaults(func=_check)
    v = s.add_parser("show", help="list a scene's features and parameters")
    v.add_argument("scene", help="built-in scene name or path to a scene YAML")
    v.set_defaults(func=_show)
