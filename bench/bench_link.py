"""Issue 11: the link between two OS processes over Zenoh on 127.0.0.1.

* latency — per-message one-way latency, site → master SiteState at 1 kHz and master → site
  Command at 100 Hz at once, between two processes (``bench/link/flow.py``), for raw Zenoh
  pub/sub (the peer: the zenoh Python API, teletwin's Zenoh config and QoS, bytes of the same
  sizes), our :class:`~teletwin.link.ZenohEndpoint` (encode → put → subscriber → decode),
  and :class:`~teletwin.link.EmulatedEndpoint` with 0 s and 0.1 s emulated delay (overhead
  beyond the delay). One-way without a round trip: both processes stamp on
  CLOCK_MONOTONIC (``time.monotonic``), which Linux keeps the same for every process of a
  machine. p50 / p99 / max after a 2 s warm-up, ≥ 5,000 samples per row.
* detection — 20 kills each: (a) a site process holding a liveliness token
  (:class:`~teletwin.link.Presence`) is ``kill -9``'d, time until the master's Presence
  reports it lost; also 20 freezes (``SIGSTOP``: the socket stays open, as when a machine or
  the network goes away), where only Zenoh's lease (1 s) can tell. (b) a master process
  streaming commands to a site process (SimSite + SiteServer on a WallClock, 0.5 s watchdog)
  is ``kill -9``'d: time until the site holds, and how far the TCP moves after the hold.
* frames — ``bench/link_frames.py``'s ``measure()`` when present.
* missions — ``teletwin site serve`` + ``teletwin demo --site`` against in-process runs,
  when those commands exist.

Goals (issue 11): latency p99 ≤ 1.5 × raw Zenoh and ≤ 2 ms; site loss seen ≤ 1.5 s; master
loss held ≤ 0.5 s and < 1 mm of motion after the hold; missions 100 % success, space-ball
force and phantom errors within 10 % of in-process.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import queue
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import IO, Any

import numpy as np

from bench.link.common import free_port

__all__ = ["main"]

HERE = Path(__file__).parent
ROOT = HERE.parent
RESULTS = HERE / "results" / "link.json"

WARMUP_S = 2.0
MEASURE_S = 55.0
LATENCY_ROUNDS = 4
ROUND_MEASURE_S = 15.0  # × 4 rounds: 6,000 commands at 100 Hz, ≥ 5,000 with starved ticks
TAIL_S = 1.5
MIN_SAMPLES = 5000
EMULATED_DELAY_S = 0.1
KILLS = 20
GOAL_P99_RATIO = 1.5
GOAL_P99_MS = 2.0


# ----------------------------------------------------------------------------- processes
class Child:
    """A child process whose stdout lines are read on a thread (so waits can be bounded)."""

    def __init__(self, args: Sequence[str], *, log: IO[str] | None = None) -> None:
        env = dict(os.environ, PYTHONPATH=f"{ROOT}:{ROOT / 'src'}", MUJOCO_GL="egl")
        env.setdefault("OMP_NUM_THREADS", "1")
        self.proc = subprocess.Popen(
            [sys.executable, *args],
            cwd=ROOT,
            env=env,
            stdout=subprocess.PIPE,
            stderr=log if log is not None else subprocess.DEVNULL,
            text=True,
        )
        self.lines: queue.Queue[str] = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.put(line.rstrip("\n"))

    def expect(self, prefix: str, timeout_s: float) -> str:
        """The next line starting with ``prefix``; raises after ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"no {prefix!r} from {self.proc.args} in {timeout_s} s")
            try:
                line = self.lines.get(timeout=left)
            except queue.Empty:
                continue
            if line.startswith(prefix):
                return line

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.proc.wait(timeout=10)


@contextlib.contextmanager
def children() -> Iterator[list[Child]]:
    """Every child started in the block is killed on the way out, whatever happened."""
    started: list[Child] = []
    try:
        yield started
    finally:
        for c in started:
            c.kill()


