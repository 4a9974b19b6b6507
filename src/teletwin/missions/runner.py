"""Run the built-in missions, write the run folder: metrics.json, figures, report.html."""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from teletwin.errors import MissionError
from teletwin.missions.common import MissionSettings
from teletwin.missions.metrics import json_default
from teletwin.missions.registry import MISSIONS, get_mission
from teletwin.report import Figure, Section, write_report

__all__ = ["run_missions", "summarise_trials"]


def _rows(name: str, m: dict[str, Any]) -> list[tuple[str, str]]:
    def f(v: Any, fmt: str = ".2f") -> str:
        # "z": a value that rounds to zero prints 0, never -0
        return format(v, "z" + fmt) if isinstance(v, int | float) and math.isfinite(v) else str(v)

    if name == "smoke-lever":
        b, a = m.get("calibration_error_before", {}), m.get("calibration_error_after", {})
        shut_rad = get_mission(name).judge.lever_shut_rad or math.nan
        lever_error = (
            (
                "lever error before → after calibration (along / across LOS)",
                f"{f(b.get('along_mm'), '.1f')} / {f(b.get('across_mm'), '.1f')} mm → "
                f"{f(a.get('along_mm'))} / {f(a.get('across_mm'))} mm",
            )
            if m.get("calibrated")
            else (
                "lever error, not calibrated (along / across LOS)",
                f"{f(a.get('along_mm'), '.1f')} / {f(a.get('across_mm'), '.1f')} mm "
                "(the design data's)",
            )
        )
        rows = [
            (
                "lever angle",
                f"{f(m.get('lever_angle_deg'), '.1f')}° (shut at ≥ {math.degrees(shut_rad):.0f}°)",
            ),
            ("fan on", str(m.get("fan_on"))),
            lever_error,
            (
                "yaw error after calibration" if m.get("calibrated") else "yaw error",
                f"{f(a.get('yaw_deg'))}°",
            ),
            (
                "peak contact force",
                f"{f(m.get('peak_contact_force_n'), '.1f')} N "
                f"(limit {f(m.get('force_limit_n'), '.0f')} N)",
            ),
        ]
        cal = m.get("calibration")
        verdict = _calibration_verdict(m)
        if verdict:
            rows.append(("calibration", verdict))
        if cal:
            rows.append(("clicked points / flagged", f"{cal['points']} / {len(cal['outliers'])}"))
            rows.append(
                ("RMS before → after", f"{f(cal['rms_px_before'])} → {f(cal['rms_px_after'])} px")
            )
    elif name == "unknown-object":
        rec, mv, fc = m.get("reconstruction", {}), m.get("moved_object") or {}, m.get("force", {})
        rows = [
            ("object (referee)", str(m.get("object"))),
            ("lifted / held", f"{f(m.get('lift_mm'), '.1f')} mm / {f(m.get('held_s'), '.1f')} s"),
            (
                "reconstruction vs true mesh (mean / p95)",
                f"{f(rec.get('mean_mm'))} / {f(rec.get('p95_mm'))} mm from "
                f"{rec.get('frames')} frames",
            ),
            (
                f"moved {mv.get('name')}: detected in frame / twin pose error",
                f"{mv.get('detected_in_frame')} / {f(mv.get('pose_error_mm'))} mm, "
                f"{f(mv.get('pose_error_deg'))}° (live update {m.get('live_update')})",
            ),
            (
                "virtual vs measured force (settled)",
                f"{f(fc.get('virtual_mean_n'))} vs {f(fc.get('measured_mean_n'))} N; max error "
                f"{f(fc.get('error_max_pct_fs'))} % F.S.",
            ),
        ]
    else:
        fc = m.get("force", {})
        rows = [
            (
                "ball lifted / held",
                f"{f(m.get('ball_lift_mm'), '.1f')} mm / {f(m.get('ball_held_s'), '.1f')} s",
            ),
            ("fitted radius (true 35.0 mm)", f"{f(m.get('ball_radius_mm'), '.2f')} mm"),
            ("centre error", f"{f(m.get('ball_center_error_mm'))} mm"),
            (
                "virtual vs measured force (settled)",
                f"{f(fc.get('virtual_mean_n'))} vs {f(fc.get('measured_mean_n'))} N; max error "
                f"{f(fc.get('error_max_pct_fs'))} % F.S. ({f(fc.get('full_scale_n'), '.0f')} N)",
            ),
            (
                "phantom error in free motion",
                f"{f(m.get('phantom_free_motion_rms_mm'))} mm RMS "
                f"(raw command {f(m.get('command_free_motion_rms_mm'))} mm)",
            ),
            ("estimated one-way delay", f"{f(m.get('tau_estimated_s'), '.3f')} s"),
        ]
    link = m.get("link")
    if link:
        rows.append(
            (
                "messages dropped",
                f"{sum(link.get('commands_dropped', {}).values())} commands at the site's "
                f"link guard, {sum(link.get('master_dropped', {}).values())} site states "
                "at the master",
            )
        )
    rows.append(
        ("simulated / wall time", f"{f(m.get('sim_s'), '.1f')} s / {f(m.get('wall_s'), '.1f')} s")
    )
    return rows


