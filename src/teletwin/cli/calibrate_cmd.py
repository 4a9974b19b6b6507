"""``teletwin clicks`` (simulated operator clicks) and ``teletwin calibrate``.

``teletwin calibrate SCENE [CLICKS.json] --images left=L.png,right=R.png --auto
edges|markers|both --estimate NAMES``: calibration from camera images alone (issue 13);
clicked points, when given, join the same problem with their own sigma.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from teletwin.calibrate import (
    MAX_STARTS,
    PRIOR_LIMIT_SIGMA,
    CalibrationResult,
    Correspondence,
    Correspondences,
    calibrate,
    calibrate_edges,
    load_correspondences,
    marker_correspondences,
    next_best_point,
    save_correspondences,
    simulate_clicks,
)
from teletwin.cli.argtypes import SEED_HELP, bounded, output_dir, output_file, seed
from teletwin.errors import CalibrationError
from teletwin.scene import Scene, load_scene, load_world, save_scene

if TYPE_CHECKING:  # the renderer (OpenCV) loads when a calibration runs, not for --help
    pass

__all__ = ["EXIT_NOT_TRUSTED", "format_report", "register"]

# Exit codes of ``teletwin calibrate``: 0 trusted, 2 bad input (every command), 3 the solve
# ran but its result is not trusted (not converged, a parameter outside its prior or not
# determined by the points, or the points do not fit); then --out is written only with
# --force.
EXIT_NOT_TRUSTED = 3
SIGMA_PX_RANGE = (0.001, 100.0)
AUTO_CHOICES = ("edges", "markers", "both")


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
    if result.solver.startswith("edges:"):
        lines.append(result.solver)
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


def parse_images(text: str, scene: Scene) -> dict[str, np.ndarray]:
    """``left=L.png,right=R.png`` → camera → (H, W, 3) RGB uint8, checked against the scene.

    Raises:
        CalibrationError: a malformed item, an unknown or repeated camera, an unreadable
            file, or an image whose size is not the camera's.
    """
    import cv2  # at run time: `teletwin --help` does not load OpenCV

    out: dict[str, np.ndarray] = {}
    for item in (t.strip() for t in text.split(",")):
        if not item:
            continue
        cam, sep, path = item.partition("=")
        cam, path = cam.strip(), path.strip()
        if not sep or not cam or not path:
            raise CalibrationError(
                f"--images: {item!r} is not CAMERA=FILE (e.g. left=L.png,right=R.png)"
            )
        if cam not in scene.cameras:
            raise CalibrationError(
                f"--images: unknown camera {cam!r}; cameras of {scene.name!r}: "
                f"{sorted(scene.cameras)}"
            )
        if cam in out:
            raise CalibrationError(f"--images: camera {cam!r} given twice")
        bgr = cv2.imread(path, cv2.IMREAD_COLOR)
        if bgr is None:
            raise CalibrationError(f"--images: {path}: not a readable image file")
        intr = scene.cameras[cam].intrinsics
        if bgr.shape[:2] != (intr.height, intr.width):
            raise CalibrationError(
                f"--images: {path} is {bgr.shape[1]}x{bgr.shape[0]}, camera {cam!r} is "
                f"{intr.width}x{intr.height} (its intrinsics in the scene)"
            )
        out[cam] = np.ascontiguousarray(bgr[..., ::-1])
    if not out:
        raise CalibrationError("--images: no images given (e.g. left=L.png,right=R.png)")
    return out


def solve_auto(
    scene: Scene,
    images: dict[str, np.ndarray],
    estimate: Sequence[str],
    *,
    auto: str,
    clicks: Sequence[Correspondence] = (),
    starts: int = 8,
    seed: int = 0,
) -> tuple[CalibrationResult, tuple[Correspondence, ...]]:
    """Calibrate from images (edges, markers or both) and clicks; the points used too."""
    points = list(clicks)
    if auto in ("markers", "both"):
        for cam, img in images.items():
            points += marker_correspondences(img, cam, scene).points
        if auto == "markers" and len(points) == len(clicks):
            raise CalibrationError(
                f"--auto markers: no marker of {scene.name!r} found in the images of "
                f"{sorted(images)}"
            )
    if auto in ("edges", "both"):
        from teletwin.render import visible_edge_samples  # OpenCV: not for --help

        result = calibrate_edges(
            scene, images, estimate, sampler=visible_edge_samples, points=points
        )
    else:
        result = calibrate(scene, points, estimate, starts=starts, rng=np.random.default_rng(seed))
    return result, tuple(points)


def _calibrate(args: argparse.Namespace) -> int:
    scene = load_scene(args.scene)
    if args.correspondences is None and args.auto is None:
        raise CalibrationError(
            "give a correspondences file (clicked points), or --images with --auto "
            "edges|markers|both"
        )
    if (args.auto is None) != (args.images is None):
        raise CalibrationError("--auto and --images go together (--images left=L.png --auto edges)")
    corr = (
        load_correspondences(args.correspondences)
        if args.correspondences is not None
        else Correspondences(())
    )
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
    if args.auto is None:
        result = calibrate(
            scene, corr.points, estimate, starts=args.starts, rng=np.random.default_rng(args.seed)
        )
    else:
        images = parse_images(args.images, scene)
        result, used = solve_auto(
            scene, images, estimate, auto=args.auto, clicks=corr.points, starts=args.starts,
            seed=args.seed,
        )  # fmt: skip
        corr = Correspondences(used, tuple(estimate))
    print(json.dumps(result.to_json(), indent=2) if args.json else format_report(result))
    if not args.json:
        # Issue 13: where one more point would most reduce the largest sigma (an edges-only
        # fit has no points: its covariance is the images' information).
        best = next_best_point(scene, corr.points, result)
        if best is not None:
            print(best.text())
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

    k = sub.add_parser(
        "calibrate", help="estimate scene parameters from clicked points and/or camera images"
    )
    k.add_argument("scene", help="built-in scene name or scene YAML (the model to correct)")
    k.add_argument(
        "correspondences",
        nargs="?",
        help="correspondences JSON (clicked points); optional with --auto",
    )
    k.add_argument(
        "--images",
        help="camera images, CAMERA=FILE comma-separated (left=L.png,right=R.png); the "
        "scene's intrinsics of those cameras must match them (default: none, clicks only)",
    )
    k.add_argument(
        "--auto",
        choices=AUTO_CHOICES,
        help="match the images automatically: the model's visible edges, the scene's "
        "fiducial markers, or both (with --images; default: no automatic matching)",
    )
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