# ----------------------------------------------------------------------------- templates
def write_templates(directory: Path) -> dict[str, int]:
    """The messages of a session, built as the site server and master station build them:
    a SiteState from a SimSite of smoke-lever (SiteServer.state()) and a Command to the home
    TCP pose (MasterStation.command). Written encoded; returns their sizes in bytes."""
    from teletwin.clock import SimClock
    from teletwin.link import Command, InProcessLink, LinkConfig, encode
    from teletwin.missions.site_server import SiteServer
    from teletwin.scene import hand_pitch_rad, load_world, tcp_pose
    from teletwin.sim import SimSite

    clock = SimClock()
    world = load_world("smoke-lever")
    site = SimSite(world, clock=clock, seed=0)
    try:
        link = InProcessLink.symmetric(clock, np.random.default_rng(0), LinkConfig())
        server = SiteServer(site, link.site, clock)
        clock.advance(0.2)
        server.tick()
        state = server.state()
    finally:
        site.close()
    spec = world.scene.robot
    command = Command(
        seq=0,
        t_s=0.0,
        expires_s=2.1,
        T_world_ee_target=tcp_pose(spec, spec.home_tcp_world(), hand_pitch_rad(spec.home_q())),
        gripper_target_m=0.06,
        gripper_force_n=10.0,
        mode="move",
        session_id=int(np.random.default_rng(1).integers(2**63)),
    )
    sizes = {}
    for name, msg in (("state", state), ("command", command)):
        data = encode(msg)
        (directory / f"{name}.bin").write_bytes(data)
        sizes[name] = len(data)
    return sizes


# ----------------------------------------------------------------------------- latency
def _quantiles_us(x_s: np.ndarray) -> dict[str, float]:
    us = x_s * 1e6
    return {
        "p50_us": round(float(np.percentile(us, 50)), 1),
        "p99_us": round(float(np.percentile(us, 99)), 1),
        "max_us": round(float(us.max()), 1),
        "mean_us": round(float(us.mean()), 1),
    }


FLOWS = ("state_site_to_master_1kHz", "command_master_to_site_100Hz")
CONFIGS: dict[str, tuple[str, float]] = {
    "raw_zenoh": ("raw", 0.0),
    "zenoh_endpoint": ("ours", 0.0),
    "emulated_0s": ("emulated", 0.0),
    "emulated_0.1s": ("emulated", EMULATED_DELAY_S),
}


def _pair(sender: dict[str, Any], receiver: dict[str, Any], delay_s: float) -> dict[str, Any]:
    """One direction of one run, paired by seq: latency beyond ``delay_s`` (ready and, for
    our endpoints, the arrival stamp before decoding), the sender's call time, counts."""
    t_send = dict(zip(sender["sent_seq"].tolist(), sender["sent_s"].tolist(), strict=True))
    measured = {s for s, t in t_send.items() if t >= float(sender["measure_from_s"])}
    # The end of sending may be cut by the receiver's end: count only what was sent while
    # the receiver was surely still listening.
    last_ok = float(sender["sent_s"][-1]) - 0.5 if len(sender["sent_s"]) else 0.0
    measured = {s for s in measured if t_send[s] <= last_ok}
    got: dict[int, tuple[float, float]] = {}
    for s, ready, arrival in zip(
        receiver["got_seq"].tolist(),
        receiver["got_ready_s"].tolist(),
        receiver["got_arrival_s"].tolist(),
        strict=True,
    ):
        got.setdefault(s, (ready, arrival))
    seqs = sorted(s for s in measured if s in got)
    return {
        "ready_s": np.array([got[s][0] - t_send[s] for s in seqs]) - delay_s,
        "arrival_s": np.array([got[s][1] - t_send[s] for s in seqs]) - delay_s,
        "send_call_s": sender["send_call_s"][np.isin(sender["sent_seq"], seqs)],
        "sent": len(measured),
        "received": len(seqs),
    }


