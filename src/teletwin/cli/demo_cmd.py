"""``teletwin demo``: the main job — both missions on the embedded default."""

from __future__ import annotations

import argparse
import datetime as dt
import json
import sys

from teletwin.cli.argtypes import bounded
from teletwin.cli.progress import Progress
from teletwin.errors import MissionError
from teletwin.missions.common import MissionSettings
from teletwin.missions.runner import MISSIONS, run_missions
from teletwin.report import new_run_dir

__all__ = ["register"]


_float = bounded(float, expected="a number")


def _summary(name: str, m: dict) -> str:
    ok = "SUCCESS" if m.get("success") else "FAILED"
    if name == "smoke-lever":
        a = m.get("calibration_error_after", {})
        text = (
            f"lever {m.get('lever_angle_deg', float('nan')):.0f}°, fan "
            f"{'on' if m.get('fan_on') else 'off'}; lever error after calibration "
            f"{a.get('along_mm', float('nan')):.1f} mm along / "
            f"{a.get('across_mm', float('nan')):.1f} mm across the line of sight"
        )
    else:
        fc = m.get("force", {})
        text = (
            f"ball r {m.get('ball_radius_mm', float('nan')):.2f} mm, lifted "
            f"{m.get('ball_lift_mm', float('nan')):.0f} mm for {m.get('ball_held_s', 0):.1f} s; "
            f"force error {fc.get('error_max_pct_fs', float('nan')):.1f} % F.S.; phantom "
            f"{m.get('phantom_free_motion_rms_mm', float('nan')):.1f} mm RMS"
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


def _demo(args: argparse.Namespace) -> int:
    names = sorted(MISSIONS) if args.mission == "all" else [args.mission]
    names = sorted(names, key=lambda n: n != "smoke-lever")
    settings = MissionSettings(
        seed=args.seed,
        delay_s=args.delay,
        smoke_beta_per_m=args.smoke,
        mode=args.mode,
        calibrate=not args.no_calibration,
    )
    if args.trials < 1:
        raise MissionError(f"--trials must be ≥ 1, got {args.trials}")
    out = new_run_dir(args.out or None, now=dt.datetime.now())
    progress = Progress(len(names) * args.trials, quiet=args.json)

    class _Say:
        def __init__(self) -> None:
            self._ctx = None

        def __call__(self, text: str) -> None:
            if text.startswith("  "):
                progress.note(text.strip())
                return
            if self._ctx is not None:
                self._ctx.__exit__(None, None, None)
            self._ctx = progress.step(text)
            self._ctx.__enter__()

        def close(self) -> None:
            if self._ctx is not None:
                self._ctx.__exit__(None, None, None)
                self._ctx = None

    say = _Say()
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
    d = sub.add_parser("demo", help="run the missions end to end on the embedded default")
    d.add_argument("--mission", choices=[*sorted(MISSIONS), "all"], default="all")
    d.add_argument("--seed", type=int, default=0)
    d.add_argument(
        "--delay",
        type=_float,
        default=None,
        help="one-way delay τ in s (default: 0.1 smoke-lever, 3 space-ball)",
    )
    d.add_argument(
        "--smoke",
        type=_float,
        default=None,
        help="smoke density β in 1/m once it rises (default: thick, 5)",
    )
    d.add_argument(
        "--mode",
        choices=["stream", "rehearse"],
        default="stream",
        help="stream commands as the hand moves, or rehearse in the twin first",
    )
    d.add_argument(
        "--no-calibration",
        action="store_true",
        help="skip the calibration step (shows why it matters)",
    )
    d.add_argument("--trials", type=int, default=1, help="run this many seeds per mission")
    d.add_argument("--out", default="", help="run folder (default runs/<timestamp>)")
    d.add_argument("--json", action="store_true", help="print a JSON summary")
    d.set_defaults(func=_demo)
