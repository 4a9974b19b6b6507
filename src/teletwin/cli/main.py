"""The ``teletwin`` command: argument parsing only; the work lives in the library."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from teletwin import __version__
from teletwin.cli import calibrate_cmd, console_cmd, demo_cmd, fit, perceive, scene_cmd, site
from teletwin.errors import TeletwinError

__all__ = ["build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="teletwin",
        description="Teleoperate a remote robot through a calibrated virtual twin of its site.",
    )
    parser.add_argument("--version", action="version", version=f"teletwin {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in (demo_cmd, scene_cmd, calibrate_cmd, site, fit, perceive, console_cmd):
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except TeletwinError as exc:
        print(f"teletwin: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
