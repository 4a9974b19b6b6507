"""What every mission shares: its settings and a parking move."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, Protocol

from teletwin.errors import MissionError
from teletwin.master import Plan, Waypoint
from teletwin.missions.recording import noting, record_session
from teletwin.missions.remote import RemoteSession, RemoteSite
from teletwin.missions.runtime import Session, SessionConfig
from teletwin.scene import World

__all__ = ["AnySession", "MissionBody", "MissionSettings", "park_plan", "run_in_session"]

Mode = Literal["stream", "rehearse"]
CalibrationMethod = Literal["clicks", "edges", "markers"]
CALIBRATION_METHODS: tuple[CalibrationMethod, ...] = ("clicks", "edges", "markers")
AnySession = Session | RemoteSession
"""What a mission runs in: the embedded site, or a site on another machine."""


@dataclass(frozen=True)
class MissionSettings:
    """Settings of one mission run.

    Attributes:
        seed: reproduces the run (sensor noise, link jitter, the operator's clicks).
        delay_s: one-way link delay τ, s (None: the mission's default, see
            :mod:`~teletwin.missions.registry`).
        smoke_beta_per_m: smoke density when it rises, 1/m (None: the mission's default).
        mode: ``stream`` or ``rehearse`` (Zhu §6).
        calibrate: run the calibration step (smoke-lever).
        calibration: how it finds the lever in the real images: the operator's ``clicks``,
            the model's ``edges`` (issue 13, no clicks), or the scene's fiducial ``markers``
            (a world with markers, such as ``smoke-lever-markers``).
        out_dir: where figures go (None: no figures).
        record: record the session to ``out_dir/session.mcap`` (needs ``out_dir``).
        foxglove_port: also serve the recording live to the Foxglove app on 127.0.0.1:PORT.
        live_update: apply what later frames show to the twin during the run (unknown-object:
            re-pose a moved object, refine the fused one); False only compares them.
        site: run against this remote site (``teletwin site serve``) in real time instead of
            the embedded one (None).
    """

    seed: int = 0
    delay_s: float | None = None
    smoke_beta_per_m: float | None = None
    mode: Mode = "stream"
    calibrate: bool = True
    calibration: CalibrationMethod = "edges"
    out_dir: Path | None = None
    site: RemoteSite | None = None
    record: bool = False
    foxglove_port: int | None = None
    live_update: bool = True

    def __post_init__(self) -> None:
        if self.delay_s is not None and not (
            math.isfinite(self.delay_s) and 0 <= self.delay_s <= 30
        ):
            raise MissionError(f"delay must be between 0 and 30 s, got {self.delay_s}")
        if self.smoke_beta_per_m is not None and not (
            math.isfinite(self.smoke_beta_per_m) and 0 <= self.smoke_beta_per_m <= 50
        ):
            raise MissionError(
                f"smoke density must be between 0 and 50 per metre, got {self.smoke_beta_per_m}"
            )
        if self.mode not in ("stream", "rehearse"):
            raise MissionError(f"mode must be stream or rehearse, got {self.mode!r}")
        if self.calibration not in CALIBRATION_METHODS:
            raise MissionError(
                f"calibration must be one of {', '.join(CALIBRATION_METHODS)}, "
                f"got {self.calibration!r}"
            )
        if self.foxglove_port is not None and not self.record:
            raise MissionError(
                "the Foxglove live view streams the recording: it needs recording on "
                "(without --no-record)"
            )


def park_plan(
    session: AnySession, *, p_world: tuple[float, float, float], duration_s: float = 2.5
) -> Plan:
    """Move the arm out of the cameras' way, hand down, gripper half open."""
    p, pitch, g = session.current_target()
    wp = Waypoint("park", p_world, math.pi / 2, 0.05, duration_s)
    return Plan((float(p[0]), float(p[1]), float(p[2])), pitch, g, (wp,))


class MissionBody(Protocol):
    """A mission's steps on an open session; returns its metrics."""

    def __call__(
        self,
        session: AnySession,
        settings: MissionSettings,
        *,
        note: Callable[[str], Any],
        t_wall: float,
    ) -> dict[str, Any]: ...


def run_in_session(
    name: str,
    body: MissionBody,
    world: World,
    settings: MissionSettings,
    *,
    step: Callable[[str], Any] | None = None,
) -> dict[str, Any]:
    """Open the mission ``name``'s session on ``world``, run ``body`` in it, always close it.

    The session is the embedded site's, or with ``settings.site`` a remote one (in real
    time: the wall clock, the site's own process).

    ``body`` gets the session, the settings, ``note`` (the progress callback, or one that
    says nothing) and ``t_wall``, the wall-clock start (``time.perf_counter``) its metrics
    report the run's duration from.
    """
    t_wall = time.perf_counter()
    config = SessionConfig.for_mission(name, delay_s=settings.delay_s)
    session: AnySession
    if settings.site is None:
        session = Session(world, seed=settings.seed, config=config)
    else:
        session = RemoteSession(world, settings.site, seed=settings.seed, config=config, note=step)
        try:
            session.start()
        except BaseException:
            session.close()
            raise
    tape = record_session(name, session, settings)  # None unless settings.record
    note = noting(tape, session, step or (lambda _text: None))
    try:
        return body(session, settings, note=note, t_wall=t_wall)
    finally:
        if tape is not None:
            tape.close()
        session.close()  # the site's renderer, whichever way the run ends
