"""Issue 3: the site simulator's speed on this CPU-only machine.

* physics real-time factor at 1 kHz with the impedance controller, finger and task
  mechanics running (the full :meth:`SimSite.step`), free motion and in contact, on
  smoke-lever and space-ball; goal ≥ 20×;
* milliseconds per rendered frame at 640×480: RGB (one camera), RGB-D (RGB + depth +
  Kinect noise), stereo (left + right RGB), and a smoky RGB (RGB + depth + scattering).

Each timing is the median of repeated runs after a warm-up (the first frame creates the GL
context). Time is measured with ``time.perf_counter`` only here, never in the library.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import json
import platform
import statistics
import time
from pathlib import Path
from typing import Any

import numpy as np

from teletwin.clock import SimClock
from teletwin.scene import load_world
from teletwin.sim import ArmCommand, GripperCommand, SimSite

RESULTS = Path(__file__).parent / "results" / "sim.json"
_SIM_S = 2.0
_REPEATS = 3
_FRAMES = 10


def _rtf(world: str, motion: str) -> tuple[float, float]:
    """Real-time factor of ``_SIM_S`` simulated seconds: sim time / (wall, CPU) time, medians.

    The CPU-time factor (this process only) is the fairer number on a shared machine.
    """
    factors, cpu_factors = [], []
    for _ in range(_REPEATS):
        clock = SimClock()
        site = SimSite(load_world(world), clock=clock, seed=0)
        p0 = site.observe().T_world_tcp.translation()
        if motion == "free":
            goal = p0 + np.array([0.1, 0.1, -0.05])
            site.apply(ArmCommand(stamp_s=0.0, p_world=goal))
        else:  # press down onto the nearest object below the home pose: contact all along
            site.apply(
                ArmCommand(stamp_s=0.0, p_world=np.array([p0[0], p0[1], 0.0]),
                           gripper=GripperCommand("position", 0.0, 10.0))
            )  # fmt: skip
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(int(_SIM_S / 0.01)):  # the driver advances in 10 ms slices
            clock.advance(0.01)
            site.step()
        factors.append(_SIM_S / (time.perf_counter() - t0))
        cpu_factors.append(_SIM_S / (time.process_time() - c0))
        site.close()
    return statistics.median(factors), statistics.median(cpu_factors)


def _frame_ms(site: SimSite, what: str) -> float:
    def once() -> None:
        if what == "rgb":
            site.render("left", smoke_beta_per_m=0.0)
        elif what == "rgbd":
            site.rgbd()
        elif what == "stereo":
            site.render("left", smoke_beta_per_m=0.0)
            site.render("right", smoke_beta_per_m=0.0)
        elif what == "rgb_smoke":
            site.render("left", smoke_beta_per_m=1.0)

    once()  # warm-up: GL context and buffers
    times = []
    for _ in range(_FRAMES):
        t0 = time.perf_counter()
        once()
        times.append(1e3 * (time.perf_counter() - t0))
    return statistics.median(times)


def main() -> dict[str, Any]:
    runs = {
        f"{world}/{motion}": _rtf(world, motion)
        for world in ("smoke-lever", "space-ball")
        for motion in ("free", "contact")
    }
    rtf = {k: round(v[0], 1) for k, v in runs.items()}
    rtf_cpu = {k: round(v[1], 1) for k, v in runs.items()}
    site = SimSite(load_world("space-ball"), clock=SimClock(), seed=0)
    frames = {w: round(_frame_ms(site, w), 1) for w in ("rgb", "rgbd", "stereo", "rgb_smoke")}
    site.close()
    result: dict[str, Any] = {
        "issue": 3,
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count()},
        "mujoco_gl": os.environ.get("MUJOCO_GL"),
        "physics_timestep_s": 0.001,
        "real_time_factor": rtf,
        "real_time_factor_cpu": rtf_cpu,
        "real_time_factor_goal": 20.0,
        "frame_ms_640x480": frames,
        "note": "medians; noisy on a shared 2-core machine, rerun on a quiet one",
    }
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