def _calibration_verdict(m: dict[str, Any]) -> str:
    """What became of smoke-lever's calibration, in words ("" when none was run)."""
    if m.get("calibration_failure"):
        return f"refused, the twin keeps the design data: {m['calibration_failure']}"
    cal = m.get("calibration")
    if not cal:
        return ""
    if m.get("calibrated"):
        return "trusted, applied to the twin"
    problems = "; ".join(cal.get("problems", [])) or "no reason given"
    return f"not trusted, the twin keeps the design data: {problems}"


def summarise_trials(name: str, runs: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Success rate and medians over several seeds."""

    def arr(key: str, sub: str | None = None) -> np.ndarray:
        vals = [r.get(key, {}).get(sub) if sub else r.get(key) for r in runs]
        return np.array([v for v in vals if isinstance(v, int | float)], dtype=float)

    out: dict[str, Any] = {
        "trials": len(runs),
        "success_rate": float(np.mean([bool(r.get("success")) for r in runs])),
        "failed_seeds": [r.get("seed") for r in runs if not r.get("success")],
    }
    keys = (
        [
            ("lever_error_mm", None),
            ("calibration_error_after", "along_mm"),
            ("calibration_error_after", "across_mm"),
            ("lever_angle_deg", None),
        ]
        if name == "smoke-lever"
        else [
            ("reconstruction", "mean_mm"),
            ("reconstruction", "p95_mm"),
            ("moved_object", "pose_error_mm"),
            ("force", "error_max_pct_fs"),
            ("lift_mm", None),
        ]
        if name == "unknown-object"
        else [
            ("ball_radius_error_mm", None),
            ("ball_center_error_mm", None),
            ("force", "error_max_pct_fs"),
            ("phantom_free_motion_rms_mm", None),
            ("ball_lift_mm", None),
        ]
    )
    for key, sub in keys:
        a = arr(key, sub)
        if a.size:
            label = f"{key}.{sub}" if sub else key
            out[label] = {
                "median": float(np.median(a)),
                "p95": float(np.percentile(np.abs(a), 95)),
                "max": float(np.max(np.abs(a))),
            }
    return out


def run_missions(
    names: Sequence[str],
    settings: MissionSettings,
    *,
    out_dir: Path,
    trials: int = 1,
    progress: Callable[[str], Any] | None = None,
) -> dict[str, Any]:
    """Run each mission (``trials`` seeds from ``settings.seed``); write the run folder."""
    unknown = [n for n in names if n not in MISSIONS]
    if unknown:
        raise MissionError(f"unknown mission(s) {unknown}; valid: {', '.join(MISSIONS)}")
    if trials < 1:
        raise MissionError(f"trials must be at least 1, got {trials}")
    say = progress or (lambda _t: None)
    metrics: dict[str, Any] = {}
    sections: list[Section] = []
    for name in names:
        runs = []
        for k in range(trials):
            seed = settings.seed + k
            fig_dir = out_dir / name if k == 0 else None
            if fig_dir is not None:
                fig_dir.mkdir(parents=True, exist_ok=True)
            say(f"{name} (seed {seed}{', with figures' if fig_dir else ''})")
            run_settings = replace(settings, seed=seed, out_dir=fig_dir)
            mission = get_mission(name)
            markers = settings.calibrate and settings.calibration == "markers"
            world = mission.world(seed, markers=markers and mission.markers_world is not None)
            m = mission.run(world, run_settings, step=lambda t: say(f"  {t}"))
            m["seed"] = seed
            runs.append(m)
        entry: dict[str, Any] = dict(runs[0])
        if trials > 1:
            entry["trials"] = summarise_trials(name, runs)
            entry["runs"] = [
                {k: v for k, v in r.items() if k not in ("link", "perception")} for r in runs
            ]
        metrics[name] = entry
        figs = [Figure(out_dir / name / fn, cap) for fn, cap in get_mission(name).figures]
        summary = ""
        if trials > 1:
            summary = f"{trials} seeds: success rate {100 * entry['trials']['success_rate']:.0f} %."
        sections.append(
            Section(name, bool(runs[0].get("success")), summary, _rows(name, runs[0]), figs)
        )
    (out_dir / "metrics.json").write_text(
        json.dumps(metrics, indent=2, default=json_default) + "\n"
    )
    write_report(
        out_dir / "report.html",
        title="teletwin run",
        intro="Both missions of teletwin on the embedded default (MuJoCo site, in-process "
        "delayed link, scripted operator). Success is judged from the site's ground truth.",
        sections=sections,
        metrics=json.loads(json.dumps(metrics, default=json_default)),
    )
    return metrics
