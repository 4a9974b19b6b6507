"""Issue 5, master side: the 1 kHz master step and the phantom's error in free motion.

* step — one master step as the haptic loop runs it at 1 kHz: read the (simulated) hand
  controller, record the command, take a measured state when one arrives (every 10th
  step), predict the phantom (Zhu eq. 7), finger–ball contact (Zhu eqs. 8–13) on the
  twin's VirtualBall, penalty contact of the gripper against five other shapes (box,
  button, lever handle, two pipes), saturate, send the force. p50 / p99 / max over
  20,000 steps of a reach–grasp–lift script, single thread, after 2,000 warm-up steps.
* phantom — free motion over an in-process link with τ = 3 s one way (2 ms jitter,
  ordered), a site that tracks the newest valid command with a first-order lag (50 ms) and
  a constant kinematic bias (≈ 5 mm) against the twin, a 0.1 mm position sensor, commands
  and states at 100 Hz, the phantom at 1 kHz. The error is the phantom at t against the
  site's true position at t + τ, when the command of t is carried out. Reported for Zhu
  eq. 7 as in the paper, for eq. 7 with the site's lag modelled, and for two references:
  the raw command (no correction) and the ghost (no prediction).

Targets (issue 5): phantom error in free motion ≤ 2 mm RMS; step p99 ≤ 200 µs.
The master's own loop reads a SimClock; ``time.perf_counter_ns`` here only measures.
"""

from __future__ import annotations

import os

# Single thread, set before numpy is imported (a bench run alone in its process).
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import json
import math
import platform
import time
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from teletwin.clock import SimClock
from teletwin.geometry import SE3, SO3
from teletwin.link import (
    Command,
    CommandGuard,
    InProcessLink,
    LinkConfig,
    SiteState,
)
from teletwin.master import (
    Box,
    Cylinder,
    PhantomPredictor,
    SimulatedHandController,
    VirtualBall,
    penalty_force_n,
)

__all__ = ["main"]

RESULTS = Path(__file__).parent / "results" / "master.json"
FloatArray = npt.NDArray[np.float64]

# --- step -----------------------------------------------------------------------------
STEP_HZ = 1000
STEPS = 20_000
WARMUP = 2_000
STATE_EVERY = 10  # a measured state arrives every 10th step (100 Hz)
BALL_CENTRE = (0.45, 0.0, 0.035)
BALL = dict(stiffness_n_per_m=1000.0, mass_kg=0.1, mu=0.5, dl_max_m=0.005)
BALL_RADIUS_M = 0.035
PENALTY_K = 2000.0
FINGER_RADIUS_M = 0.008
MAX_FORCE_N = 8.0

# --- phantom --------------------------------------------------------------------------
TAU_S = 3.0
JITTER_S = 0.002
SITE_LAG_S = 0.05
SITE_OFFSET_M = (0.004, -0.003, 0.002)  # the real robot's kinematic bias against the twin
SENSOR_SIGMA_M = 1e-4
LINK_RATE_HZ = 100
DURATION_S = 80.0
WARMUP_S = 2 * TAU_S + 1.0
SEED = 5


def figure_eight(t_s: float) -> tuple[FloatArray, float]:
    """The operator's smooth free motion: a 20 cm × 10 cm figure eight every 20 s plus a
    slow 3 cm rise and fall; peak speed ≈ 35 mm/s. Gripper open at 60 mm."""
    w = 2 * math.pi / 20.0
    p = np.array(
        [
            0.40 + 0.10 * math.sin(w * t_s),
            0.05 * math.sin(2 * w * t_s),
            0.20 + 0.03 * math.sin(0.5 * w * t_s),
        ]
    )
    return p, 0.06


def reach_grasp_lift(t_s: float) -> tuple[FloatArray, float]:
    """Approach the ball over 8 s, close over 4 s, lift 10 cm over 6 s, then hold."""
    start = np.array([0.30, 0.0, 0.15])
    above = np.array(BALL_CENTRE)
    if t_s < 8.0:
        s = 0.5 - 0.5 * math.cos(math.pi * t_s / 8.0)
        return start + s * (above - start), 0.08
    if t_s < 12.0:
        s = (t_s - 8.0) / 4.0
        return above, 0.08 - s * (0.08 - 0.062)  # 2 × 35 mm − 2 × 4 mm squeeze
    lift = min(1.0, (t_s - 12.0) / 6.0) * 0.10
    return above + np.array([0.0, 0.0, lift]), 0.062