def _row(parts: list[dict[str, Any]]) -> dict[str, Any]:
    """One config's flow over all its rounds."""
    ready = np.concatenate([p["ready_s"] for p in parts])
    arrival = np.concatenate([p["arrival_s"] for p in parts])
    calls = np.concatenate([p["send_call_s"] for p in parts])
    sent = sum(p["sent"] for p in parts)
    row: dict[str, Any] = {
        "samples": len(ready),
        "sent": sent,
        "lost": sent - len(ready),
        "enough_samples": len(ready) >= MIN_SAMPLES,
    }
    row |= _quantiles_us(ready)
    if not np.array_equal(arrival, ready):  # raw: one stamp, nothing to decode
        row["to_arrival"] = _quantiles_us(arrival)  # the endpoint's stamp, before decoding
        row["decode"] = _quantiles_us(ready - arrival)  # ready − arrival (ZenohEndpoint)
    # Per round, in the order run: how much of a tail is the machine's moment, not the link.
    row["p99_us_per_round"] = [
        round(float(np.percentile(p["ready_s"], 99) * 1e6), 1) if len(p["ready_s"]) else None
        for p in parts
    ]
    row["send_call_p50_us"] = round(float(np.percentile(calls, 50) * 1e6), 1)
    row["send_call_p99_us"] = round(float(np.percentile(calls, 99) * 1e6), 1)
    return row


def run_flow(
    impl: str, templates: Path, *, delay_s: float = 0.0, measure_s: float = MEASURE_S
) -> dict[str, Any]:
    """Site and master processes exchanging states (1 kHz) and commands (100 Hz)."""
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    out = {role: templates / f"{impl}-{delay_s:g}-{role}.npz" for role in ("site", "master")}
    common = [
        "--impl", impl, "--endpoint", ep, "--templates", str(templates),
        "--delay-s", str(delay_s), "--warmup-s", str(WARMUP_S),
        "--measure-s", str(measure_s), "--tail-s", str(TAIL_S),
    ]  # fmt: skip
    load0 = os.getloadavg()[0]
    with children() as kids, open(templates / f"{impl}-{delay_s:g}.log", "w") as log:
        site = Child(
            ["-m", "bench.link.flow", *common, "--role", "site", "--out", str(out["site"])],
            log=log,
        )
        kids.append(site)
        time.sleep(1.0)  # let the site open its listener before the master connects
        master = Child(
            ["-m", "bench.link.flow", *common, "--role", "master", "--out", str(out["master"])],
            log=log,
        )
        kids.append(master)
        limit_s = 60.0 + WARMUP_S + measure_s + TAIL_S
        for c in (site, master):
            c.proc.wait(timeout=limit_s)
            if c.proc.returncode != 0:
                raise RuntimeError(f"{impl} flow child failed; see {log.name}")
    s = dict(np.load(out["site"]))
    m = dict(np.load(out["master"]))
    return {
        FLOWS[0]: _pair(s, m, delay_s),
        FLOWS[1]: _pair(m, s, delay_s),
        "late_ticks": int(s["late_ticks"]) + int(m["late_ticks"]),
        "stats": {"site": str(s["stats"]), "master": str(m["stats"])},
        "loadavg_1min": [load0, os.getloadavg()[0]],
    }


