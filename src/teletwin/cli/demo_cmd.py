"""``teletwin demo``: the main job — both missions on the embedded default."""

from __future__ import annotations

import argparse
import datetime as dt
import json
import math
import sys
import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any, TextIO

from teletwin.cli.argtypes import bounded, output_dir, seed
from teletwin.cli.link_args import add_emulation, add_identity, emulation, site_endpoint
from teletwin.errors import MissionError
from teletwin.missions import MISSIONS, default_mission_names, get_mission, mission_names

__all__ = ["register"]

_NAN = float("nan")
_delay = bounded(float, expected="seconds", name="delay", low=0.0, high=30.0, unit=" s")
_smoke = bounded(
    float,
    expected="a density per metre",
    name="smoke density",
    low=0.0,
    high=50.0,
    unit=" per metre",
)
_trials = bounded(int, expected="a whole number", name="--trials", low=1, high=1000)
_fox_port = bounded(int, expected="a port number", name="--foxglove", low=1, high=65535)


def _num(v: Any, fmt: str) -> str:
    """``v`` formatted, "nan" for a missing value; never "-0" for a value that rounds to 0."""
    return format(v, "z" + fmt) if isinstance(v, int | float) and math.isfinite(v) else "nan"


def _summary(name: str, m: dict[str, Any]) -> str:
    ok = "SUCCESS" if m.get("success") else "FAILED"
    if name == "smoke-lever":
        a = m.get("calibration_error_after", {})
        error = (
            f"{_num(a.get('along_mm'), '.1f')} mm along / "
            f"{_num(a.get('across_mm'), '.1f')} mm across the line of sight"
        )
        text = (
            f"lever {_num(m.get('lever_angle_deg'), '.0f')}°, fan "
            f"{'on' if m.get('fan_on') else 'off'}; "
            + (
                f"lever error after calibration {error}"
                if m.get("calibrated")
                else f"calibration not trusted, design data kept: lever error {error}"
                if m.get("calibration", {}).get("trusted") is False
                else f"not calibrated: the design data's lever error {error}"
            )
        )
    elif name == "unknown-object":
        rec, mv = m.get("reconstruction", {}), m.get("moved_object") or {}
        text = (
            f"{m.get('object')} reconstructed to {_num(rec.get('mean_mm'), '.2f')} mm mean "
            f"({_num(rec.get('p95_mm'), '.2f')} p95), lifted {_num(m.get('lift_mm'), '.0f')} mm "
            f"for {_num(m.get('held_s', 0), '.1f')} s; moved {mv.get('name')} seen in frame "
            f"{mv.get('detected_in_frame')}, twin off by {_num(mv.get('pose_error_mm'), '.1f')} mm"
        )
    else:
        fc = m.get("force", {})
        text = (
            f"ball r {_num(m.get('ball_radius_mm'), '.2f')} mm, lifted "
            f"{_num(m.get('ball_lift_mm'), '.0f')} mm for "
            f"{_num(m.get('ball_held_s', 0), '.1f')} s; "
            f"force error {_num(fc.get('error_max_pct_fs'), '.1f')} % F.S.; phantom "
            f"{_num(m.get('phantom_free_motion_rms_mm'), '.1f')} mm RMS"
        )
    if m.get("failure"):
        text += f" — {m['failure']}"
    line = f"{name:<12} {ok:<8} {text}"
    tr = m.get("trials")
    if tr:
        line += f"\n{'':<12} {tr['trials']} seeds: {100 * tr['success_rate']:.0f} % success"
        if tr["failed_seeds"]:
            line += f" (failed seeds {tr['failed_seeds']})"
    return line


class _Say:
    """Prints the runner's progress on stderr: a numbered line per mission run, a line per
    stage saying when it began (wall time since the run's start), and the run's total on a
    line of its own — so no time can be read as one stage's duration.

    Args:
        total: number of mission runs.
        stream: where to print (stderr).
        quiet: print nothing (``--json``).
        timer: wall time in seconds (tests inject one).
    """

    def __init__(
        self,
        total: int,
        *,
        stream: TextIO,
        quiet: bool = False,
        timer: Callable[[], float] = time.perf_counter,
    ) -> None:
        self._total = total
        self._done = 0
        self._stream = stream
        self._quiet = quiet
        self._timer = timer
        self._t0: float | None = None

    def _print(self, text: str) -> None:
        if not self._quiet:
            print(text, file=self._stream, flush=True)

    def __call__(self, text: str) -> None:
        if text.startswith("  "):  # a stage of the current run
            at = 0.0 if self._t0 is None else self._timer() - self._t0
            self._print(f"      at {at:5.1f} s  {text.strip()}")
            return
        self.close()
        self._done += 1
        self._print(f"[{self._done}/{self._total}] {text}")
        self._t0 = self._timer()

    def close(self) -> None:
        """End the current run's lines with its total wall time."""
        if self._t0 is not None:
            self._print(f"      done after {self._timer() - self._t0:.1f} s")
            self._t0 = None