def obstacles() -> list[Box | Cylinder]:
    """The twin's other objects near the gripper: box with a button, lever, two pipes."""
    return [
        Box(SE3.from_translation([0.60, 0.20, 0.10]), (0.10, 0.08, 0.10)),
        Box(SE3.from_translation([0.60, 0.12, 0.15]), (0.015, 0.01, 0.015)),
        Cylinder(
            SE3.from_rotation_and_translation(SO3.from_x_radians(0.4), [0.55, -0.15, 0.2]),
            radius_m=0.012,
            half_length_m=0.12,
        ),
        Cylinder(
            SE3.from_rotation_and_translation(SO3.from_y_radians(math.pi / 2), [0.4, 0.3, 0.3]),
            radius_m=0.03,
            half_length_m=0.5,
        ),
        Cylinder(SE3.from_translation([0.2, -0.3, 0.4]), radius_m=0.03, half_length_m=0.4),
    ]


def bench_step() -> dict[str, Any]:
    clock = SimClock()
    device = SimulatedHandController(
        clock, max_force_n=MAX_FORCE_N, script=reach_grasp_lift, max_records=STEPS + WARMUP
    )
    phantom = PhantomPredictor()
    ball = VirtualBall(BALL_CENTRE, BALL_RADIUS_M, **BALL)
    shapes = obstacles()
    rng = np.random.default_rng(SEED)
    offsets = rng.normal(0.0, 1e-3, (STEPS + WARMUP, 3))  # the site's small tracking error
    times_ns = np.empty(STEPS, dtype=np.int64)
    cases = np.zeros(5, dtype=np.int64)
    for k in range(STEPS + WARMUP):
        t = k / STEP_HZ
        clock.set(t)
        # The delayed state that would arrive now: the command of t − 2τ plus an offset.
        state = None
        if k % STATE_EVERY == 0:
            x_then, g_then = reach_grasp_lift(max(0.0, t - 2 * TAU_S))
            state = (t - TAU_S, x_then + offsets[k], g_then)
        t0 = time.perf_counter_ns()
        x1 = device.read_position()
        g1 = device.read_gripper()
        phantom.record_command(t, x1, g1)
        if state is not None:
            phantom.record_measurement(state[0], t, state[1], state[2])
        est = phantom.predict(t)
        half = 0.5 * est.gripper_m
        p = est.position_m
        p1 = (p[0], p[1] + half, p[2])
        p2 = (p[0], p[1] - half, p[2])
        contact = ball.update(p1, p2)
        f = contact.net_force_n + penalty_force_n(
            p, FINGER_RADIUS_M, shapes, stiffness_n_per_m=PENALTY_K
        )
        grip = 0.5 * float(contact.finger_force_norm_n.sum())
        device.send_force(f, grip_force_n=grip)  # the device saturates to its maximum
        t1 = time.perf_counter_ns()
        if k >= WARMUP:
            times_ns[k - WARMUP] = t1 - t0
            cases[int(contact.case)] += 1
    us = times_ns / 1e3
    return {
        "steps": STEPS,
        "warmup_steps": WARMUP,
        "p50_us": round(float(np.percentile(us, 50)), 2),
        "p99_us": round(float(np.percentile(us, 99)), 2),
        "max_us": round(float(us.max()), 2),
        "mean_us": round(float(us.mean()), 2),
        "contact_cases_seen": {
            name: int(cases[i])
            for i, name in enumerate(["", "no_contact", "elastic", "one_firm", "grasped"])
            if i
        },
        "ball_lifted_m": round(float(ball.centre_m[2] - BALL_CENTRE[2]), 4),
        "inputs": {
            "rate_hz": STEP_HZ,
            "state_every_steps": STATE_EVERY,
            "script": "reach 8 s, close 4 s, lift 0.10 m over 6 s, hold 4 s; first 2 s warm-up",
            "ball": {"radius_m": BALL_RADIUS_M, **BALL},
            "obstacles": "2 boxes (box + button), 3 cylinders (lever handle, 2 pipes)",
            "penalty_stiffness_n_per_m": PENALTY_K,
            "max_force_n": MAX_FORCE_N,
        },
    }