def bench_latency(
    templates: Path,
    *,
    rounds: int = LATENCY_ROUNDS,
    measure_s: float = ROUND_MEASURE_S,
    configs: Sequence[str] = tuple(CONFIGS),
) -> dict[str, Any]:
    """The configs in interleaved rounds (raw, ours, emulated 0, emulated 0.1, raw, …), so
    that the machine's changing load falls on each alike. ``configs`` (names of
    :data:`CONFIGS`, raw Zenoh always among them) picks some, for a shorter run."""
    configs = ["raw_zenoh", *(c for c in configs if c != "raw_zenoh")]
    runs: dict[str, list[dict[str, Any]]] = {name: [] for name in configs}
    for r in range(rounds):
        for name in configs:
            impl, delay_s = CONFIGS[name]
            runs[name].append(run_flow(impl, templates, delay_s=delay_s, measure_s=measure_s))
            print(f"  latency round {r + 1}/{rounds} {name} done", flush=True)
    rows: dict[str, Any] = {}
    for name, rs in runs.items():
        loads = [x for run in rs for x in run["loadavg_1min"]]
        rows[name] = {flow: _row([run[flow] for run in rs]) for flow in FLOWS} | {
            "late_ticks_over_5ms": sum(run["late_ticks"] for run in rs),
            "loadavg_1min_min_max": [round(min(loads), 2), round(max(loads), 2)],
            "last_round_stats": rs[-1]["stats"],
        }
    ratios: dict[str, Any] = {}
    for flow in FLOWS:
        raw = rows["raw_zenoh"][flow]
        for name in configs[1:]:
            ours = rows[name][flow]
            # Round k of each config ran one after the other, under about the same load.
            per_round = [
                round(a / b, 2) if a is not None and b else None
                for a, b in zip(ours["p99_us_per_round"], raw["p99_us_per_round"], strict=True)
            ]
            ratios[f"{name}/{flow}"] = {
                "p50_ratio": round(ours["p50_us"] / raw["p50_us"], 2),
                "p99_ratio": round(ours["p99_us"] / raw["p99_us"], 2),
                "p99_ratio_per_round": per_round,
                "goal_met": bool(
                    ours["p99_us"] <= GOAL_P99_RATIO * raw["p99_us"]
                    and ours["p99_us"] <= GOAL_P99_MS * 1e3
                ),
            }
    return {
        "rounds": rounds,
        "round_measure_s": measure_s,
        "warmup_s_per_round": WARMUP_S,
        "one_way_clock": "CLOCK_MONOTONIC (time.monotonic), shared by both processes",
        "rows": rows,
        "ratios_vs_raw": ratios,
    }


# ----------------------------------------------------------------------------- detection
def _summary_s(values: list[float], goal_s: float) -> dict[str, Any]:
    a = np.asarray(values)
    return {
        "n": len(values),
        "median_s": round(float(np.median(a)), 4),
        "max_s": round(float(a.max()), 4),
        "min_s": round(float(a.min()), 4),
        "goal_max_s": goal_s,
        "goal_met": bool(a.max() <= goal_s),
        "all_s": [round(v, 4) for v in values],
    }


def site_loss_once(templates: Path, how: signal.Signals, rng: np.random.Generator) -> float:
    """Seconds from signalling a site process to the master's Presence reporting it lost."""
    from bench.link.common import MonotonicClock
    from teletwin.link import Presence
    from teletwin.link.zenoh_session import connect_master

    clock = MonotonicClock()
    ep = f"tcp/127.0.0.1:{free_port()}"
    with children() as kids:
        site = Child(["-m", "bench.link.presence_site", "--endpoint", ep,
                      "--templates", str(templates)])  # fmt: skip
        kids.append(site)
        master = connect_master(ep, site_id="bench", clock=clock, timeout_s=30.0)
        presence = Presence(master.session, master.keys, role="master", clock=clock)
        try:
            presence.wait(alive=True, timeout_s=15.0)
            site.expect("ready", 15.0)
            end = time.monotonic() + rng.uniform(0.3, 0.8)  # states flowing
            while time.monotonic() < end:
                master.receive()
                time.sleep(0.01)
            if not master.receive() and not master.decoder.accepted:
                raise RuntimeError("site loss: no state arrived before the kill")
            t_kill = time.monotonic()
            os.kill(site.proc.pid, how)
            deadline = t_kill + 10.0
            while (st := presence.state()).lost == 0:
                if time.monotonic() > deadline:
                    raise TimeoutError(f"site loss ({how.name}) not seen within 10 s")
                master.receive()
                time.sleep(0.001)
            assert st.last_change_s is not None
            return st.last_change_s - t_kill
        finally:
            site.kill()  # a frozen peer would make closing the session wait for it
            presence.close()
            master.close()


