"""``teletwin replay FILE.mcap --out DIR``: a run folder rebuilt from a recording alone."""

from __future__ import annotations

import argparse
import datetime as dt
import sys
from pathlib import Path

from teletwin.cli.argtypes import output_dir

__all__ = ["register"]


def _replay(args: argparse.Namespace) -> int:
    from teletwin.missions import replay_run
    from teletwin.report import new_run_dir

    out = new_run_dir(args.out, now=dt.datetime.now())
    got = replay_run(args.recording, out)
    if got.complete:
        print(f"{got.mission}: replayed the whole recording ({got.end_s:.1f} s of session)")
    else:
        reach = "nothing" if got.end_s is None else f"up to {got.end_s:.3f} s of session"
        print(
            f"{got.mission}: the recording is cut short ({got.problem}); replayed {reach}",
            file=sys.stderr,
        )
    if got.metrics:
        print(f"success: {bool(got.metrics.get('success'))}")
    print(
        f"run folder: {out}/  (metrics.json, report.html"
        + (", " + ", ".join(p.name for p in got.figures) if got.figures else "")
        + ")"
    )
    return 0 if got.complete else 1


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    r = sub.add_parser(
        "replay",
        help="rebuild metrics.json and report.html from a recording",
        description="Rebuild a mission's metrics.json, its time-series figures and "
        "report.html from its recording (RUN/<mission>/session.mcap) alone; the metrics equal "
        "the live run's. A recording cut short replays as far as it goes (exit status 1).",
    )
    r.add_argument("recording", type=Path, metavar="FILE.mcap", help="the session recording")
    r.add_argument(
        "--out",
        type=output_dir,
        default=None,
        metavar="DIR",
        help="run folder, created if missing (default: runs/<timestamp>)",
    )
    r.set_defaults(func=_replay)
