"""``teletwin clicks`` (simulated operator clicks) and ``teletwin calibrate``."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from teletwin.calibrate import (
    MAX_STARTS,
    PRIOR_LIMIT_SIGMA,
    CalibrationResult,
    calibrate,
    load_correspondences,
    save_correspondences,
    simulate_clicks,
)
from teletwin.cli.argtypes import SEED_HELP, bounded, output_dir, output_file, seed
from teletwin.errors import CalibrationError
from teletwin.scene import load_scene, load_world, save_scene

__all__ = ["EXIT_NOT_TRUSTED", "format_report", "register"]

# Exit codes of ``teletwin calibrate``: 0 trusted, 2 bad input (every command), 3 the solve
# ran but its result is not trusted (not converged, a parameter outside its prior or not
# determined by the points, or the points do not fit); then --out is written only with
# --force.
EXIT_NOT_TRUSTED = 3
SIGMA_PX_RANGE = (0.001, 100.0)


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
    for why in result.problems:
        lines.append(f"NOT TRUSTED: {why}")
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
    # No progress lines: the solve takes a fraction of a second, and stderr is kept for the
    # one line that says why the input or the result is refused.
    result = calibrate(
        scene, corr.points, estimate, starts=args.starts, rng=np.random.default_rng(args.seed)
    )
    print(json.dumps(result.to_json(), indent=2) if args.json else format_report(result))
    out: Path | None = args.out
    if out is not None and (result.trusted or args.force):
        save_scene(result.apply(scene), out / "scene.yaml")
        (out / "calibration.json").write_text(json.dumps(result.to_json(), indent=2) + "\n")
        if not args.json:
            print(f"updated scene → {out / 'scene.yaml'} (report: {out / 'calibration.json'})")
    if result.trusted:
        return 0
    n = len(result.problems)
    what = f"calibration not trusted ({n} problem{'s' * (n > 1)}: {result.problems[0]}"
    what += "; see the report)" if n > 1 else ")"
    if args.out is None:
        tail = ""
    elif args.force:
        tail = f"; written to {args.out} anyway (--force)"
    else:
        tail = f"; nothing written to {args.out} (--force writes it anyway)"
    print(f"teletwin: error: {what}{tail}", file=sys.stderr)
    return EXIT_NOT_TRUSTED


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    c = sub.add_parser("clicks", help="simulate operator clicks on a world's true image positions")
    c.add_argument("world", help="world file, or a built-in scene name for its default world")
    c.add_argument("--cameras", default="left,right", help="comma-separated camera names")
    c.add_argument("--features", default="*", help="feature name glob, e.g. 'lever.*'")
    c.add_argument(
        "--sigma-px",
        type=bounded(
            float,
            expected="a number of pixels",
            name="--sigma-px",
            low=SIGMA_PX_RANGE[0],
            high=SIGMA_PX_RANGE[1],
            unit=" px",
        ),
        default=0.5,
        help=f"click scatter and the sigma written for each point, {SIGMA_PX_RANGE[0]:g} to "
        f"{SIGMA_PX_RANGE[1]:g} px (default %(default)s)",
    )
    c.add_argument("--estimate", default="", help="parameters to record in the file (default none)")
    c.add_argument("--seed", type=seed, default=0, help=SEED_HELP)
    c.add_argument(
        "-o",
        "--output",
        type=output_file(suffixes=(".json",)),
        required=True,
        help="correspondences JSON to write; a missing folder is created",
    )
    c.set_defaults(func=_clicks)

    k = sub.add_parser("calibrate", help="estimate scene parameters from clicked points")
    k.add_argument("scene", help="built-in scene name or scene YAML (the model to correct)")
    k.add_argument("correspondences", help="correspondences JSON")
    k.add_argument(
        "--estimate",
        default="",
        help="comma-separated parameter names (default: the file's 'estimate' list)",
    )
    k.add_argument(
        "--starts",
        type=bounded(int, expected="a whole number", name="--starts", low=1, high=MAX_STARTS),
        default=8,
        help=f"number of LM starts: the nominal values and draws from the prior, 1 to "
        f"{MAX_STARTS} (default %(default)s)",
    )
    k.add_argument("--seed", type=seed, default=0, help=SEED_HELP)
    k.add_argument(
        "--out",
        type=output_dir,
        help="folder for scene.yaml and calibration.json, created if missing (default: none)",
    )
    k.add_argument(
        "--force",
        action="store_true",
        help="write --out even when the result is not trusted (an estimate more than "
        f"{PRIOR_LIMIT_SIGMA:g} prior sigma from nominal, a parameter the points cannot "
        f"determine, no convergence); the exit code stays {EXIT_NOT_TRUSTED}",
    )
    k.add_argument("--json", action="store_true", help="print JSON instead of a table")
    k.set_defaults(func=_calibrate)
