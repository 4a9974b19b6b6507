"""Recording a served site: what ``teletwin site serve`` sent and received, and its truth.

:class:`SiteTape` records the site's side of the link to one MCAP file
(:class:`~teletwin.record.Recorder`). Its :meth:`SiteTape.endpoint` wraps the endpoint the
site server talks through, so every message is recorded as the server sent or received it
(before any emulated impairment), on the site's clock:

- sent: ``/site/state`` (every state, Foxglove-free JSON as the master records it) with the
  measured TCP on ``/tf`` (``site/ee``); each camera image on ``/site/camera/<name>/image``
  (CompressedImage) and its metadata on ``/site/images``; RGB-D frames' metadata on
  ``/site/rgbd`` (sensor, size, intrinsics — not the pixels); events on ``/site/events``;
- received: each command on ``/site/commands_in`` (seq, stamps, mode, target), each request
  on ``/site/requests``;
- from :meth:`SiteTape.tick` (once per site tick): the command guard's and the server's
  verdicts at 10 Hz on ``/site/guard`` (accepted, dropped and rejected by reason, watchdog
  holds), and a ``/events`` line (foxglove.Log) whenever a count grows or a master goes;
- the simulator's ground truth on ``/eval/truth`` (the ``eval/truth`` sample the site
  publishes for a referee) and ``/eval/tf`` at 20 Hz — apart, on ``/eval/...`` only.

From the first tick on, the recorder builds and writes the messages on a thread of its own
(:meth:`~teletwin.record.Recorder.build_in_background`), mostly while the site loop sleeps
until its next tick: the loop only queues them.
"""

from __future__ import annotations

import datetime as dt
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

from teletwin.link import CameraImage, Command, Event, RgbdFrame, SiteState
from teletwin.record import Recorder

if TYPE_CHECKING:
    from teletwin.missions.served_site import ServedSite

__all__ = ["SiteTape", "site_recording_path"]

_GUARD_HZ = 10.0
_EVAL_TF_HZ = 20.0


def site_recording_path(run_dir: Path, world: str, *, now: dt.datetime) -> Path:
    """``run_dir/site-<world>-<YYYYmmdd-HHMMSS>.mcap`` (a world file by its stem)."""
    name = Path(world).stem if world.endswith((".yaml", ".yml", ".json")) else world
    return Path(run_dir) / f"site-{name}-{now.strftime('%Y%m%d-%H%M%S')}.mcap"


class _TapedEndpoint:
    """The server's endpoint, recording what goes through it (else the inner one's)."""

    def __init__(self, inner: Any, tape: SiteTape) -> None:
        self._inner = inner
        self._tape = tape

    def send(self, msg: Any) -> None:
        self._tape.sent(msg)
        self._inner.send(msg)

    def receive(self) -> list[Any]:
        got = self._inner.receive()
        for rec in got:
            self._tape.received(rec.message, rec.arrival_s)
        return got

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)


