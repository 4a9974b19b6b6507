"""Issue 12, session recordings: what recording costs the 1 kHz loop, how big the files are,
how fast a replay rebuilds the report.

* step — two space-ball sessions side by side in one process (seed 0, the same grasp plan),
  one taped at the default rates (:class:`teletwin.missions.recording.SessionRecording`),
  one not; their steps are run in alternating blocks of 100 so that both see the same
  machine. Per step: the master's part (from the start of ``MasterStation.tick`` to the end
  of the taps, the recording's when taped, less the referee's truth sample between them;
  timed alike on both), in wall time and in this thread's CPU time (what other processes
  do not add to), and the whole ``Session.step`` (site physics, link, master, tap). p50 /
  p90 / p99 / p99.9 / max of each, and the ratio on / off. Goal: master p99 on ≤ 1.1 × off,
  and no periodic stall: the taped max in the untaped max's range. Then the tap's own CPU
  time per step in a taped session alone (the loop's thread), and the CPU time of the
  recorder's thread, which builds and writes the messages (``Recorder.build_in_background``).
* size — each mission run as the demo runs it (seed 0, its default delay), recorded; the
  file's size per minute of session (simulated time) and per minute of wall time.
* console — a console session per mission (``ConsoleSession`` on an injected wall clock,
  recorded as ``teletwin console`` records it: default rates, the left camera streamed at
  10 Hz, the target moved every 2 s), ``CONSOLE_S`` of session time; the file's size per
  minute of session.
* replay — ``teletwin replay`` of each recording (metrics, figures, report) timed against
  the live run's wall time; the metrics are checked equal.

Timing: ``time.perf_counter_ns``; the 2 cores here are shared, so rerun on a quiet machine
for absolute numbers (the ratios are measured in one run, side by side).
"""

from __future__ import annotations

import json
import os
import platform
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from teletwin.master import ball_grasp_plan
from teletwin.missions import MissionSettings, Session, SessionConfig, get_mission, replay_run
from teletwin.missions.recording import SessionRecording
from teletwin.record import Recorder
from teletwin.scene import load_world

RESULTS = Path(__file__).parent / "results" / "recording.json"
BLOCK = 100
STEPS = 12_000  # per session: 12 s of session time
WARMUP = 1_000
PACED_BLOCK = 1_000  # paced: 1 s a block, so that one side's recorder thread hardly reaches
# into the other's block


def _timed_session(path: Path | None) -> Session:
    """A space-ball session whose master part is timed per step, alike taped or not: from
    the start of ``MasterStation.tick`` to the end of the taps (the recording's, when
    taped, then the timer's own), less the referee's truth sample taken between them.
    ``session._bench_last`` holds the last step's wall and CPU (this thread's) ns."""
    session = Session(load_world("space-ball"), seed=0, config=SessionConfig(delay_s=0.1))
    tick, truth = session.station.tick, session._record_truth
    tape = None
    if path is not None:
        tape = SessionRecording(Recorder.open(path), mission="space-ball", settings={"bench": True})
        session.taps.append(tape)
    last = {"t0": 0, "c0": 0, "truth": 0, "truth_cpu": 0, "master": 0, "master_cpu": 0}
    wall, cpu = time.perf_counter_ns, time.thread_time_ns

    def timed_tick() -> None:
        last["truth"] = last["truth_cpu"] = 0
        last["t0"], last["c0"] = wall(), cpu()
        tick()

    def timed_truth() -> None:
        t0, c0 = wall(), cpu()
        truth()
        last["truth"], last["truth_cpu"] = wall() - t0, cpu() - c0

    def end(_s: Session) -> None:
        t1, c1 = wall(), cpu()
        last["master"] = t1 - last["t0"] - last["truth"]
        last["master_cpu"] = c1 - last["c0"] - last["truth_cpu"]

    session.station.tick = timed_tick  # type: ignore[method-assign]
    session._record_truth = timed_truth  # type: ignore[method-assign]
    session.taps.append(end)
    session._bench_last = last  # type: ignore[attr-defined]
    session._bench_tape = tape  # type: ignore[attr-defined]
    return session


def _stats(ns: list[int]) -> dict[str, float]:
    us = np.asarray(ns) / 1e3
    q = np.percentile(us, [50, 90, 99, 99.9])
    return {
        "p50_us": round(float(q[0]), 1),
        "p90_us": round(float(q[1]), 1),
        "p99_us": round(float(q[2]), 1),
        "p99.9_us": round(float(q[3]), 1),
        "max_us": round(float(us.max()), 1),
    }


