"""Issue 5, the missions end to end: success rates and accuracy over seeds, demo wall time.

* smoke-lever, 20 seeds with calibration from the model's edges (the default, issue 13) and
  20 with the operator's clicks on the site's MuJoCo images: success rate, the calibrated
  lever's error along and across the line of sight (p95 along for edges: goal ≤ 3 mm);
* smoke-lever, 20 seeds with ``--no-calibration``: success rate (the paper's 4.5 cm error);
* space-ball, 20 seeds in each of ``stream`` and ``rehearse`` at τ = 3 s: success rate, the
  virtual vs measured grasp force error in % of the finger sensor's full scale once contact
  has settled (rule in ``teletwin.missions.space_ball.force_comparison``), the phantom's
  position error during free motion, the ball's radius and centre errors;
* ``teletwin demo`` (both missions, figures, report) wall time on this machine;
* unknown-object (issue 14), 20 seeded worlds (``seed % 3``: mug, bottle, bracket) with live
  updating and 20 with ``--no-update``: success rate, the virtual vs measured grasp force
  error (max over the settled grasp, % of the finger sensor's 20 N) by object kind, the
  width the gripper felt, the reconstruction and the moved box's pose error. Alone:
  ``python -m bench.bench_missions unknown-object`` → ``results/missions_unknown_object.json``.

The master's 1 kHz step timing is ``bench_master``. Seeds change the sensor noise, the link
jitter, the operator's clicks and mis-clicks; the worlds are the built-in defaults.
"""

from __future__ import annotations

import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from teletwin.missions import get_mission, summarise_trials
from teletwin.missions.common import MissionSettings
from teletwin.missions.metrics import json_default
from teletwin.scene import load_world

__all__ = ["main"]

RESULTS = Path(__file__).parent / "results" / "missions.json"
UNKNOWN_RESULTS = Path(__file__).parent / "results" / "missions_unknown_object.json"


def _runs(name: str, settings: MissionSettings, seeds: range) -> list[dict[str, Any]]:
    out = []
    for seed in seeds:
        m = get_mission(name).run(
            load_world(name),
            MissionSettings(
                seed=seed,
                delay_s=settings.delay_s,
                mode=settings.mode,
                calibrate=settings.calibrate,
                calibration=settings.calibration,
            ),
        )
        m["seed"] = seed
        out.append({k: v for k, v in m.items() if k not in ("link", "perception")})
        print(f"  {name} seed {seed}: {'ok' if m.get('success') else 'FAILED'}", flush=True)
    return out


def _unknown_runs(settings: MissionSettings, seeds: range) -> list[dict[str, Any]]:
    mission = get_mission("unknown-object")
    out = []
    for seed in seeds:
        m = mission.run(mission.world(seed), replace(settings, seed=seed))
        m["seed"] = seed
        out.append({k: v for k, v in m.items() if k not in ("link", "perception")})
        f = m.get("force", {}).get("error_max_pct_fs", float("nan"))
        ok = "ok" if m.get("success") else "FAILED"
        kind = m.get("object")
        print(f"  unknown-object seed {seed} ({kind}): {ok}, force {f:.1f} % F.S.", flush=True)
    return out


