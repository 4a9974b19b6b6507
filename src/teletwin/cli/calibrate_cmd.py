"""``teletwin clicks`` (simulated operator clicks) and ``teletwin calibrate``."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from teletwin.calibrate import (
    CalibrationResult,
    calibrate,
    load_correspondences,
    save_correspondences,
    simulate_clicks,
)
from teletwin.cli.progress import Progress
from teletwin.errors import CalibrationError
from teletwin.scene import load_scene, load_world
from teletwin.scene.writer import save_scene

__all__ = ["format_report", "register"]


def format_report(result: CalibrationResult) -> str:
    """The calibration result as a table for people."""
    lines = [
        f"{'parameter':<26} {'nominal':>10} {'estimate':>10} {'± sigma':>9} {'change':>9}",
    ]
    for p in result.parameters:
        k, u = (1000.0, "mm") if p.unit == "m" else (np.degrees(1.0), "deg")
        sig = "unobs." if not np.isfinite(p.sigma) else f"{p.sigma * k:.2f}"
        lines.append(
            f"{p.name:<26} {p.nominal:>10.4f} {p.estimate:>10.4f} {sig:>9} "
            f"{(p.estimate - p.nominal) * k:>+8.2f} {u}"
        )
    lines.append("(nominal and estimate in m or rad; sigma and change in mm or deg)")
    lines.append(
        f"RMS residual: {result.rms_px_before:.2f} px before → {result.rms_px_after:.2f} px after "
        f"({len(result.points) - len(result.outliers)} points; residual scale "
        f"{result.residual_scale:.2f}); converged: {'yes' if result.converged else 'NO'}"
    )
    for i in result.outliers:
        r = result.points[i]
        lines.append(
            f"probable mis-click: points[{i}] {r.camera} {r.feature} at "
            f"[{r.pixel[0]:.1f}, {r.pixel[1]:.1f}] is {r.normalised:.1f} sigma off; left out"
        )
    for u in result.unobservable:
        lines.append(f"unobservable: {u.text}")
    return "\n".join(lines)


def _clicks(args: argparse.Namespace) -> int:
    world = load_world(args.world)
    rng = np.random.default_rng(args.seed)
    corr = simulate_clicks(
        world.true_scene(),
        cameras=[c.strip() for c in args.cameras.split(",") if c.strip()],
        features=args.features,
        sigma_px=args.sigma_px,
        rng=rng,
        estimate=[e for e in (args.estimate or "").split(",") if e],
    )
    save_correspondences(corr, args.output)
    print(f"wrote {len(corr.points)} simulated clicks to {args.output}")
    return 0


def _calibrate(args: argparse.Namespace) -> int:
    progress = Progress(3, quiet=args.json)
    with progress.step("loading scene and correspondences"):
        scene = load_scene(args.scene)
        corr = load_correspondences(args.correspondences)
    estimate = (
        [e.strip() for e in args.estimate.split(",")] if args.estimate else list(corr.estimate)
    )
    if not estimate:
        raise CalibrationError(
            "nothing to estimate: give --estimate a,b,c or an 'estimate' list in the file; "
            f"parameters of this scene include {list(scene.parameters)[:6]}"
        )
    with progress.step(f"solving for {len(estimate)} parameters from {args.starts} starts"):
        result = calibrate(
            scene, corr.points, estimate, starts=args.starts, rng=np.random.default_rng(args.seed)
        )
    with progress.step("writing results"):
        if args.out:
            out = Path(args.out)
            out.mkdir(parents=True, exist_ok=True)
            save_scene(result.apply(scene), out / "scene.yaml")
            (out / "calibration.json").write_text(json.dumps(result.to_json(), indent=2) + "\n")
            progress.note(f"updated scene → {out / 'scene.yaml'}")
    if args.json:
        print(json.dumps(result.to_json(), indent=2))
    else:
        print(format_report(result))
    return 0 if result.converged else 1


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    c = sub.add_parser("clicks", help="simulate operator clicks on a world's true image positions")
    c.add_argument("world", help="world file, or a built-in scene name for its default world")
    c.add_argument("--cameras", default="left,right", help="comma-separated camera names")
    c.add_argument("--features", default="*", help="feature name glob, e.g. 'lever.*'")
    c.add_argument("--sigma-px", type=float, default=0.5, help="click scatter, px")
    c.add_argument("--estimate", default="", help="parameters to record in the file")
    c.add_argument("--seed", type=int, default=0)
    c.add_argument("-o", "--output", required=True, help="correspondences JSON to write")
    c.set_defaults(func=_clicks)

    k = sub.add_parser("calibrate", help="estimate scene parameters from clicked points")
    k.add_argument("scene", help="built-in scene name or scene YAML (the model to correct)")
    k.add_argument("correspondences", help="correspondences JSON")
    k.add_argument("--estimate", default="", help="comma-separated parameter names")
    k.add_argument("--starts", type=int, default=8, help="number of LM starts")
    k.add_argument("--seed", type=int, default=0)
    k.add_argument("--out", default="", help="folder for scene.yaml and calibration.json")
    k.add_argument("--json", action="store_true", help="print JSON instead of a table")
    k.set_defaults(func=_calibrate)
