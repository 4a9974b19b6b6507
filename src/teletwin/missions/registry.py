"""The built-in missions by name: their defaults, their runner and their success rule.

The one list that the runner, ``teletwin demo``, ``teletwin console`` and the console's
status panel read; nothing else names a mission or its defaults. Importing it is cheap (a
mission's runner, with MuJoCo and the perception stack behind it, is imported when the
mission first runs), so the command line can offer the names without starting the site.
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, Literal, get_args

from teletwin.errors import MissionError

if TYPE_CHECKING:
    from teletwin.missions.common import MissionSettings
    from teletwin.scene import World

__all__ = [
    "MISSIONS",
    "THICK_SMOKE_BETA_PER_M",
    "Mission",
    "MissionDefaults",
    "MissionName",
    "SuccessRule",
    "default_mission_names",
    "get_mission",
    "mission_names",
]

MissionName = Literal["smoke-lever", "space-ball", "unknown-object"]

# Oyama §4.3's "thick" smoke for the simulated site: the cameras show nothing useful. The
# site's smoke model defines the same density (``teletwin.sim``); a test keeps them equal.
THICK_SMOKE_BETA_PER_M = 5.0


@dataclass(frozen=True)
class MissionDefaults:
    """What a mission runs with unless told otherwise.

    Attributes:
        delay_s: one-way link delay τ, s.
        site_lag_s: first-order time constant of the site's tracking that the phantom models,
            s (see :class:`~teletwin.missions.runtime.SessionConfig`); 0 is Zhu eq. 7 alone.
        smoke_beta_per_m: smoke density the mission raises, 1/m (0: it raises none).
    """

    delay_s: float
    site_lag_s: float
    smoke_beta_per_m: float


@dataclass(frozen=True)
class SuccessRule:
    """The referee's thresholds, judged from the site's ground truth (contact forces within
    the site's own limits always count too).

    Attributes:
        lever_shut_rad: lever angle that shuts the smoke off, rad (None: no lever to pull).
        fan_on: the fan must be switched on.
        ball_lift_m: how far the ball must be lifted above its start, m (None: no ball).
        ball_hold_s: how long it must stay lifted, s.
        object_lift_m: how far the unmodelled object must be lifted above its start, m
            (None: none to lift).
        object_hold_s: how long it must stay lifted, s.
    """

    lever_shut_rad: float | None = None
    fan_on: bool = False
    ball_lift_m: float | None = None
    ball_hold_s: float = 0.0
    object_lift_m: float | None = None
    object_hold_s: float = 0.0


@dataclass(frozen=True)
class Mission:
    """One built-in mission.

    Attributes:
        name: its name (also its built-in world's).
        summary: one line for help texts.
        defaults: settings it runs with unless told otherwise.
        judge: when it has succeeded.
        runner: ``module:function`` of its runner, imported on the first run.
        figures: (file name, caption) of the figures its run writes, for the report.
        seeded_world: ``module:function`` giving the world of a seed (its variants), or
            None: every seed runs on the built-in world of its name.
        in_default_run: ``teletwin demo`` (and ``make demo``) runs it without ``--mission``;
            a mission that does not yet succeed on every seed is run only when asked for.
        markers_world: the built-in world of the same site with fiducial markers on it, for a
            run calibrated by markers (None: the mission has none).
    """

    name: MissionName
    summary: str
    defaults: MissionDefaults
    judge: SuccessRule
    runner: str
    figures: tuple[tuple[str, str], ...]
    seeded_world: str | None = None
    in_default_run: bool = True
    markers_world: str | None = None

    def world(self, seed: int, *, markers: bool = False) -> World:
        """The world a run with ``seed`` uses (a seeded variant, or the built-in world).

        Args:
            seed: the run's seed.
            markers: the run calibrates by fiducial markers: the world with them on it.

        Raises:
            MissionError: markers asked for and the mission has no world with markers.
        """
        from teletwin.scene import load_world

        if markers:
            if self.markers_world is None:
                raise MissionError(
                    f"{self.name} has no world with fiducial markers; calibrate by the "
                    "model's edges or by clicks instead"
                )
            return load_world(self.markers_world)
        if self.seeded_world is None:
            return load_world(self.name)
        module, func = self.seeded_world.split(":")
        return getattr(importlib.import_module(module), func)(seed)

    def run(
        self,
        world: World,
        settings: MissionSettings,
        *,
        step: Callable[[str], Any] | None = None,
    ) -> dict[str, Any]:
        """Run the mission on ``world``; returns its metrics (see its runner)."""
        module, func = self.runner.split(":")
        runner = getattr(importlib.import_module(module), func)
        return runner(world, settings, step=step)


_SMOKE_LEVER = Mission(
    name="smoke-lever",
    summary="calibrate the lever in the last clear frames (by the model's edges unless told "
    "otherwise), then shut it and start the fan through the twin in thick smoke (Oyama et al.)",
    # 90 ms: what the simulated arm shows on smooth paths (SessionConfig.site_lag_s).
    defaults=MissionDefaults(delay_s=0.1, site_lag_s=0.09, smoke_beta_per_m=THICK_SMOKE_BETA_PER_M),
    judge=SuccessRule(lever_shut_rad=math.radians(45.0), fan_on=True),
    runner="teletwin.missions.smoke_lever:run_smoke_lever",
    markers_world="smoke-lever-markers",
    figures=(
        (
            "overlay_before.png",
            "Before calibration: the design data's wireframe on the real "
            "left image (Oyama Fig. 9a); crosses are the operator's clicks.",
        ),
        ("overlay_after.png", "After calibration (Oyama Fig. 9b)."),
        (
            "smoke_wireframe.png",
            "Thick smoke: the camera shows nothing useful; the calibrated "
            "wireframe still does (Oyama Fig. 12b).",
        ),
        ("virtual_view.png", "The twin the operator works in (Oyama Fig. 12c)."),
    ),
)

_SPACE_BALL = Mission(
    name="space-ball",
    summary="fit a ball from an RGB-D frame, grasp and lift it through a 3 s link with "
    "virtual force feedback (Zhu et al.)",
    defaults=MissionDefaults(delay_s=3.0, site_lag_s=0.09, smoke_beta_per_m=0.0),
    judge=SuccessRule(ball_lift_m=0.04, ball_hold_s=2.0),
    runner="teletwin.missions.space_ball:run_space_ball",
    figures=(
        ("cloud_fit.png", "RGB-D cloud around the ball and the fitted sphere (Zhu Fig. 3)."),
        (
            "phantom_ghost.png",
            "Phantom (Zhu eq. 7) vs the delayed measured robot (ghost) and "
            "the site's real path shifted by τ (Zhu Fig. 5).",
        ),
        (
            "force.png",
            "Virtual vs measured grasp force and their error in % of full scale (Zhu Fig. 6).",
        ),
    ),
)

_UNKNOWN_OBJECT = Mission(
    name="unknown-object",
    summary="reconstruct an object the design data lacks from RGB-D frames (TSDF), notice a "
    "known box the site moved, grasp the object and lift it through a 3 s link",
    defaults=MissionDefaults(delay_s=3.0, site_lag_s=0.09, smoke_beta_per_m=0.0),
    judge=SuccessRule(object_lift_m=0.05, object_hold_s=2.0),
    runner="teletwin.missions.unknown_object:run_unknown_object",
    figures=(
        (
            "residual.png",
            "Change detection: measured − twin depth in units of the Kinect σ_z, on the first "
            "frame (the object unmodelled) and after the site moved its box.",
        ),
        (
            "mesh_vs_truth.png",
            "The twin's mesh fused from the frames (TSDF, marching cubes) beside the true mesh.",
        ),
        ("force.png", "Virtual (TSDF contact) vs measured grasp force, % of full scale."),
    ),
    seeded_world="teletwin.scene:unknown_object_world",
    # 14 of 20 seeds (seed 0 among the failures): not in the default demo until it holds.
    in_default_run=False,
)

MISSIONS: Mapping[str, Mission] = MappingProxyType(
    {m.name: m for m in (_SMOKE_LEVER, _SPACE_BALL, _UNKNOWN_OBJECT)}
)


def mission_names() -> tuple[MissionName, ...]:
    """The built-in missions' names, in the order the demo runs them."""
    return get_args(MissionName)


def default_mission_names() -> tuple[MissionName, ...]:
    """The missions ``teletwin demo`` runs without ``--mission``, in order."""
    return tuple(n for n in mission_names() if MISSIONS[n].in_default_run)


def get_mission(name: str) -> Mission:
    """The mission called ``name``.

    Raises:
        MissionError: no built-in mission has that name (the message lists them).
    """
    try:
        return MISSIONS[name]
    except (KeyError, TypeError):
        raise MissionError(
            f"unknown mission {name!r}; valid: {', '.join(mission_names())}"
        ) from None
