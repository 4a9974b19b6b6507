"""Replay: a run folder (metrics.json, figures, report.html) rebuilt from a recording alone.

The recording of a mission (:mod:`teletwin.missions.recording`) holds what the mission
computed before its final section (calibration and perception results and their
evaluation against the ground truth, the settings) and every value its final section reads
(the ground-truth and master-log series, the site events, the end-of-run snapshot). The
final section is computed again from those with the functions the live run used
(:mod:`teletwin.missions.metrics`), so the metrics equal the live run's; the time-series
figures are drawn again from the series. Figures drawn from camera images and scenes
(smoke-lever's overlays, space-ball's cloud) are not rebuilt.

A recording cut short (the process killed, the disk full) replays as far as it goes: the
outcome says up to which time the file could be read and why it stops, and the report
shows what could be computed.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from teletwin.errors import RecordError
from teletwin.missions.metrics import smoke_lever_final, space_ball_figures, space_ball_final
from teletwin.missions.recording import load_run
from teletwin.missions.registry import get_mission
from teletwin.missions.runner import _json_default, _rows
from teletwin.report import Figure, Section, write_report

__all__ = ["ReplayOutcome", "replay_run"]

_REBUILT = {"space-ball": ("phantom_ghost.png", "force.png"), "smoke-lever": ()}


@dataclass(frozen=True)
class ReplayOutcome:
    """What a replay rebuilt.

    Attributes:
        mission: the recorded mission.
        metrics: the mission's metrics as far as the recording allows ({} without results).
        complete: the recording was whole and the run's end was in it.
        end_s: the last recorded time, s (session clock), or None.
        problem: why the recording stops early, or None.
        figures: the figure files rebuilt.
    """

    mission: str
    metrics: dict[str, Any]
    complete: bool
    end_s: float | None
    problem: str | None
    figures: tuple[Path, ...]


def replay_run(path: str | Path, out_dir: Path) -> ReplayOutcome:
    """Rebuild ``out_dir``'s metrics.json, figures and report.html from the recording.

    Raises:
        RecordError: not a recording of a mission run.
    """
    loaded = load_run(path)
    name = loaded.mission
    get_mission(name)  # a recording of a mission this version knows
    rec = loaded.recording
    metrics: dict[str, Any] = dict(loaded.results or {})
    figures: list[Path] = []
    fig_dir = out_dir / name
    fig_dir.mkdir(parents=True, exist_ok=True)
    if loaded.run is not None:
        if name == "smoke-lever":
            metrics.update(smoke_lever_final(loaded.run))
        elif name == "space-ball":
            final, series = space_ball_final(loaded.run)
            metrics.update(final)
            delay_s = float(loaded.settings["session"]["delay_s"])
            space_ball_figures(loaded.run, series, fig_dir, delay_s=delay_s)
        else:
            raise RecordError(f"{path}: no replay for mission {name!r}")
        figures = [fig_dir / f for f in _REBUILT.get(name, ()) if (fig_dir / f).is_file()]
    if metrics:
        metrics["seed"] = loaded.settings["seed"]
    complete = rec.complete and loaded.run is not None
    problem = rec.problem
    if problem is None and loaded.run is None:
        problem = "the recording ends before the mission's end was recorded"
    all_metrics = {name: metrics} if metrics else {}
    (out_dir / "metrics.json").write_text(
        json.dumps(all_metrics, indent=2, default=_json_default) + "\n"
    )
    reach = "nothing" if rec.end_s is None else f"{rec.end_s:.3f} s of the session"
    intro = (
        f"Replayed from {path} alone: {'the whole recording' if complete else reach}. "
        "The final metrics are computed again from the recorded series."
    )
    if not complete:
        intro += f" The recording is cut short: {problem}."
    rows = _rows(name, metrics) if loaded.run is not None else []
    counts = ", ".join(f"{t} {n}" for t, n in sorted(rec.counts.items()))
    rows.append(("recorded messages", counts or "none"))
    captions = dict(get_mission(name).figures)
    section = Section(
        name,
        bool(metrics.get("success")) if loaded.run is not None else None,
        "" if loaded.run is not None else "the run's end is not in the recording",
        rows,
        [Figure(p, captions.get(p.name, p.name)) for p in figures],
    )
    write_report(
        out_dir / "report.html",
        title=f"teletwin replay: {name}",
        intro=intro,
        sections=[section],
        metrics=json.loads(json.dumps(all_metrics, default=_json_default)),
    )
    end_s = rec.end_s if rec.end_s is None or math.isfinite(rec.end_s) else None
    return ReplayOutcome(name, metrics, complete, end_s, problem, tuple(figures))