def _demo(args: argparse.Namespace) -> int:
    from teletwin.missions import MissionSettings, RemoteSite, run_missions
    from teletwin.report import new_run_dir

    if args.mission is None:
        names = list(default_mission_names())
    elif args.mission == "all":
        names = list(mission_names())
    else:
        names = [get_mission(args.mission).name]
    settings = MissionSettings(
        seed=args.seed,
        delay_s=args.delay,
        smoke_beta_per_m=args.smoke,
        mode=args.mode,
        calibrate=not args.no_calibration,
        live_update=not args.no_update,
        calibration=args.calibration,
        record=not args.no_record,
        foxglove_port=args.foxglove,
    )
    if args.site is not None:
        if len(names) != 1:
            raise MissionError(
                "with --site, give one --mission: the site serves one world "
                f"(choose from {', '.join(mission_names())})"
            )
        delay_s = args.delay if args.delay is not None else get_mission(names[0]).defaults.delay_s
        emulate = emulation(args, delay_s=delay_s)
        settings = replace(
            settings,
            delay_s=emulate.delay_s if emulate is not None else 0.0,
            site=RemoteSite(
                endpoint=args.site,
                site_id=args.site_id,
                auth_file=args.auth,
                tls_dir=args.tls,
                emulate=emulate,
            ),
        )
    out = new_run_dir(args.out, now=dt.datetime.now())
    say = _Say(len(names) * args.trials, stream=sys.stderr, quiet=args.json)
    try:
        metrics = run_missions(names, settings, out_dir=out, trials=args.trials, progress=say)
    finally:
        say.close()
    ok = all(bool(m.get("success")) for m in metrics.values())
    if args.json:
        print(json.dumps({"run": str(out), "success": ok, "missions": list(metrics)}, indent=2))
    else:
        print()
        for name, m in metrics.items():
            print(_summary(name, m))
        print(f"\nrun folder: {out}/  (metrics.json, report.html, figures per mission)")
    if not ok:
        print("teletwin: a mission failed; see metrics.json", file=sys.stderr)
    return 0 if ok else 1


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    d = sub.add_parser(
        "demo",
        help="run the missions end to end on the embedded default",
        description="Run the built-in missions on the simulated site with a scripted "
        "operator; write metrics.json, figures and report.html into a run folder. "
        + " ".join(f"{m.name}: {m.summary}." for m in MISSIONS.values()),
    )
    delays = ", ".join(f"{m.defaults.delay_s:g} {m.name}" for m in MISSIONS.values())
    lever = get_mission("smoke-lever").defaults.smoke_beta_per_m
    d.add_argument(
        "--mission",
        choices=[*mission_names(), "all"],
        default=None,
        help="which mission to run, or all in this order (default: "
        f"{' then '.join(default_mission_names())})",
    )
    d.add_argument(
        "--seed",
        type=seed,
        default=0,
        help="random seed of the first run, 0 to 2³²−1 "
        "(default 0); with --trials N, seeds SEED … SEED+N−1",
    )
    d.add_argument(
        "--delay",
        type=_delay,
        default=None,
        metavar="S",
        help=f"one-way delay τ in s, 0 to 30 (default: the mission's, {delays})",
    )
    d.add_argument(
        "--smoke",
        type=_smoke,
        default=None,
        metavar="BETA",
        help=f"smoke density β in 1/m once it rises, 0 to 50 (default: thick, {lever:g})",
    )
    d.add_argument(
        "--mode",
        choices=["stream", "rehearse"],
        default="stream",
        help="stream commands as the hand moves, or rehearse in the twin first (default: stream)",
    )
    d.add_argument(
        "--calibration",
        choices=["clicks", "edges", "markers"],
        default="edges",
        help="smoke-lever: find the lever in the last clear frames by the operator's clicks, "
        "the model's edges, or fiducial markers (markers runs on the built-in world "
        "smoke-lever-markers, the same site with markers on it; default: edges)",
    )
    d.add_argument(
        "--no-calibration",
        action="store_true",
        help="skip the calibration step: the twin keeps the design data (shows why it matters)",
    )
    d.add_argument(
        "--no-update",
        action="store_true",
        help="unknown-object: compare later frames with the twin but never apply them (no "
        "re-posing of a moved object, no refined mesh; shows why live updating matters)",
    )
    d.add_argument(
        "--trials",
        type=_trials,
        default=1,
        metavar="N",
        help="run N seeds per mission, 1 to 1000 (default 1)",
    )
    d.add_argument(
        "--out",
        type=output_dir,
        default=None,
        metavar="DIR",
        help="run folder, created if missing (default: runs/<timestamp>)",
    )
    d.add_argument(
        "--no-record",
        action="store_true",
        help="do not record the sessions (default: each mission's first run to "
        "RUN/<mission>/session.mcap; teletwin replay rebuilds the report from it)",
    )
    d.add_argument(
        "--foxglove",
        type=_fox_port,
        nargs="?",
        const=8765,
        default=None,
        metavar="PORT",
        help="serve the session live to the Foxglove app on 127.0.0.1:PORT (default 8765); "
        "open it there with Open connection → Foxglove WebSocket",
    )
    d.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    r = d.add_argument_group(
        "a site on another machine (`teletwin site serve`): the mission runs in real time"
    )
    r.add_argument(
        "--site",
        type=site_endpoint,
        default=None,
        metavar="ENDPOINT",
        help="the site's endpoint, e.g. tcp/127.0.0.1:7447 (default: the embedded site)",
    )
    add_identity(r, side="master")
    add_emulation(d, delay_default="the mission's τ or --delay; 0 adds none")
    d.set_defaults(func=_demo)
