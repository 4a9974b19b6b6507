"""Mission smoke-lever (Oyama et al.): calibrate, then work through the twin in thick smoke.

1. Park the arm out of the cameras' view; ask the site for a frame of each stereo camera.
2. The operator clicks the lever's features where they appear in the real images; model-based
   image measurement corrects the twin's lever (skipped with ``calibrate=False``).
3. The smoke rises to "thick": the cameras show nothing useful.
4. Through the twin alone: grasp the lever's handle, pull it down past 45°, let go; press the
   fan button.
5. Success is judged from the site's ground truth: lever ≥ 45°, ``fan_on`` raised, and the
   contact force never above the configured limit.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from teletwin.calibrate import (
    CalibrationResult,
    Correspondence,
    calibrate,
    calibrate_edges,
    marker_correspondences,
)
from teletwin.errors import CalibrationError, MissionError
from teletwin.master import Plan, button_press_plan, click_features, lever_pull_plan, rehearse
from teletwin.missions.common import (
    AnySession,
    CalibrationMethod,
    MissionSettings,
    park_plan,
    run_in_session,
)
from teletwin.missions.metrics import smoke_lever_final
from teletwin.missions.pose_error import LEVER_POSE, line_of_sight, pose_error
from teletwin.missions.recording import finish_run, publish
from teletwin.missions.registry import get_mission
from teletwin.render import draw_wireframe, render_virtual, visible_edge_samples
from teletwin.report import overlay_figure, save_png
from teletwin.scene import Scene, World

if TYPE_CHECKING:
    pass

__all__ = ["run_smoke_lever"]

_PARK = (0.22, -0.32, 0.38)
_CAMERAS = ("left", "right")

Step = Callable[[str], Any]


def _images(
    session: AnySession, cameras: tuple[str, ...], *, timeout_s: float
) -> dict[str, np.ndarray]:
    t_req = session.now_s
    for cam in cameras:
        session.station.request("request.image", camera=cam)

    def arrived() -> bool:
        return all(
            c in session.station.images and session.station.images[c][0] > t_req for c in cameras
        )

    if not session.run_until(arrived, timeout_s=timeout_s):
        return {}
    return {c: session.station.images[c][1].to_array() for c in cameras}


def _from_clicks(
    nominal: Scene, images: dict[str, np.ndarray], rng: np.random.Generator
) -> tuple[CalibrationResult | None, list[Correspondence]]:
    """The operator clicks the lever's corners in rounds; the last estimate and its clicks.

    Raises:
        CalibrationError: the solver refuses the clicks.
    """
    # A person clicks the base's corners (the hinge point is hidden, the handle's end is
    # round), in rounds: click, estimate, look at the corrected overlay, click every corner
    # again, estimate from the clicks made against a corrected overlay.
    feats = [n for n in nominal.features() if n.startswith("lever.base_corner")]
    guide = nominal
    result = None
    kept: list[Correspondence] = []
    clicks: list[Correspondence] = []
    for k in range(4):
        clicks = []
        for cam, rgb in images.items():
            clicks += click_features(rgb, guide, guide.camera(cam), features=feats, rng=rng)
        if k > 0:
            kept += clicks
        clicks = kept if k > 0 else clicks
        result = calibrate(nominal, clicks, LEVER_POSE, starts=8, rng=rng)
        guide = result.apply(nominal)
    return result, clicks


def _from_images(
    nominal: Scene,
    images: dict[str, np.ndarray],
    method: CalibrationMethod,
    rng: np.random.Generator,
) -> tuple[CalibrationResult, list[Correspondence]]:
    """Calibrate without clicks: the lever's model edges, or the scene's marker corners.

    Raises:
        CalibrationError: no image, no marker found, or the solver refuses the points.
    """
    if not images:
        raise CalibrationError(
            f"no camera image of {list(_CAMERAS)} arrived before the smoke: nothing to "
            f"match the lever's {method} against"
        )
    if method == "edges":
        return calibrate_edges(nominal, images, LEVER_POSE, sampler=visible_edge_samples), []
    points: list[Correspondence] = []
    for cam, rgb in images.items():
        points += marker_correspondences(rgb, cam, nominal).points
    if not points:
        raise CalibrationError(
            f"markers: none of {nominal.name!r}'s markers found in the images of {sorted(images)}"
        )
    return calibrate(nominal, points, LEVER_POSE, starts=8, rng=rng), points


def _perform(session: AnySession, plan: Plan, settings: MissionSettings) -> dict[str, Any]:
    info: dict[str, Any] = {"duration_s": plan.duration_s}
    if settings.mode == "rehearse":
        r = rehearse(session.station, plan)
        info["rehearsal"] = {"accepted": r.accepted, "reachable": r.reachable}
        if not r.accepted:
            return info  # a rehearsal that fails is not sent
    session.perform(plan)
    session.run_for(plan.duration_s + 0.3)
    return info


def after_caption(metrics: dict[str, Any]) -> str:
    if metrics["calibrated"]:
        return "after calibration"
    if "calibration_failure" in metrics:
        return "calibration refused: the twin keeps the design data"
    if "calibration" in metrics:
        return "calibration not trusted: the twin keeps the design data"
    return "no calibration (design data)"


def run_smoke_lever(
    world: World,
    settings: MissionSettings,
    *,
    step: Callable[[str], Any] | None = None,
) -> dict[str, Any]:
    """Run the mission; returns its metrics (and writes figures to ``settings.out_dir``).

    Raises:
        MissionError: ``calibration="markers"`` on a world whose scene has no markers.
    """
    if settings.calibrate and settings.calibration == "markers" and not world.scene.markers():
        raise MissionError(
            f"--calibration markers: the world {world.source!r} (scene {world.scene.name!r}) "
            "has no fiducial markers; the built-in world 'smoke-lever-markers' has them, "
            "or use --calibration edges or clicks"
        )
    return run_in_session("smoke-lever", _smoke_lever, world, settings, step=step)


def _smoke_lever(
    session: AnySession, settings: MissionSettings, *, note: Callable[[str], Any], t_wall: float
) -> dict[str, Any]:
    mission = get_mission("smoke-lever")
    delay = session.config.delay_s
    beta = (
        mission.defaults.smoke_beta_per_m
        if settings.smoke_beta_per_m is None
        else settings.smoke_beta_per_m
    )
    rng = np.random.default_rng(settings.seed + 1)
    out = settings.out_dir
    truth = session.true_scene()
    metrics: dict[str, Any] = {
        "delay_s": delay,
        "smoke_beta_per_m": beta,
        "mode": settings.mode,
        "calibrated": False,  # True once a calibration result is applied to the twin
        # How the lever was found in the real images (None: no calibration step).
        "calibration_method": settings.calibration if settings.calibrate else None,
    }

    note("parking the arm out of the cameras' view")
    _perform(session, park_plan(session, p_world=_PARK), settings)
    images = _images(session, _CAMERAS, timeout_s=2 * delay + session.frame_wait_s)
    nominal = session.twin.scene
    los = line_of_sight(nominal, _CAMERAS, nominal.T_world_object("lever").translation())
    metrics["calibration_error_before"] = pose_error(nominal, truth, "lever", los).to_json()
    clicks: list[Correspondence] = []
    if settings.calibrate:
        result: CalibrationResult | None = None
        try:
            if settings.calibration == "clicks":
                note("clicking the lever's corners in both camera images; calibrating the twin")
                result, clicks = _from_clicks(nominal, images, rng)
            else:
                note(
                    f"calibrating the twin from the lever's {settings.calibration} in the last "
                    "clear frames (no clicks)"
                )
                result, clicks = _from_images(nominal, images, settings.calibration, rng)
        except CalibrationError as exc:
            metrics["calibration_failure"] = str(exc)
        if result is not None:
            if result.trusted:
                metrics["calibrated"] = True
                session.twin.apply_calibration(result, t_s=session.now_s)
                session.station.refresh_twin()
            else:
                # An estimate the solver does not trust (a parameter outside its prior or
                # undetermined, no convergence, clicks far from the model) never becomes the
                # twin: the design data is the better guess, and the run says so.
                note(
                    "the calibration is not trusted, the twin keeps the design data: "
                    + "; ".join(result.problems)
                )
            if out is not None:
                record = {"result": result.to_json(), "clicks": [c.to_json() for c in clicks]}
                (out / "calibration.json").write_text(json.dumps(record, indent=2) + "\n")
                publish(session, "/calibration", record)
            metrics["calibration"] = {
                "method": settings.calibration,
                "solver": result.solver,
                "points": len(clicks),  # clicked or marker corners; edges use none
                "outliers": list(result.outliers),
                "rms_px_before": result.rms_px_before,
                "rms_px_after": result.rms_px_after,
                "converged": result.converged,
                "trusted": result.trusted,
                "problems": list(result.problems),
                "unobservable": [u.text for u in result.unobservable],
                "parameters": result.to_json()["parameters"],
            }
    twin = session.twin.scene
    err = pose_error(twin, truth, "lever", los)
    metrics["calibration_error_after"] = err.to_json()
    metrics["lever_error_mm"] = 1000 * math.hypot(err.along_m, err.across_m)
    if out is not None and images:
        cam = _CAMERAS[0]
        pix = np.array([c.pixel for c in clicks if c.camera == cam]) if clicks else None
        save_png(
            overlay_figure(
                images[cam],
                nominal,
                nominal.camera(cam),
                points=pix,
                caption="before calibration: design data on the real image",
            ),
            out / "overlay_before.png",
        )
        save_png(
            overlay_figure(
                images[cam],
                twin,
                twin.camera(cam),
                points=pix,
                caption=after_caption(metrics),
            ),
            out / "overlay_after.png",
        )

    note(f"smoke rises to β = {beta:g}/m")
    session.station.request("set.smoke", beta_per_m=beta)
    smoky = _images(session, ("left",), timeout_s=2 * delay + session.frame_wait_s)
    if out is not None and smoky:
        cam = twin.camera("left")
        save_png(
            overlay_figure(
                smoky["left"],
                twin,
                cam,
                zoom=1,
                caption=f"thick smoke (β = {beta:g}/m) with the twin's wireframe",
            ),
            out / "smoke_wireframe.png",
        )
        save_png(
            draw_wireframe(
                render_virtual(twin, cam, background=(24, 26, 32)), twin, cam, colors=(255, 214, 0)
            ),
            out / "virtual_view.png",
        )

    note("pulling the lever down through the twin")
    metrics["lever_plan"] = _perform(
        session, lever_pull_plan(twin, start=session.current_target()), settings
    )
    note("pressing the fan button through the twin")
    metrics["button_plan"] = _perform(
        session, button_press_plan(twin, start=session.current_target()), settings
    )
    _perform(session, park_plan(session, p_world=_PARK, duration_s=2.0), settings)
    session.run_for(delay + 0.2)

    task = session.task_truth()
    angle = task.lever_angle_rad["lever"]
    fan_on = task.fan_on["fan"]
    limit = session.force_limit_n
    shut_rad = mission.judge.lever_shut_rad
    assert shut_rad is not None  # the registry's smoke-lever has a lever
    end = {
        "lever_angle_rad": float(angle),
        "fan_on": bool(fan_on),
        "lever_shut_rad": shut_rad,
        "force_limit_n": limit,
        "link": session.link_counters(),
        "sim_s": session.now_s,
        "wall_s": time.perf_counter() - t_wall,
    }
    # From recorded values alone (missions.metrics), so that a replay computes the same.
    metrics.update(smoke_lever_final(finish_run(session, metrics, end)))
    return metrics