def _on_off(on: list[int], off: list[int]) -> dict[str, Any]:
    a, b = _stats(on), _stats(off)
    return {
        "on": a,
        "off": b,
        "p99_ratio": round(a["p99_us"] / b["p99_us"], 3),
        "p50_ratio": round(a["p50_us"] / b["p50_us"], 3),
    }


def bench_step() -> dict[str, Any]:
    keys = ("master", "master_cpu", "step")
    times = {side: {k: [] for k in keys} for side in ("on", "off")}
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        on, off = _timed_session(Path(tmp) / "on.mcap"), _timed_session(None)
        for s in (on, off):
            s.perform(ball_grasp_plan(s.twin.scene, start=s.current_target()))
        for k in range(0, STEPS + WARMUP, BLOCK):
            for s, side in ((on, "on"), (off, "off")):
                last = s._bench_last  # type: ignore[attr-defined]
                got = times[side]
                for j in range(BLOCK):
                    t0 = time.perf_counter_ns()
                    s.step()
                    dt = time.perf_counter_ns() - t0
                    if k + j >= WARMUP:
                        got["step"].append(dt)
                        got["master"].append(last["master"])
                        got["master_cpu"].append(last["master_cpu"])
        on._bench_tape.close()  # type: ignore[attr-defined]
        size = (Path(tmp) / "on.mcap").stat().st_size
        for s in (on, off):
            s.close()
    load_after = os.getloadavg()
    out: dict[str, Any] = {
        "steps": STEPS,
        "block": BLOCK,
        "file_bytes": size,
        "load_average_1min": [round(load_before[0], 2), round(load_after[0], 2)],
    }
    for part in keys:
        out[part] = _on_off(times["on"][part], times["off"][part])
    out["tap"] = bench_tap()
    return out


def bench_step_paced() -> dict[str, Any]:
    """The step part as a real-time loop runs it: each step due 1 ms after the last on the
    wall clock, the loop sleeping until then (as ``RemoteSession``, the served site and the
    console do), so the recorder's thread works in the sleeps. Blocks of ``PACED_BLOCK``
    steps alternate between the two sessions; per step the master's part as in
    :func:`bench_step` and the wake's lateness (the step's start − when it was due)."""
    keys = ("master", "master_cpu", "late")
    times = {side: {k: [] for k in keys} for side in ("on", "off")}
    load_before = os.getloadavg()
    period_ns = 1_000_000
    with tempfile.TemporaryDirectory() as tmp:
        on, off = _timed_session(Path(tmp) / "on.mcap"), _timed_session(None)
        for s in (on, off):
            s.perform(ball_grasp_plan(s.twin.scene, start=s.current_target()))
        due = time.perf_counter_ns() + period_ns
        for k in range(0, STEPS + WARMUP, PACED_BLOCK):
            for s, side in ((on, "on"), (off, "off")):
                last = s._bench_last  # type: ignore[attr-defined]
                got = times[side]
                for j in range(PACED_BLOCK):
                    lag_s = (due - time.perf_counter_ns()) / 1e9
                    if lag_s > 0:
                        time.sleep(lag_s)
                    t0 = time.perf_counter_ns()
                    s.step()
                    if k + j >= WARMUP:
                        got["late"].append(t0 - due)
                        got["master"].append(last["master"])
                        got["master_cpu"].append(last["master_cpu"])
                    due = max(due + period_ns, time.perf_counter_ns())  # no catching up
        on._bench_tape.close()  # type: ignore[attr-defined]
        for s in (on, off):
            s.close()
    load_after = os.getloadavg()
    out: dict[str, Any] = {
        "steps": STEPS,
        "block": PACED_BLOCK,
        "period_s": period_ns / 1e9,
        "load_average_1min": [round(load_before[0], 2), round(load_after[0], 2)],
    }
    for part in keys:
        out[part] = _on_off(times["on"][part], times["off"][part])
    return out


