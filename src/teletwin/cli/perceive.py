"""``teletwin perceive FRAME.npz``: run the RGB-D ball pipeline on one frame file.

The ``.npz`` holds ``rgb`` (H×W×3 uint8), ``depth`` (H×W float32 metres, 0 = invalid) and
``K`` (3×3 intrinsics), optionally ``T_world_sensor`` (4×4) for the ball in the world frame.
Prints what was found and the time each stage took.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from teletwin.cli.argtypes import SEED_HELP, seed
from teletwin.errors import PerceptionError

if TYPE_CHECKING:
    import numpy as np

    from teletwin.camera import Intrinsics
    from teletwin.geometry import SE3

__all__ = ["load_frame", "main", "register", "run"]


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``perceive`` command to the ``teletwin`` sub-parsers."""
    p = subparsers.add_parser(
        "perceive",
        help="find the ball in an RGB-D frame file (.npz with rgb, depth, K)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("frame", help=".npz with rgb (H×W×3 uint8), depth (H×W m), K (3×3)")
    p.add_argument(
        "--hue",
        type=float,
        nargs=2,
        default=(340.0, 20.0),
        metavar=("LO", "HI"),
        help="hue range in degrees; LO > HI wraps through 0 (default 340 20)",
    )
    p.add_argument("--seed", type=seed, default=0, metavar="N", help=SEED_HELP)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=handle)


def load_frame(path: str | Path) -> tuple[np.ndarray, np.ndarray, Intrinsics, SE3 | None]:
    """(rgb, depth, intrinsics, T_world_sensor or None) from a frame file.

    Raises:
        PerceptionError: the file is missing, not an npz, or a key is absent or malformed.
    """
    import zipfile

    import numpy as np

    from teletwin.camera import Intrinsics
    from teletwin.geometry import SE3

    p = Path(path)
    valid = "valid: np.savez(path, rgb=…, depth=…, K=…)"
    if p.is_file() and p.stat().st_size == 0:
        raise PerceptionError(f"{p}: is empty (0 bytes); {valid}")
    head = _head(p) if p.is_file() else b""
    if head and not head.startswith(_NUMPY_MAGIC):
        # np.load takes anything else for a pickle and advises loading it unsafely.
        raise PerceptionError(
            f"{p}: cannot read as .npz: it is neither a zip archive (np.savez) nor a .npy "
            f"array; {valid}"
        )
    try:
        loaded = np.load(p, allow_pickle=False)
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        what = exc.strerror if isinstance(exc, OSError) and exc.strerror else exc
        raise PerceptionError(f"{p}: cannot read as .npz: {what}; {valid}") from exc
    if not isinstance(loaded, np.lib.npyio.NpzFile):
        raise PerceptionError(f"{p}: is a single .npy array, not an .npz archive; {valid}")
    try:
        with loaded as z:
            arrays = {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as exc:
        raise PerceptionError(f"{p}: a member of the .npz cannot be read: {exc}; {valid}") from exc
    for key in ("rgb", "depth", "K"):
        if key not in arrays:
            raise PerceptionError(f"{p}: missing array {key!r}; has {sorted(arrays)}")
    rgb, depth, K = arrays["rgb"], arrays["depth"], arrays["K"]
    if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.size == 0:
        raise PerceptionError(f"{p}: rgb must be H×W×3 uint8, got {rgb.dtype} {rgb.shape}")
    if depth.ndim != 2 or depth.shape != rgb.shape[:2] or not _is_real(depth):
        raise PerceptionError(
            f"{p}: depth must be H×W real numbers like rgb {rgb.shape[:2]}, got "
            f"{depth.dtype} {depth.shape}"
        )
    if K.shape != (3, 3) or not _is_real(K) or not np.all(np.isfinite(K)):
        raise PerceptionError(f"{p}: K must be a finite 3×3 real matrix, got {K.dtype} {K.shape}")
    K = np.asarray(K, dtype=np.float64)
    h, w = depth.shape
    intr = Intrinsics(float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]), w, h)
    T = None
    if "T_world_sensor" in arrays:
        M = arrays["T_world_sensor"]
        if M.shape != (4, 4) or not _is_real(M):
            raise PerceptionError(
                f"{p}: T_world_sensor must be a 4×4 real matrix, got {M.dtype} {M.shape}"
            )
        T = SE3.from_matrix(np.asarray(M, dtype=np.float64))
    return rgb, depth.astype(np.float32), intr, T


# How np.load tells its files apart: a zip archive (np.savez; PK\5\6 is an empty one) or
# a .npy array; it reads anything else as a pickle.
_NUMPY_MAGIC = (b"PK\x03\x04", b"PK\x05\x06", b"\x93NUMPY")


def _head(path: Path) -> bytes:
    """The first bytes of ``path`` (b"" if it cannot be read: np.load then says why)."""
    try:
        with path.open("rb") as f:
            return f.read(6)
    except OSError:
        return b""


def _is_real(a: np.ndarray) -> bool:
    """Integer or floating point (not bool, complex, strings or objects)."""
    return a.dtype.kind in "iuf"


def handle(args: argparse.Namespace) -> int:
    """Run ``teletwin perceive`` on parsed arguments; returns the exit code (1: no ball)."""
    import numpy as np

    from teletwin.perception import BallPipelineOptions, perceive_ball

    rgb, depth, intr, T = load_frame(args.frame)
    opts = BallPipelineOptions(hue_deg=(float(args.hue[0]), float(args.hue[1])))
    if not (0 <= opts.hue_deg[0] <= 360 and 0 <= opts.hue_deg[1] <= 360):
        raise PerceptionError(f"--hue must be two angles in [0, 360] degrees, got {args.hue}")
    res = perceive_ball(
        rgb, depth, intr, rng=np.random.default_rng(args.seed), options=opts, T_world_sensor=T
    )
    if args.json:
        print(json.dumps(res.to_dict()))
    else:
        print(
            f"{args.frame}: {res.n_selected} points of hue {opts.hue_deg[0]:g}–"
            f"{opts.hue_deg[1]:g}°, {res.n_kept} after radius outlier removal"
        )
        if res.fit is None:
            print(f"  no ball: {res.failure}")
        else:
            f = res.fit
            c = " ".join(f"{v:+.4f}" for v in f.center_m)
            print(
                f"  sphere (sensor frame): center {c} m, radius {f.radius_m * 1e3:.2f} "
                f"± {f.radius_sigma_m * 1e3:.2f} mm, {f.n_inliers} inliers"
            )
            if res.ball is not None:
                cw = " ".join(f"{v:+.4f}" for v in res.ball.center_world_m)
                print(f"  ball (world frame): center {cw} m")
        print("  timings: " + ", ".join(f"{k} {v * 1e3:.2f} ms" for k, v in res.timings_s.items()))
    return 0 if res.fit is not None else 1


def run(argv: Sequence[str]) -> int:
    """``teletwin perceive`` as a function of its argument list (for tests and scripts)."""
    from teletwin.cli.main import main as teletwin_main  # main imports this module

    return teletwin_main(["perceive", *argv])


main = run