def bench_site_loss(templates: Path, *, kills: int = KILLS) -> dict[str, Any]:
    rng = np.random.default_rng(11)
    out: dict[str, Any] = {}
    for name, how in (("kill_9", signal.SIGKILL), ("sigstop_freeze", signal.SIGSTOP)):
        times = [site_loss_once(templates, how, rng) for _ in range(kills)]
        out[name] = _summary_s(times, 1.5)
        print(f"  site loss {name}: median {out[name]['median_s']} s max {out[name]['max_s']} s",
              flush=True)  # fmt: skip
    return out


def _next_event(child: Child, name: str, timeout_s: float) -> dict[str, Any]:
    deadline = time.monotonic() + timeout_s
    while True:
        line = child.expect("{", max(0.0, deadline - time.monotonic()))
        ev = json.loads(line)
        if ev["event"] == name:
            return ev


def bench_master_loss(kills: int = KILLS, served: bool = False) -> dict[str, Any]:
    """A site process (SimSite + SiteServer, wall clock) and ``kills`` master processes in
    turn, each streaming commands for 2–3 s and then ``kill -9``'d.

    ``served``: the site is ``teletwin site serve``'s ServedSite (it also holds when its
    commander's liveliness token goes) and each master a RemoteSession that takes control.
    """
    extra = ["--served"] if served else []
    rng = np.random.default_rng(12)
    ep = f"tcp/127.0.0.1:{free_port()}"
    detect, moved, drift, before_hold, spurious = [], [], [], [], 0
    diag: list[dict[str, Any]] = []
    with children() as kids, tempfile.TemporaryFile("w+") as log:
        site = Child(["-m", "bench.link.hold", "--role", "site", "--endpoint", ep, *extra], log=log)
        kids.append(site)
        _next_event(site, "ready", 180.0)
        for i in range(kills):
            master = Child(
                ["-m", "bench.link.hold", "--role", "master", "--endpoint", ep, *extra], log=log
            )
            kids.append(master)
            master.expect("streaming", 60.0)
            ev = _next_event(site, "session", 30.0)
            if ev["sessions"] != i + 1:
                raise RuntimeError(f"master loss: expected session {i + 1}, site says {ev}")
            time.sleep(rng.uniform(2.0, 3.0))  # the arm follows the circle
            while not site.lines.empty():  # a hold before the kill: the watchdog tripped
                line = site.lines.get_nowait()
                spurious += '"hold"' in line
            t_kill = time.monotonic()
            os.kill(master.proc.pid, signal.SIGKILL)
            hold = _next_event(site, "hold", 15.0)
            master.kill()
            detect.append(hold["t_hold_s"] - t_kill)
            last = hold["last_command_t_s"]
            diag.append({
                "hold_after_kill_s": round(detect[-1], 4),
                "hold_after_last_command_stamp_s": None if last is None
                else round(hold["t_hold_s"] - last, 4),
                "site_max_tick_gap_s": round(hold["max_tick_gap_s"], 4),
            })  # fmt: skip
            moved.append(hold["moved_after_hold_m"])
            drift.append(hold["drift_after_settle_m"])
            hist = [(t, np.asarray(p)) for t, p in hold["tcp_history"]]
            at_kill = min(hist, key=lambda tp: abs(tp[0] - t_kill))[1]
            before_hold.append(float(np.linalg.norm(np.asarray(hold["p_hold_m"]) - at_kill)))
            print(f"  master loss {i + 1}/{kills}: held {detect[-1]:.3f} s after the kill, "
                  f"moved {moved[-1] * 1e3:.3f} mm after", flush=True)  # fmt: skip
    m = np.asarray(moved)
    return {
        "hold_after_kill": _summary_s(detect, 0.5),
        "moved_after_hold_mm": {
            "median": round(float(np.median(m) * 1e3), 4),
            "max": round(float(m.max() * 1e3), 4),
            "goal_max": 1.0,
            "goal_met": bool(m.max() * 1e3 < 1.0),
            "window_s": 2.0,
        },
        # Held while moving (on the token's withdrawal, at once), the arm brakes: that travel
        # is in moved_after_hold; once stopped it must not creep.
        "drift_after_settle_mm": {
            "median": round(float(np.median(drift) * 1e3), 4),
            "max": round(float(np.max(drift) * 1e3), 4),
            "goal_max": 1.0,
            "goal_met": bool(np.max(drift) * 1e3 < 1.0),
            "window_s": [0.2, 2.0],
        },
        "moved_kill_to_hold_mm": {
            "median": round(float(np.median(before_hold) * 1e3), 2),
            "max": round(float(np.max(before_hold) * 1e3), 2),
            "note": "towards the last command, before the watchdog; allowed",
        },
        "spurious_holds_before_kill": spurious,
        # Per kill: the site holds WATCHDOG_S after the last command it accepted; a late
        # hold shows either a stalled site loop (max tick gap) or commands sent before the
        # kill but accepted late (hold − last command's stamp > 0.5 s + the link's delay).
        "per_kill": diag,
        "setup": (
            "teletwin site serve's ServedSite (presence + one commander, watchdog 0.5 s), "
            "RemoteSession masters"
            if served
            else "smoke-lever SimSite on WallClock, SiteServer watchdog 0.5 s (no presence)"
        )
        + ", commands at 100 Hz along an 8 cm circle at 0.1 m/s, kill -9 after 2–3 s",
    }