def bench_phantom() -> dict[str, Any]:
    clock = SimClock()
    rng = np.random.default_rng(SEED)
    link = InProcessLink.symmetric(
        clock, rng, LinkConfig(delay_s=TAU_S, jitter_s=JITTER_S, allow_reorder=False)
    )
    guard = CommandGuard(watchdog_s=0.5)
    noise = np.random.default_rng([SEED, 1])
    predictors = {
        "zhu_eq7": PhantomPredictor(),
        "zhu_eq7_site_lag_model": PhantomPredictor(site_lag_s=SITE_LAG_S),
    }
    n = int(DURATION_S * STEP_HZ)
    every = STEP_HZ // LINK_RATE_HZ
    site_x = figure_eight(0.0)[0]
    truth = np.empty((n, 3))
    records: list[tuple[int, dict[str, FloatArray], FloatArray, FloatArray | None]] = []
    decay = math.exp(-1.0 / (STEP_HZ * SITE_LAG_S))
    for k in range(n):
        t = k / STEP_HZ
        clock.set(t)
        x1, g1 = figure_eight(t)
        for p in predictors.values():
            p.record_command(t, x1, g1)
        if k % every == 0:
            link.master.send(
                Command(
                    seq=k,
                    t_s=t,
                    expires_s=t + TAU_S + 0.5,
                    T_world_ee_target=SE3.from_translation(x1),
                    gripper_target_m=g1,
                )
            )
        for r in link.master.receive():
            assert isinstance(r.message, SiteState)
            for p in predictors.values():
                p.record_state(r.message, r.arrival_s)
        # Site: newest valid command, exact first-order lag over one step (zero-order hold).
        for r in link.site.receive():
            assert isinstance(r.message, Command)
            guard.accept(r.message, t)
        target = guard.target(t)
        truth[k] = site_x + SITE_OFFSET_M
        if k % every == 0:
            measured = site_x + SITE_OFFSET_M + noise.normal(0.0, SENSOR_SIGMA_M, 3)
            link.site.send(
                SiteState(
                    seq=k,
                    t_s=t,
                    q_rad=np.zeros(4),
                    qd_rad_per_s=np.zeros(4),
                    T_world_ee=SE3.from_translation(measured),
                    gripper_opening_m=0.06,
                    finger_force_n=np.zeros(2),
                    wrist_wrench_n_nm=np.zeros(6),
                    executed_command_seq=None if target is None else target.seq,
                    executed_command_t_s=None if target is None else target.t_s,
                )
            )
        if target is not None:
            goal = target.T_world_ee_target.translation()
            site_x = goal + (site_x - goal) * decay
        if k % every == 0:
            est = {name: p.predict(t).position_m for name, p in predictors.items()}
            ghost = predictors["zhu_eq7"].predict(t).ghost_position_m
            records.append((k, est, x1, ghost))
    lag_steps = round(TAU_S * STEP_HZ)
    errors: dict[str, list[float]] = {
        "zhu_eq7": [],
        "zhu_eq7_site_lag_model": [],
        "command_only": [],
        "ghost": [],
    }
    for k, est, x1, ghost in records:
        if k < WARMUP_S * STEP_HZ or k + lag_steps >= n or ghost is None:
            continue
        future = truth[k + lag_steps]
        for name, x in est.items():
            errors[name].append(float(np.linalg.norm(x - future)))
        errors["command_only"].append(float(np.linalg.norm(x1 - future)))
        errors["ghost"].append(float(np.linalg.norm(ghost - future)))
    stats = {
        name: {
            "rms_mm": round(1e3 * math.sqrt(float(np.mean(np.square(e)))), 3),
            "p95_mm": round(1e3 * float(np.percentile(e, 95)), 3),
            "max_mm": round(1e3 * float(np.max(e)), 3),
        }
        for name, e in errors.items()
    }
    speed = [
        np.linalg.norm(figure_eight(t + 1e-3)[0] - figure_eight(t)[0]) / 1e-3
        for t in np.arange(0.0, 20.0, 0.01)
    ]
    return {
        "error_vs_site_at_t_plus_tau": stats,
        "samples": len(errors["zhu_eq7"]),
        "tau_estimate_s": round(float(predictors["zhu_eq7"].tau_s or math.nan), 5),
        "round_trip_estimate_s": round(float(predictors["zhu_eq7"].round_trip_s or math.nan), 5),
        "inputs": {
            "tau_s": TAU_S,
            "jitter_s": JITTER_S,
            "ordered_transport": True,
            "site_lag_s": SITE_LAG_S,
            "site_offset_m": list(SITE_OFFSET_M),
            "sensor_sigma_m": SENSOR_SIGMA_M,
            "link_rate_hz": LINK_RATE_HZ,
            "phantom_rate_hz": STEP_HZ,
            "duration_s": DURATION_S,
            "scored_from_s": WARMUP_S,
            "trajectory": "figure eight 0.20 x 0.10 m, period 20 s, z ±0.03 m period 40 s",
            "peak_speed_m_per_s": round(float(max(speed)), 4),
            "seed": SEED,
        },
    }


def main() -> dict[str, Any]:
    """Run both parts, write ``bench/results/master.json`` and return its contents."""
    out = {
        "issue": 5,
        "targets": {"phantom_free_motion_rms_mm": 2.0, "step_p99_us": 200.0},
        "step": bench_step(),
        "phantom": bench_phantom(),
        "machine": {
            "python": platform.python_version(),
            "numpy": np.__version__,
            "processor": platform.processor() or platform.machine(),
            "note": "2 shared cores, other jobs running: rerun on a quiet machine",
        },
    }
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()
