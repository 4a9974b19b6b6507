"""The ``teletwin`` command: argument parsing only; the work lives in the library.

A command's module (and what it imports: MuJoCo, OpenCV, matplotlib, viser …) is imported
only when that command runs or its ``--help`` is asked for; ``teletwin --help`` lists the
commands from :data:`COMMANDS` alone.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Iterable, Sequence

from teletwin import __version__
from teletwin.cli.argtypes import ArgumentParser
from teletwin.errors import TeletwinError

__all__ = ["COMMANDS", "EXIT_BROKEN_PIPE", "build_parser", "main"]

# command: (module that registers it, its one-line help as that module registers it)
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("teletwin.cli.demo_cmd", "run the missions end to end on the embedded default"),
    "scene": ("teletwin.cli.scene_cmd", "validate and inspect scene files"),
    "clicks": (
        "teletwin.cli.calibrate_cmd",
        "simulate operator clicks on a world's true image positions",
    ),
    "calibrate": (
        "teletwin.cli.calibrate_cmd",
        "estimate scene parameters from clicked points and/or camera images",
    ),
    "site": ("teletwin.cli.site", "render, capture and inspect the simulated remote site"),
    "fit": (
        "teletwin.cli.fit",
        "fit a sphere, plane or cylinder to a cloud file (PCD, PLY, XYZ, NPY)",
    ),
    "perceive": (
        "teletwin.cli.perceive",
        "find the ball in an RGB-D frame file (.npz with rgb, depth, K)",
    ),
    "console": ("teletwin.cli.console_cmd", "operate the simulated site from the browser"),
    "replay": ("teletwin.cli.replay_cmd", "rebuild metrics.json and report.html from a recording"),
    "keys": ("teletwin.cli.keys_cmd", "write the CA, certificates and passwords of a deployment"),
}

# What a shell reports for a process killed by SIGPIPE (128 + 13), as `yes | head -1` does.
EXIT_BROKEN_PIPE = 141


def build_parser(commands: Iterable[str] | None = None) -> argparse.ArgumentParser:
    """The ``teletwin`` parser.

    Args:
        commands: the commands whose options are registered (their modules imported); the
            others are listed by name and help only. ``None``: all of them.
    """
    wanted = set(COMMANDS) if commands is None else set(commands)
    modules = {COMMANDS[c][0] for c in wanted if c in COMMANDS}
    parser = ArgumentParser(
        prog="teletwin",
        description="Teleoperate a remote robot through a calibrated virtual twin of its site.",
    )
    parser.add_argument("--version", action="version", version=f"teletwin {__version__}")
    sub = parser.add_subparsers(
        dest="command", required=True, metavar="COMMAND", parser_class=ArgumentParser
    )
    for name, (module, help_text) in COMMANDS.items():
        if module in modules:
            modules.discard(module)
            importlib.import_module(module).register(sub)
        elif name not in sub.choices:
            sub.add_parser(name, help=help_text, add_help=False)
    return parser


def _command_in(argv: Sequence[str]) -> list[str]:
    """The command named in ``argv`` (the first word that is not an option), if any."""
    words = [a for a in argv if not a.startswith("-")]
    return words[:1]


def _run(argv: list[str]) -> int:
    args = build_parser(_command_in(argv)).parse_args(argv)
    if not hasattr(args, "func"):  # only if the command was not the first word; parse fully
        args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except TeletwinError as exc:
        print(f"teletwin: error: {exc}", file=sys.stderr)
        return 2


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``teletwin ARGV``; the exit code (2: a clean error, 130: Ctrl-C, 141: broken pipe)."""
    try:
        try:
            return _run(list(sys.argv[1:] if argv is None else argv))
        finally:  # also after --help's SystemExit: a reader that went away shows here
            sys.stdout.flush()
    except BrokenPipeError:
        # The reader (`| head -1`) stopped reading: stop quietly, as Unix tools do. Point
        # stdout at /dev/null so the interpreter's own flush at exit cannot fail again.
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        except (OSError, ValueError):  # stdout without a descriptor (captured in a test)
            pass
        return EXIT_BROKEN_PIPE
    except KeyboardInterrupt:
        print("teletwin: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
