"""``teletwin fit sphere|plane|cylinder CLOUD``: fit a primitive to a point-cloud file.

The points are taken to be in the sensor's frame with its origin at the PCD ``VIEWPOINT`` (or
``--origin X Y Z``); ``--noise kinect-v1`` (default) selects the ray-aligned, σ_z-weighted
sphere refinement, ``--noise none`` a point-to-surface fit. Normals stored in the file
(``normal_x normal_y normal_z``, PLY ``nx ny nz``) are used by the cylinder fit and, with
``--normal-distance-weight``, the plane fit; without them the cylinder's normals come from
the k nearest neighbours. Rows with NaN or inf (organised PCD files mark missing pixels that
way) are dropped and counted.

A fit needs support: at least ``--min-support`` times the inliers that the best of its
RANSAC hypotheses would collect by chance from points with no surface (estimated from the
band just beyond the threshold), else "no … found" and exit 2. Clouds larger than
``--max-points`` are fitted on a seeded random subsample of that size; the inliers and the rms
are counted on all points, and the output says so.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

from teletwin.cli.argtypes import SEED_HELP, bounded, seed

__all__ = ["main", "register", "run"]

# Kept equal to teletwin.perception.fit.DEFAULT_MAX_POINTS (tests/cli/test_fit.py checks);
# not imported from there, so that registering the command imports no numerical code.
DEFAULT_MAX_POINTS = 200_000


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``fit`` command to the ``teletwin`` sub-parsers."""
    p = subparsers.add_parser(
        "fit",
        help="fit a sphere, plane or cylinder to a cloud file (PCD, PLY, XYZ, NPY)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    metres = bounded(float, expected="a distance in metres", name="the distance", low=0.0)
    p.add_argument("model", choices=["sphere", "plane", "cylinder"], help="primitive to fit")
    p.add_argument(
        "cloud",
        help=".pcd (ascii, binary, binary_compressed), .ply (ascii, binary little-endian), "
        ".xyz/.txt, .npy",
    )
    p.add_argument(
        "--threshold",
        type=bounded(float, expected="a distance in metres", name="--threshold", low=1e-9),
        default=0.005,
        metavar="M",
        help="RANSAC inlier distance, metres (default 0.005)",
    )
    p.add_argument(
        "--radius-min",
        type=metres,
        default=0.0,
        metavar="M",
        help="sphere/cylinder radius ≥ M, metres (default 0)",
    )
    p.add_argument(
        "--radius-max",
        type=metres,
        default=None,
        metavar="M",
        help="sphere/cylinder radius ≤ M, metres (default: no limit)",
    )
    p.add_argument("--seed", type=seed, default=0, metavar="N", help=SEED_HELP)
    p.add_argument(
        "--origin",
        type=bounded(float, expected="a coordinate in metres"),
        nargs=3,
        metavar=("X", "Y", "Z"),
        help="sensor origin in the cloud's frame (default: PCD VIEWPOINT, else 0)",
    )
    p.add_argument(
        "--noise",
        choices=["kinect-v1", "none"],
        default="kinect-v1",
        help="sphere refinement noise model (default kinect-v1)",
    )
    p.add_argument(
        "--normal-distance-weight",
        type=bounded(float, expected="a weight", name="the weight", low=0.0, high=1.0),
        default=0.0,
        metavar="W",
        help="plane/cylinder: score points by W·angle(rad) + (1−W)·distance, as PCL's "
        "SACSegmentationFromNormals; uses the file's normals, else estimates them (default 0)",
    )
    p.add_argument(
        "--min-support",
        type=bounded(float, expected="a ratio", name="--min-support", low=0.0),
        default=1.5,
        metavar="R",
        help="inliers needed, in multiples of what the best RANSAC hypothesis collects by "
        "chance from points with no surface; 0 accepts any fit (default 1.5)",
    )
    p.add_argument(
        "--max-points",
        type=bounded(int, expected="a whole number", name="--max-points", low=10),
        default=DEFAULT_MAX_POINTS,
        metavar="N",
        help=f"fit larger clouds on a seeded random subsample of N points (default "
        f"{DEFAULT_MAX_POINTS})",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=handle)


def _pm(values, sigmas) -> str:
    return "  ".join(f"{v:+.6f} ± {e:.6f}" for v, e in zip(values, sigmas, strict=True))


def handle(args: argparse.Namespace) -> int:
    """Run ``teletwin fit`` on parsed arguments; returns the exit code."""
    import numpy as np

    from teletwin.camera import sigma_z_total_m
    from teletwin.perception import (
        Cloud,
        CylinderFit,
        PlaneFit,
        SphereFit,
        fit_cylinder,
        fit_plane,
        fit_sphere,
        read_cloud,
    )

    data = read_cloud(args.cloud)
    finite = np.all(np.isfinite(data.points), axis=1)
    pts = data.points[finite]
    normals = None if data.normals is None else data.normals[finite]
    origin = np.asarray(args.origin if args.origin is not None else data.viewpoint_m, float)
    rng = np.random.default_rng(args.seed)
    radius_max = np.inf if args.radius_max is None else args.radius_max
    common = {"threshold_m": args.threshold, "rng": rng, "origin_m": origin,
              "min_support": args.min_support, "max_points": args.max_points}  # fmt: skip
    if args.model == "sphere":
        ranges = np.linalg.norm(pts - origin, axis=1) if len(pts) else np.zeros(0)
        cloud = Cloud(points=pts, sigma_z_m=np.maximum(sigma_z_total_m(ranges), 1e-9))
        fit = fit_sphere(
            cloud,
            radius_min_m=args.radius_min,
            radius_max_m=radius_max,
            noise=args.noise,
            **common,
        )
    elif args.model == "plane":
        fit = fit_plane(
            pts, normals=normals, normal_distance_weight=args.normal_distance_weight, **common
        )
    else:
        fit = fit_cylinder(
            pts,
            radius_min_m=args.radius_min,
            radius_max_m=radius_max,
            normals=normals,
            normal_distance_weight=args.normal_distance_weight,
            **common,
        )
    for w in fit.warnings:
        print(f"teletwin: warning: {args.cloud}: {w}", file=sys.stderr)
    out = fit.to_dict()
    dropped = int(np.count_nonzero(~finite))
    n_fitted = out["points"]["fitted"]  # type: ignore[index]
    if args.json:
        print(json.dumps(out))
        return 0
    print(
        f"{args.cloud}: {fit.model} from {len(pts)} points"
        + (f" ({dropped} rows with NaN/inf dropped)" if dropped else "")
    )
    if n_fitted < len(pts):
        print(
            f"  fitted on {n_fitted} of {len(pts)} points (seeded random subsample, "
            f"--max-points {args.max_points}; σ from those); inliers and rms over all {len(pts)}"
        )
    if isinstance(fit, SphereFit):
        print(f"  center  {_pm(fit.center_m, fit.center_sigma_m)} m")
        print(f"  radius  {fit.radius_m:.6f} ± {fit.radius_sigma_m:.6f} m")
    elif isinstance(fit, PlaneFit):
        print("  normal  " + " ".join(f"{v:+.6f}" for v in fit.normal))
        print(f"  d       {fit.d_m:+.6f} ± {fit.d_sigma_m:.6f} m")
    elif isinstance(fit, CylinderFit):
        print("  axis through " + " ".join(f"{v:+.6f}" for v in fit.axis_point_m) + " m")
        print("  axis along   " + " ".join(f"{v:+.6f}" for v in fit.axis_direction))
        print(f"  radius  {fit.radius_m:.6f} ± {fit.radius_sigma_m:.6f} m")
    print(f"  inliers {fit.n_inliers}, rms {fit.rms_m * 1e3:.3f} mm")
    return 0


def run(argv: Sequence[str]) -> int:
    """``teletwin fit`` as a function of its argument list (for tests and scripts)."""
    from teletwin.cli.main import main as teletwin_main  # main imports this module

    return teletwin_main(["fit", *argv])


main = run