# ----------------------------------------------------------------------------- frames
def bench_frames() -> dict[str, Any]:
    """``bench/link_frames.py``'s measurement (RGB-D frames over the link), if it exists."""
    try:
        from bench import link_frames  # type: ignore[attr-defined]
    except ImportError as exc:
        return {"status": f"not measured: bench/link_frames.py cannot be imported ({exc})"}
    return {"status": "measured", **link_frames.measure()}


# ----------------------------------------------------------------------------- missions
MISSIONS = {"smoke-lever": 0.1, "space-ball": 3.0}
MISSION_SEEDS = range(5)
MISSION_TIMEOUT_S = 900.0
TELETWIN = [sys.executable, "-m", "teletwin.cli.main"]


def _teletwin_env() -> dict[str, str]:
    return dict(os.environ, PYTHONPATH=str(ROOT / "src"), MUJOCO_GL="egl")


def _metrics(out: Path, mission: str) -> dict[str, Any]:
    """The mission's metrics from ``teletwin demo``'s run folder (``metrics.json``, by name)."""
    path = out / "metrics.json"
    if not path.is_file():
        raise RuntimeError(f"{mission}: {path} was not written")
    return json.loads(path.read_text())[mission]


def _remote_run(mission: str, delay_s: float, seed: int, out: Path) -> dict[str, Any]:
    """``teletwin site serve`` in one process, ``teletwin demo --site`` in another."""
    ep = f"tcp/127.0.0.1:{free_port()}"
    site_id = f"bench-{mission}-{seed}"
    with children() as kids, open(out / "site.log", "w") as log:
        site = Child(
            ["-m", "teletwin.cli.main", "site", "serve", mission, "--listen", ep,
             "--site-id", site_id, "--seed", str(seed)],
            log=log,
        )  # fmt: skip
        kids.append(site)
        site.expect("site ready on", 180.0)
        demo = subprocess.run(
            [*TELETWIN, "demo", "--mission", mission, "--site", ep, "--site-id", site_id,
             "--seed", str(seed), "--delay", str(delay_s), "--no-record", "--out", str(out)],
            env=_teletwin_env(), cwd=ROOT, capture_output=True, text=True,
            timeout=MISSION_TIMEOUT_S, check=False,
        )  # fmt: skip
    if not (out / "metrics.json").is_file():
        raise RuntimeError(f"{mission} seed {seed} over two processes wrote no metrics: "
                           f"{demo.stderr[-400:]}")  # fmt: skip
    return _metrics(out, mission)