class SiteTape:
    """One served site's recording (see the module docstring).

    Args:
        path: the file.
        clock: the site's clock (log times).
        world: the world's name (metadata).
        recorder_options: passed to :meth:`~teletwin.record.Recorder.open`.
    """

    def __init__(self, path: Path, *, clock: Any, world: str, **recorder_options: Any) -> None:
        self.path = Path(path)
        self.clock = clock
        self.recorder = Recorder.open(
            self.path,
            metadata={"world": world, "created_by": "teletwin site serve"},
            **recorder_options,
        )
        self._counts: dict[str, int] = {}
        self._next_guard_s = -math.inf
        self._next_eval_tf_s = -math.inf
        self._truth_stamp = -math.inf
        self._masters: set[str] = set()
        self._looping = False  # ticked yet

    @property
    def stopped(self) -> str | None:
        return self.recorder.stopped

    def endpoint(self, inner: Any) -> Any:
        """``inner`` with every message sent and received recorded."""
        return _TapedEndpoint(inner, self)

    def _now(self) -> float:
        return max(0.0, self.clock.now_s())

    # ----------------------------------------------------------------- the link
    def sent(self, msg: Any) -> None:
        rec = self.recorder
        if not rec.active:
            return
        now = self._now()
        if isinstance(msg, SiteState):
            rec.site_state(now, msg)
            rec.tf(now, {"site/ee": msg.T_world_ee})
        elif isinstance(msg, CameraImage):
            img = msg
            if img.encoding == "raw":
                img = CameraImage.compress(img.seq, img.t_s, img.camera, img.to_array())
            fmt = "jpeg" if img.encoding == "jpeg" else "png"
            rec.camera_image(now, img.camera, img.data, fmt=fmt)
            rec.json(
                "/site/images",
                now,
                {"seq": img.seq, "t_s": img.t_s, "camera": img.camera, "encoding": fmt,
                 "bytes": len(img.data)},
                schema="SiteImage", defer=True,
            )  # fmt: skip
        elif isinstance(msg, RgbdFrame):
            rec.json(
                "/site/rgbd",
                now,
                {"seq": msg.seq, "t_s": msg.t_s, "sensor": msg.sensor,
                 "shape": list(msg.rgb.shape), "K": msg.K,
                 "wxyz_xyz_world_sensor": msg.T_world_sensor.wxyz_xyz},
                schema="SiteRgbd", defer=True,
            )  # fmt: skip
        elif isinstance(msg, Event):
            rec.json(
                "/site/events",
                now,
                {"seq": msg.seq, "t_s": msg.t_s, "name": msg.name, "data": dict(msg.data)},
                schema="SiteEvent",
                defer=True,
            )

    def received(self, msg: Any, arrival_s: float) -> None:
        rec = self.recorder
        if not rec.active:
            return
        now = self._now()
        if isinstance(msg, Command):
            rec.json(
                "/site/commands_in",
                now,
                {"seq": msg.seq, "t_s": msg.t_s, "expires_s": msg.expires_s,
                 "arrival_s": arrival_s, "mode": msg.mode,
                 "wxyz_xyz_world_target": msg.T_world_ee_target.wxyz_xyz,
                 "gripper_target_m": msg.gripper_target_m},
                schema="SiteCommandIn", defer=True,
            )  # fmt: skip
        elif isinstance(msg, Event):
            rec.json(
                "/site/requests",
                now,
                {"seq": msg.seq, "t_s": msg.t_s, "name": msg.name, "data": dict(msg.data),
                 "arrival_s": arrival_s},
                schema="SiteRequest", defer=True,
            )  # fmt: skip

    # ----------------------------------------------------------------- each tick
    def tick(self, served: ServedSite) -> None:
        """The verdicts, masters come and gone (10 Hz), the ground truth (once per tick)."""
        rec = self.recorder
        if not rec.active:
            return
        if not self._looping:  # the loop runs: the messages are built off its thread
            self._looping = True
            rec.build_in_background()
        now = self._now()
        if now >= self._next_guard_s:
            self._next_guard_s = now + 1.0 / _GUARD_HZ
            self._guard(served, now)
        obs = served.server.last_observation
        if obs is None:
            return
        if obs.stamp_s > self._truth_stamp:
            self._truth_stamp = obs.stamp_s
            from teletwin.missions.served_site import truth_event

            truth = {"t_s": obs.stamp_s, **truth_event(obs, seq=0).data}
            rec.evaluation("truth", now, truth, defer=True)
        if now >= self._next_eval_tf_s:
            self._next_eval_tf_s = now + 1.0 / _EVAL_TF_HZ
            frames = {f"truth/{n}": T for n, T in obs.ground_truth.T_world_object.items()}
            frames["truth/tcp"] = obs.T_world_tcp
            rec.tf(now, frames, topic="/eval/tf")

    def _guard(self, served: ServedSite, now: float) -> None:
        present = {k.rsplit("/", 1)[-1] for k in served.presence.state().present}
        for name in sorted(present - self._masters):
            self.recorder.event(now, f"master {name!r} is present", name="site")
        for name in sorted(self._masters - present):
            self.recorder.event(now, f"master {name!r} went away", level="warning", name="site")
        self._masters = present
        g = served.server.guard.stats()
        counts = {"accepted": g.accepted, "watchdog_trips": g.watchdog_trips}
        counts.update({f"dropped.{k}": int(v) for k, v in g.dropped.items()})
        counts.update({f"rejected.{k}": int(v) for k, v in served.server.rejected.items()})
        self.recorder.json(
            "/site/guard",
            now,
            {"accepted": g.accepted, "watchdog_trips": g.watchdog_trips,
             "dropped": dict(g.dropped), "rejected": dict(served.server.rejected)},
            schema="SiteGuard", defer=True,
        )  # fmt: skip
        for key, n in counts.items():
            was = self._counts.get(key, 0)
            if key != "accepted" and n > was:
                what = "watchdog held the arm" if key == "watchdog_trips" else key
                self.recorder.event(
                    now, f"site: {what} +{n - was} (now {n})", level="warning", name="site"
                )
        self._counts = counts

    def close(self) -> None:
        self.recorder.close()