def _by_kind(runs: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Force error (max over the settled grasp, % F.S.) per object kind: median, max, seeds."""
    kinds: dict[str, list[tuple[int, float]]] = {}
    for r in runs:
        e = r.get("force", {}).get("error_max_pct_fs")
        if isinstance(e, int | float):
            kinds.setdefault(str(r.get("object")), []).append((int(r["seed"]), float(e)))
    out = {}
    for kind, vals in kinds.items():
        errs = [e for _, e in vals]
        out[kind] = {
            "median_pct_fs": statistics.median(errs),
            "max_pct_fs": max(errs),
            "per_seed_pct_fs": dict(vals),
        }
    return out


def _findings(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Change detection's findings per seed: all of the first frame's (the object's parts and
    anything else), and the "unmodelled" ones after the move, when the object is in the twin
    (every one of those is spurious: the floor, the arm, or noise)."""
    first = [len(r.get("changes_first_frame", [])) for r in runs]
    after = [
        sum("unmodelled" in f for f in (r.get("moved_object") or {}).get("findings", []))
        for r in runs
    ]
    return {
        "first_frame_findings_per_seed": first,
        "unmodelled_after_the_move_per_seed": after,
        "unmodelled_after_the_move_total": sum(after),
    }


def unknown_object_main(seeds: int = 20) -> dict[str, Any]:
    """Issue 14's mission over ``seeds`` seeded worlds, with and without live updating."""
    rng = range(seeds)
    groups = {
        "unknown-object": _unknown_runs(MissionSettings(), rng),
        "unknown-object --no-update": _unknown_runs(MissionSettings(live_update=False), rng),
    }
    summary = {k: summarise_trials("unknown-object", v) for k, v in groups.items()}
    live = groups["unknown-object"]
    result = {
        "inputs": {
            "worlds": "unknown_object_world(seed), seeds 0..N-1 (seed % 3: mug, bottle, bracket)",
            "seeds": seeds,
            "delay_s": 3.0,
            "force_full_scale_n": 20.0,
            "settling_rule": "from 1 s after the twin's grasp force first exceeds 0.5 N to the "
            "end of the hold; measured at site time t + tau (space_ball.force_comparison)",
            "machine": platform.platform(),
        },
        "summary": summary,
        "force_by_kind": {k: _by_kind(v) for k, v in groups.items()},
        "findings": {k: _findings(v) for k, v in groups.items()},
        "felt_width_mm": {
            str(r["seed"]): (r.get("felt") or {}).get("width_m") and 1000 * r["felt"]["width_m"]
            for r in live
        },
        "goals": {
            "unknown-object success >= 95 %": summary["unknown-object"]["success_rate"] >= 0.95,
            "force error <= 5 % F.S. (every seed)": all(
                r.get("force", {}).get("error_max_pct_fs", 99) <= 5.0 for r in live
            ),
        },
        "runs": groups,
    }
    UNKNOWN_RESULTS.parent.mkdir(parents=True, exist_ok=True)
    UNKNOWN_RESULTS.write_text(json.dumps(result, indent=2, default=json_default) + "\n")
    for k, s in summary.items():
        print(f"{k:<30} success {100 * s['success_rate']:5.1f} %  failed seeds {s['failed_seeds']}")
    print(json.dumps(result["force_by_kind"], indent=2))
    return result


def _demo_wall_s() -> float:
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        subprocess.run(
            [sys.executable, "-m", "teletwin.cli.main", "demo", "--out", tmp, "--json"],
            check=False,
            capture_output=True,
            env={**os.environ, "MUJOCO_GL": "egl"},
        )
        return time.perf_counter() - t0


def main(seeds: int = 20) -> dict[str, Any]:
    rng = range(seeds)
    groups = {
        "smoke-lever": _runs("smoke-lever", MissionSettings(), rng),  # --calibration edges
        "smoke-lever --calibration clicks": _runs(
            "smoke-lever", MissionSettings(calibration="clicks"), rng
        ),
        "smoke-lever --no-calibration": _runs("smoke-lever", MissionSettings(calibrate=False), rng),
        "space-ball stream": _runs("space-ball", MissionSettings(mode="stream"), rng),
        "space-ball rehearse": _runs("space-ball", MissionSettings(mode="rehearse"), rng),
    }
    summary = {k: summarise_trials(k.split()[0], v) for k, v in groups.items()}
    lever = summary["smoke-lever"].get("lever_error_mm", {})
    within_3mm = sum(r.get("lever_error_mm", 99) <= 3.0 for r in groups["smoke-lever"]) / seeds
    along = sorted(
        r["calibration_error_after"]["along_mm"]
        for r in groups["smoke-lever"]
        if "calibration_error_after" in r
    )
    along_p95 = along[min(len(along) - 1, round(0.95 * (len(along) - 1)))] if along else 99.0
    demo_s = _demo_wall_s()
    sb = [summary["space-ball stream"], summary["space-ball rehearse"]]
    result = {
        "inputs": {
            "worlds": "built-in defaults",
            "seeds": seeds,
            "delay_s": {"smoke-lever": 0.1, "space-ball": 3.0},
            "force_full_scale_n": 20.0,
            "machine": platform.platform(),
        },
        "summary": summary,
        "lever_within_3mm_rate": within_3mm,
        "edges_lever_along_p95_mm": along_p95,
        "demo_wall_s": demo_s,
        "goals": {
            "smoke-lever success >= 95 %": summary["smoke-lever"]["success_rate"] >= 0.95,
            "calibrated lever within 3 mm (median)": lever.get("median", 99) <= 3.0,
            "edges: lever error along p95 <= 3 mm (issue 13)": along_p95 <= 3.0,
            "edges: smoke-lever success >= 99 % (issue 13)": summary["smoke-lever"]["success_rate"]
            >= 0.99,
            "space-ball success >= 95 % (both modes)": all(s["success_rate"] >= 0.95 for s in sb),
            "force error <= 5 % F.S. (p95 over seeds, both modes)": all(
                s.get("force.error_max_pct_fs", {}).get("p95", 99) <= 5.0 for s in sb
            ),
            "phantom free motion <= 2 mm RMS (p95 over seeds)": all(
                s.get("phantom_free_motion_rms_mm", {}).get("p95", 99) <= 2.0 for s in sb
            ),
            "make demo <= 180 s": demo_s <= 180.0,
        },
        "runs": groups,
    }
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(result, indent=2) + "\n")
    for k, s in summary.items():
        print(f"{k:<30} success {100 * s['success_rate']:5.1f} %  failed seeds {s['failed_seeds']}")
    print(json.dumps(result["goals"], indent=2))
    unknown_object_main(seeds)
    return result


if __name__ == "__main__":
    if sys.argv[1:] == ["unknown-object"]:
        unknown_object_main()
    else:
        main()