def _local_run(mission: str, delay_s: float, seed: int, out: Path) -> dict[str, Any]:
    subprocess.run(
        [*TELETWIN, "demo", "--mission", mission, "--seed", str(seed), "--delay", str(delay_s),
         "--no-record", "--out", str(out)],
        env=_teletwin_env(), cwd=ROOT, capture_output=True, timeout=MISSION_TIMEOUT_S,
        check=False,
    )  # fmt: skip
    return _metrics(out, mission)


def _remote_commands_missing() -> str | None:
    help_ = subprocess.run(
        [*TELETWIN, "site", "serve", "--help"],
        env=_teletwin_env(), cwd=ROOT, capture_output=True, text=True, timeout=60, check=False,
    )  # fmt: skip
    if help_.returncode != 0:
        return "`teletwin site serve` does not exist yet: " + help_.stderr.strip()[-200:]
    demo_help = subprocess.run(
        [*TELETWIN, "demo", "--help"],
        env=_teletwin_env(), cwd=ROOT, capture_output=True, text=True, timeout=60, check=False,
    )  # fmt: skip
    if "--site" not in demo_help.stdout:
        return "`teletwin demo` has no --site option yet"
    return None


def bench_missions(seeds: Sequence[int] = MISSION_SEEDS) -> dict[str, Any]:
    """Both missions over two processes against the in-process runs, same seeds and τ."""
    from teletwin.missions import summarise_trials

    missing = _remote_commands_missing()
    if missing is not None:
        return {"status": f"skipped: {missing}"}
    out: dict[str, Any] = {"status": "measured", "seeds": list(seeds)}
    with tempfile.TemporaryDirectory(prefix="teletwin-bench-missions-") as tmp:
        for mission, delay_s in MISSIONS.items():
            runs: dict[str, list[dict[str, Any]]] = {"two_processes": [], "in_process": []}
            per_seed: list[dict[str, Any]] = []
            for seed in seeds:
                for where, run in (("two_processes", _remote_run), ("in_process", _local_run)):
                    d = Path(tmp) / f"{mission}-{seed}-{where}"
                    d.mkdir()
                    t0 = time.monotonic()
                    try:
                        m = run(mission, delay_s, seed, d)
                    except (RuntimeError, TimeoutError, subprocess.TimeoutExpired) as exc:
                        m = {"success": False, "error": str(exc)[-400:]}
                    m["seed"] = seed
                    runs[where].append(m)
                    force = m.get("force")
                    per_seed.append({
                        "where": where, "seed": seed, "success": bool(m.get("success")),
                        "wall_s": round(time.monotonic() - t0, 1),
                        "loadavg_1min": round(os.getloadavg()[0], 2),
                        "force_error_max_pct_fs": force.get("error_max_pct_fs")
                        if isinstance(force, dict) else None,
                        "phantom_free_motion_rms_mm": m.get("phantom_free_motion_rms_mm"),
                        "error": m.get("error"),
                    })  # fmt: skip
                    print(f"  {mission} seed {seed} {where}: "
                          f"{'ok' if m.get('success') else 'FAILED'}", flush=True)  # fmt: skip
            summary = {where: summarise_trials(mission, r) for where, r in runs.items()}
            row: dict[str, Any] = {"delay_s": delay_s, **summary, "per_seed": per_seed}
            if mission == "space-ball":
                for key in ("force.error_max_pct_fs", "phantom_free_motion_rms_mm"):
                    if key not in summary["two_processes"] or key not in summary["in_process"]:
                        row[f"{key}.goal_met"] = False
                        continue
                    a = summary["two_processes"][key]["median"]
                    b = summary["in_process"][key]["median"]
                    row[f"{key}.ratio_two_over_in_process"] = round(a / b, 3) if b else None
                    row[f"{key}.goal_met"] = bool(b and abs(a / b - 1.0) <= 0.10)
            row["success_goal_met"] = summary["two_processes"]["success_rate"] == 1.0
            out[mission] = row
    return out