def bench_tap() -> dict[str, Any]:
    """The tap's own work per step (CPU time of this thread), one taped session alone."""
    with tempfile.TemporaryDirectory() as tmp:
        session = Session(load_world("space-ball"), seed=0, config=SessionConfig(delay_s=0.1))
        path = Path(tmp) / "tap.mcap"
        rec = Recorder.open(path)
        tape = SessionRecording(rec, mission="space-ball", settings={"bench": True})
        cpu, ns = time.thread_time_ns, []

        def timed(s: Session) -> None:
            c0 = cpu()
            tape(s)
            ns.append(cpu() - c0)

        session.taps.append(timed)
        session.perform(ball_grasp_plan(session.twin.scene, start=session.current_target()))
        t0 = time.perf_counter()
        for _ in range(STEPS // 2 + WARMUP):
            session.step()
        wall_s = time.perf_counter() - t0
        (thread,) = [t for t in threading.enumerate() if t.name == f"teletwin-record {path}"]
        assert thread.ident is not None
        thread_cpu_s = time.clock_gettime(time.pthread_getcpuclockid(thread.ident))
        tape.close()
        session.close()
    us = np.asarray(ns[WARMUP:]) / 1e3
    return {
        "cpu": _stats(ns[WARMUP:]),
        "steps": int(us.size),
        "steps_over_10us": round(float(np.mean(us > 10.0)), 4),
        "steps_over_100us": round(float(np.mean(us > 100.0)), 4),
        "cpu_ms_per_session_s": round(float(us.sum() / 1e3 / (us.size * 1e-3)), 2),
        "recorder_thread_cpu_ms_per_session_s": round(
            thread_cpu_s * 1e3 / ((STEPS // 2 + WARMUP) * 1e-3), 2
        ),
        "session_s_per_wall_s": round((STEPS // 2 + WARMUP) * 1e-3 / wall_s, 2),
    }


def bench_missions() -> dict[str, Any]:
    out: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in ("smoke-lever", "space-ball"):
            run_dir = Path(tmp) / name
            run_dir.mkdir()
            settings = MissionSettings(seed=0, out_dir=run_dir, record=True)
            live = get_mission(name).run(load_world(name), settings)
            live["seed"] = 0
            path = run_dir / "session.mcap"
            size = path.stat().st_size
            t0 = time.perf_counter()
            got = replay_run(path, Path(tmp) / f"{name}-replay")
            replay_s = time.perf_counter() - t0
            same = json.dumps(got.metrics, sort_keys=True, default=str) == json.dumps(
                live, sort_keys=True, default=str
            )
            out[name] = {
                "sim_s": round(live["sim_s"], 2),
                "live_wall_s": round(live["wall_s"], 2),
                "file_mb": round(size / 1e6, 3),
                "mb_per_session_min": round(size / 1e6 / (live["sim_s"] / 60), 2),
                "mb_per_wall_min": round(size / 1e6 / (live["wall_s"] / 60), 2),
                "replay_s": round(replay_s, 2),
                "replay_over_live": round(replay_s / live["wall_s"], 3),
                "metrics_equal": same,
            }
    return out


CONSOLE_S = 30.0


def bench_console() -> dict[str, Any]:
    from teletwin.clock import SimClock
    from teletwin.console import ConsoleConfig, ConsoleSession

    out: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in ("smoke-lever", "space-ball"):
            path = Path(tmp) / f"{name}.mcap"
            wall = SimClock(100.0)
            cs = ConsoleSession(ConsoleConfig(mission=name, record_path=path), wall=wall)
            cs.start(threaded=False)
            home = cs.snapshot().target_m
            t0 = time.perf_counter()
            for k in range(round(CONSOLE_S / 0.005)):
                wall.advance(0.005)
                cs.advance()
                if k % 400 == 0:  # every 2 s a new target, 3 cm about home
                    d = 0.03 * np.array([np.cos(k), np.sin(k), 0.0])
                    cs.command_target(home + d)
            sim_s = cs.session.now_s
            cs.stop()
            wall_s = time.perf_counter() - t0
            size = path.stat().st_size
            out[name] = {
                "sim_s": round(sim_s, 2),
                "wall_s": round(wall_s, 1),
                "file_mb": round(size / 1e6, 3),
                "mb_per_session_min": round(size / 1e6 / (sim_s / 60), 2),
            }
    return out


def main(
    parts: tuple[str, ...] = ("step", "step_paced", "missions", "console"),
) -> dict[str, Any]:
    """Run ``parts`` (all by default); parts not run keep their previous results."""
    runs = {
        "step": bench_step,
        "step_paced": bench_step_paced,
        "missions": bench_missions,
        "console": bench_console,
    }
    res: dict[str, Any] = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
    res["machine"] = f"{platform.machine()} {platform.python_version()}"
    for part in parts:
        res[part] = runs[part]()
    RESULTS.parent.mkdir(exist_ok=True)
    RESULTS.write_text(json.dumps(res, indent=2) + "\n")
    print(json.dumps(res, indent=2))
    return res


if __name__ == "__main__":
    import sys

    main(tuple(sys.argv[1:]) or ("step", "step_paced", "missions", "console"))
