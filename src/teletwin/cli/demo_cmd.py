"""``teletwin demo``: the main job on the embedded default."""

from __future__ import annotations

import argparse
import datetime as dt
import json
import time

import numpy as np

from teletwin.cli.progress import Progress
from teletwin.missions import run_lever_calibration
from teletwin.report import new_run_dir
from teletwin.scene import load_world

__all__ = ["register"]


def _demo(args: argparse.Namespace) -> int:
    progress = Progress(2, quiet=args.json)
    rng = np.random.default_rng(args.seed)
    out = new_run_dir(args.out, now=dt.datetime.now())
    t0 = time.perf_counter()
    with progress.step(f"loading world {args.world}"):
        world = load_world(args.world)
    with progress.step("smoke-lever calibration: simulated clicks on both cameras, LM solve"):
        metrics = run_lever_calibration(world, rng=rng, out_dir=out)
    metrics["wall_s"] = time.perf_counter() - t0
    (out / "metrics.json").write_text(json.dumps({"smoke-lever": metrics}, indent=2) + "\n")
    if args.json:
        print(json.dumps({"run": str(out), "smoke-lever": metrics}, indent=2))
        return 0 if metrics["converged"] else 1
    b, a = metrics["error_before"], metrics["error_after"]
    print(f"\nsmoke-lever calibration ({metrics['points']} clicked points, 2 cameras)")
    print(f"{'':>14} {'along LOS':>11} {'across':>9} {'yaw':>8} {'RMS':>9}")
    print(
        f"{'before':>14} {b['along_mm']:>8.1f} mm {b['across_mm']:>6.1f} mm "
        f"{b['yaw_deg']:>+6.2f}° {metrics['rms_px_before']:>6.2f} px"
    )
    print(
        f"{'after':>14} {a['along_mm']:>8.1f} mm {a['across_mm']:>6.1f} mm "
        f"{a['yaw_deg']:>+6.2f}° {metrics['rms_px_after']:>6.2f} px"
    )
    print(
        f"\nrun folder: {out}/ (calibration.json, overlay_before.png, overlay_after.png, "
        "metrics.json)"
    )
    return 0 if metrics["converged"] else 1


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    d = sub.add_parser("demo", help="run the main job on the embedded default")
    d.add_argument("--world", default="smoke-lever", help="world file or built-in scene name")
    d.add_argument("--seed", type=int, default=0)
    d.add_argument("--out", default="", help="run folder (default runs/<timestamp>)")
    d.add_argument("--json", action="store_true", help="print metrics as JSON")
    d.set_defaults(func=_demo)