def _parse(argv: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        prog="python -m bench.bench_link",
        description="Issue 11's link bench; without parts, all of them.",
    )
    p.add_argument("parts", nargs="*", metavar="PART", help=f"of {list(PARTS)}")
    p.add_argument("--rounds", type=int, default=LATENCY_ROUNDS, help="latency rounds")
    p.add_argument(
        "--round-s", type=float, default=ROUND_MEASURE_S, help="latency: seconds per round"
    )
    p.add_argument(
        "--configs",
        default=",".join(CONFIGS),
        help=f"latency: comma-separated, of {list(CONFIGS)} (raw_zenoh always runs)",
    )
    p.add_argument(
        "--out", type=Path, default=RESULTS, help=f"results file (default {RESULTS.name})"
    )
    args = p.parse_args(argv)
    if set(args.parts) - set(PARTS):
        p.error(f"unknown part(s) {sorted(set(args.parts) - set(PARTS))}; parts: {list(PARTS)}")
    args.configs = [c for c in args.configs.split(",") if c]
    unknown = sorted(set(args.configs) - set(CONFIGS))
    if unknown:
        p.error(f"unknown config(s) {unknown}; valid: {list(CONFIGS)}")
    return args


PARTS = ("latency", "detection", "frames", "missions")


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """``python -m bench.bench_link [PART …] [--rounds N] [--round-s S] [--configs A,B]
    [--out FILE]``:
    the parts named (all by default) with the others' last numbers kept. A short latency
    run for comparing changes: ``latency --rounds 3 --round-s 8 --configs
    raw_zenoh,zenoh_endpoint`` (the goal's numbers: the default 4 rounds of 15 s)."""
    opts = _parse(argv or [])
    result: dict[str, Any] = {
        "issue": 11,
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count()},
        "loadavg_start": [round(x, 2) for x in os.getloadavg()],
    }
    every = PARTS
    parts = set(opts.parts or every)
    if opts.parts and opts.out.is_file():  # some parts only: keep the others' last numbers
        result = json.loads(opts.out.read_text()) | result

    def part(name: str, fn: Any, *args: Any) -> None:
        # One part failing (a child that did not start, a command not there yet) leaves the
        # others' numbers and says what went wrong; the file is rewritten after each part.
        load0 = os.getloadavg()[0]
        try:
            result[name] = fn(*args)
        except Exception as exc:  # reported in the results, not hidden
            result[name] = {"status": f"failed: {type(exc).__name__}: {exc}"}
            print(f"  {name}: FAILED: {exc}", flush=True)
        # The machine is shared: each part says how loaded it was (1-min load, 2 cores).
        result[name]["loadavg_1min_start_end"] = [round(load0, 2), round(os.getloadavg()[0], 2)]
        _write(result, opts.out)

    with tempfile.TemporaryDirectory(prefix="teletwin-bench-link-") as tmp:
        templates = Path(tmp)
        result["message_bytes"] = write_templates(templates)
        if "latency" in parts:
            names = dict.fromkeys(["raw_zenoh", *opts.configs])
            print(f"  latency: {', '.join(names)}", flush=True)
            part(
                "latency",
                lambda t: bench_latency(
                    t, rounds=opts.rounds, measure_s=opts.round_s, configs=opts.configs
                ),
                templates,
            )
        if "detection" in parts:
            part("site_loss", bench_site_loss, templates)
            part("master_loss", bench_master_loss)
            part("master_loss_served", bench_master_loss, KILLS, True)
    if "frames" in parts:
        part("frames", bench_frames)
    if "missions" in parts:
        part("missions", bench_missions)
    result["loadavg_end"] = [round(x, 2) for x in os.getloadavg()]
    _write(result, opts.out)
    return result


def _write(result: dict[str, Any], path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    # python -m bench.bench_link [latency detection frames missions]: only those parts.
    print(json.dumps(main(sys.argv[1:]), indent=1))
