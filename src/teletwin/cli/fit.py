"""``teletwin fit sphere|plane|cylinder CLOUD``: fit a primitive to a point-cloud file.

The points are taken to be in the sensor's frame with its origin at the PCD ``VIEWPOINT`` (or
``--origin X Y Z``); ``--noise kinect-v1`` (default) selects the ray-aligned, σ_z-weighted
sphere refinement, ``--noise none`` a point-to-surface fit. Cylinder normals come from the
k nearest neighbours (the file is not organised). Rows with NaN or inf (organised
PCD files mark missing pixels that way) are dropped and counted.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence

import numpy as np

from teletwin.camera.kinect import sigma_z_total_m
from teletwin.perception.cloud import Cloud
from teletwin.perception.cloud_io import read_cloud
from teletwin.perception.fit import fit_cylinder, fit_plane, fit_sphere
from teletwin.perception.results import CylinderFit, PlaneFit, SphereFit

__all__ = ["main", "register", "run"]


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``fit`` command to the ``teletwin`` sub-parsers."""
    p = subparsers.add_parser(
        "fit",
        help="fit a sphere, plane or cylinder to a cloud file (PCD, PLY, XYZ, NPY)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("model", choices=["sphere", "plane", "cylinder"], help="primitive to fit")
    p.add_argument("cloud", help="cloud file: .pcd (ascii/binary), .ply, .xyz/.txt, .npy")
    p.add_argument(
        "--threshold",
        type=float,
        default=0.005,
        metavar="M",
        help="RANSAC inlier distance, metres (default 0.005)",
    )
    p.add_argument(
        "--radius-min", type=float, default=0.0, metavar="M", help="sphere/cylinder radius ≥ M"
    )
    p.add_argument(
        "--radius-max",
        type=float,
        default=float("inf"),
        metavar="M",
        help="sphere/cylinder radius ≤ M",
    )
    p.add_argument("--seed", type=int, default=0, metavar="N", help="random seed (default 0)")
    p.add_argument(
        "--origin",
        type=float,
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
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=handle)


def handle(args: argparse.Namespace) -> int:
    """Run ``teletwin fit`` on parsed arguments; returns the exit code."""
    data = read_cloud(args.cloud)
    finite = np.all(np.isfinite(data.points), axis=1)
    pts = data.points[finite]
    origin = np.asarray(args.origin if args.origin is not None else data.viewpoint_m, float)
    rng = np.random.default_rng(args.seed)
    if args.model == "sphere":
        ranges = np.linalg.norm(pts - origin, axis=1) if len(pts) else np.zeros(0)
        cloud = Cloud(points=pts, sigma_z_m=np.maximum(sigma_z_total_m(ranges), 1e-9))
        fit = fit_sphere(
            cloud,
            threshold_m=args.threshold,
            rng=rng,
            radius_min_m=args.radius_min,
            radius_max_m=args.radius_max,
            noise=args.noise,
            origin_m=origin,
        )
    elif args.model == "plane":
        fit = fit_plane(pts, threshold_m=args.threshold, rng=rng, origin_m=origin)
    else:
        fit = fit_cylinder(
            pts,
            threshold_m=args.threshold,
            rng=rng,
            radius_min_m=args.radius_min,
            radius_max_m=args.radius_max,
            origin_m=origin,
        )
    out = fit.to_dict()
    dropped = int(np.count_nonzero(~finite))
    if args.json:
        print(json.dumps(out))
    else:
        print(
            f"{args.cloud}: {out['model']} from {len(pts)} points"
            + (f" ({dropped} rows with NaN/inf dropped)" if dropped else "")
        )
        if isinstance(fit, SphereFit):
            cs = zip(fit.center_m, fit.center_sigma_m, strict=True)
            print("  centre  " + "  ".join(f"{v:+.6f} ± {e:.6f}" for v, e in cs) + " m")
            print(f"  radius  {fit.radius_m:.6f} ± {fit.radius_sigma_m:.6f} m")
        elif isinstance(fit, PlaneFit):
            print("  normal  " + " ".join(f"{v:+.6f}" for v in fit.normal))
            print(f"  d       {fit.d_m:+.6f} m")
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
