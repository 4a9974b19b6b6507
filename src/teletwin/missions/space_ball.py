"""Mission space-ball (Zhu et al.): reconstruct a ball from RGB-D, grasp it through a 3 s link.

1. Ask the site for an RGB-D frame; it arrives τ later. The perception pipeline (hue
   filter, bilateral filter, radius outlier removal, RANSAC sphere, ray-aligned refinement)
   puts the ball into the twin.
2. The operator grasps the twin's ball with virtual force feedback (Zhu §5) and lifts it
   5 cm — streaming commands as the hand moves (``stream``), or after rehearsing the whole
   motion in the twin and sending the accepted trajectory (``rehearse``, Zhu §6).
3. The site follows τ later. Success is judged from the site's ground truth: the ball
   lifted ≥ 4 cm and held 2 s, contact forces within their limits.
4. The virtual grasp force is compared with the site's measured finger force, aligned by
   the estimated delay, once contact has settled.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import numpy.typing as npt

from teletwin.camera import Intrinsics
from teletwin.master import ball_grasp_plan, rehearse
from teletwin.missions.common import AnySession, MissionSettings, run_in_session
from teletwin.missions.metrics import space_ball_figures, space_ball_final
from teletwin.missions.recording import finish_run, publish
from teletwin.missions.registry import get_mission
from teletwin.perception import depth_to_cloud, perceive_ball
from teletwin.report import plot_cloud_fit
from teletwin.scene import World

__all__ = ["force_comparison", "held_lift", "run_space_ball"]

FloatArray = npt.NDArray[np.float64]

_SETTLE_AFTER_GRASP_S = 1.0


def held_lift(
    t_s: FloatArray, z_m: FloatArray, *, lift_m: float = 0.04, hold_s: float = 2.0
) -> float:
    """Longest time (s) the ball stayed ≥ ``lift_m`` above its start; success if ≥ hold_s."""
    up = (z_m - z_m[0]) >= lift_m
    best, start = 0.0, None
    for t, ok in zip(t_s, up, strict=True):
        if ok and start is None:
            start = t
        if not ok:
            start = None
        if start is not None:
            best = max(best, t - start)
    return best


def force_comparison(
    master_t_s: FloatArray,
    virtual_n: FloatArray,
    case: FloatArray,
    site_t_s: FloatArray,
    measured_n: FloatArray,
    *,
    tau_s: float,
    full_scale_n: float,
    end_t_s: float,
) -> dict[str, Any]:
    """Virtual vs measured grasp force, per finger averaged, aligned by the delay.

    Settling rule: from 1 s after the virtual ball is first grasped (Zhu case 4) until the
    end of the hold (``end_t_s``, master time); the measured force is the site's finger
    reading at site time ``t + τ̂``.
    """
    v = virtual_n.mean(axis=1)
    m = np.interp(master_t_s + tau_s, site_t_s, measured_n.mean(axis=1))
    grasped = np.flatnonzero(case == 4)
    out: dict[str, Any] = {"full_scale_n": full_scale_n, "tau_s": tau_s}
    if len(grasped) == 0:
        out["settled_samples"] = 0
        return out
    t_grasp = float(master_t_s[grasped[0]])
    settled = (master_t_s >= t_grasp + _SETTLE_AFTER_GRASP_S) & (master_t_s <= end_t_s)
    err = np.abs(v - m)[settled]
    peak = float(max(v[settled].max(), m[settled].max())) if np.any(settled) else 0.0
    out.update(
        {
            "settling_rule": "from 1 s after the twin's ball is first grasped (case 4) to the "
            "end of the hold; measured at site time t + tau",
            "settled_samples": int(settled.sum()),
            "virtual_mean_n": float(v[settled].mean()) if np.any(settled) else math.nan,
            "measured_mean_n": float(m[settled].mean()) if np.any(settled) else math.nan,
            "error_max_pct_fs": float(100 * err.max() / full_scale_n) if err.size else math.nan,
            "error_mean_pct_fs": float(100 * err.mean() / full_scale_n) if err.size else math.nan,
            "error_max_pct_peak": float(100 * err.max() / peak)
            if err.size and peak > 0
            else math.nan,
            "t_grasp_s": t_grasp,
        }
    )
    out["_series"] = (v, m, settled)
    return out


def run_space_ball(
    world: World,
    settings: MissionSettings,
    *,
    step: Callable[[str], Any] | None = None,
) -> dict[str, Any]:
    """Run the mission; returns its metrics (and writes figures to ``settings.out_dir``)."""
    return run_in_session("space-ball", _space_ball, world, settings, step=step)


def _space_ball(
    session: AnySession, settings: MissionSettings, *, note: Callable[[str], Any], t_wall: float
) -> dict[str, Any]:
    mission = get_mission("space-ball")
    world = session.world
    delay = session.config.delay_s
    out = settings.out_dir
    truth = session.true_scene()
    metrics: dict[str, Any] = {"delay_s": delay, "mode": settings.mode}
    # Hold the arm where it is while the frame travels (the watchdog would hold it anyway).
    p0, pitch0, g0 = session.current_target()
    session.station.command(p0, pitch0, gripper_m=g0)

    note(f"asking for an RGB-D frame over the {delay:g} s link")
    t_req = session.now_s
    session.station.request("request.rgbd")
    got = session.run_until(
        lambda: session.station.rgbd is not None and session.station.rgbd[0] > t_req,
        timeout_s=2 * delay + max(5.0, session.frame_wait_s),
    )
    if not got or session.station.rgbd is None:
        metrics.update({"success": False, "failure": "no RGB-D frame arrived"})
        return metrics
    frame = session.station.rgbd[1]
    depth = frame.depth_m()
    K = frame.K
    intr = Intrinsics(K[0, 0], K[1, 1], K[0, 2], K[1, 2], depth.shape[1], depth.shape[0])
    note("perception: hue → bilateral → outliers → RANSAC sphere → ray-aligned refinement")
    res = perceive_ball(
        frame.rgb,
        depth,
        intr,
        rng=np.random.default_rng(settings.seed),
        T_world_sensor=frame.T_world_sensor,
    )
    metrics["perception"] = res.to_dict()
    publish(session, "/perception", metrics["perception"])
    if res.ball is None:
        metrics.update({"success": False, "failure": f"no ball found: {res.failure}"})
        return metrics
    true_c = truth.T_world_object("ball").translation()
    true_r = truth.value("ball.radius")
    metrics["ball_radius_error_mm"] = 1000 * (res.ball.radius_m - true_r)
    metrics["ball_center_error_mm"] = 1000 * float(np.linalg.norm(res.ball.center_world_m - true_c))
    metrics["ball_radius_mm"] = 1000 * res.ball.radius_m
    session.twin.apply_ball(res.ball, t_s=session.now_s)
    session.station.refresh_twin()
    if out is not None and res.fit is not None:
        cloud = depth_to_cloud(depth, intr)
        T = frame.T_world_sensor
        near = np.linalg.norm(cloud.points - res.fit.center_m, axis=1) < 0.12
        pts_w = T.apply(cloud.points[near])
        inl = np.linalg.norm(pts_w - res.ball.center_world_m, axis=1) < res.ball.radius_m + 0.005
        title = (
            f"RGB-D cloud and fitted ball: r = "
            f"{1000 * res.ball.radius_m:.2f} mm (true {1000 * true_r:.1f} mm)"
        )
        plot_cloud_fit(
            pts_w, res.ball.center_world_m, res.ball.radius_m, out / "cloud_fit.png",
            inliers=inl, title=title,
        )  # fmt: skip
        # what the figure is drawn from, so that a replay draws it again (missions.replay)
        publish(
            session, "/perception/cloud_fit",
            {"points_world_m": pts_w, "center_world_m": res.ball.center_world_m,
             "radius_m": res.ball.radius_m, "inliers": inl, "title": title},
        )  # fmt: skip

    plan = ball_grasp_plan(session.twin.scene, start=session.current_target())
    if settings.mode == "rehearse":
        note("rehearsing the grasp in the twin (Zhu §6)")
        r = rehearse(session.station, plan)
        metrics["rehearsal"] = {
            "accepted": r.accepted,
            "best_case": r.best_case,
            "ball_lift_m": r.ball_lift_m,
            "peak_finger_force_n": r.peak_finger_force_n,
        }
        if not r.accepted:
            metrics.update({"success": False, "failure": "the rehearsal was not accepted"})
            return metrics
    note("grasping and lifting the twin's ball; the site follows τ later")
    t_plan = session.now_s
    op = session.perform(plan)
    session.run_for(plan.duration_s + delay + 0.5)

    tau = session.station.phantom.tau_s or delay
    lift_m, hold_s = mission.judge.ball_lift_m, mission.judge.ball_hold_s
    assert lift_m is not None  # the registry's space-ball has a ball
    end = {
        "t_plan_s": t_plan,
        # the phantom is judged in free motion: the approach, before the hand slows
        "approach_end_s": t_plan + plan.waypoints[0].duration_s,
        "plan_end_s": op.end_s,
        "tau_s": tau,
        "ball_lift_m": lift_m,
        "ball_hold_s": hold_s,
        "finger_force_limit_n": world.scene.robot.finger_force_limit_n,
        "wrist_force_limit_n": session.force_limit_n,
        "link": session.link_counters(),
        "sim_s": session.now_s,
        "wall_s": time.perf_counter() - t_wall,
    }
    # From recorded values alone (missions.metrics), so that a replay computes the same.
    run = finish_run(session, metrics, end)
    final, series = space_ball_final(run)
    metrics.update(final)
    if out is not None:
        space_ball_figures(run, series, out, delay_s=delay)
    return metrics
