"""Taping a session: what a running :class:`~teletwin.missions.Session` produces, to MCAP.

:class:`SessionRecording` is a session tap (``session.taps``, called at the end of every 1 ms
step). At default rates it records

- ``/tf`` at 100 Hz: the phantom, the ghost, the site's measured end effector, the twin's
  ball; the twin's objects whenever the twin changes; ``/twin/scene`` (SceneUpdate) then too;
- ``/master/force`` (virtual and measured per finger, the contact case) and
  ``/master/command`` at 100 Hz, ``/site/state`` at 100 Hz as states arrive;
- ``/link/stats`` at 10 Hz (counters, drops by reason, τ estimate);
- camera images and RGB-D frames when they arrive (CompressedImage, CameraCalibration,
  the cloud as PointCloud), events (``/events`` as foxglove.Log, mission steps included);
- the series the missions judge from, losslessly: every row of the master's log on
  ``/master/log`` and of the site's ground truth on ``/eval/truth`` (float64, base64), in
  batches every 0.25 s; ``/eval/tf`` (ground-truth poses) at 20 Hz — the site's ground truth
  only on ``/eval/...``;
- at the end, what the mission computed before its final section (``/mission/results``)
  and the end-of-run snapshot its final section reads (``/mission/end``, see
  :mod:`teletwin.missions.metrics`).

On the 1 kHz step the tap only hands values over: tf, force, command and state together on
one step of each 10 ms, the link statistics, ``/eval/tf`` and the two series' row spans on
others — never on the step on which the station took a site state in or sent a command, its
heaviest (they wait one step). Together on one step is cheaper than spread over three: the
second and third find the recorder's code and data warm (``bench/README.md``, recording).
From its first step on, the recorder builds and writes the messages on a thread of its own
(:meth:`~teletwin.record.Recorder.build_in_background`), a stage at a time, mostly while
the loop lets the GIL go (the site's physics, the sleep until the next tick), the series'
batches a column a stage: no step of the loop pays for the queue.
:func:`load_run` reads a recording back into the values the final metrics are computed
from, as far as the file goes.
"""

from __future__ import annotations

import base64
import bisect
import copy
import functools
import json
import logging
import math
from collections.abc import Callable, Generator, Iterator, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from teletwin.camera import Camera, Intrinsics
from teletwin.errors import RecordError
from teletwin.link import CameraImage
from teletwin.missions.metrics import RunRecord, json_default
from teletwin.perception import depth_to_cloud
from teletwin.record import PROFILE, Recorder, Recording, read_recording

if TYPE_CHECKING:
    from teletwin.missions.common import AnySession, MissionSettings

__all__ = [
    "LoadedRun",
    "SessionRecording",
    "finish_run",
    "load_run",
    "noting",
    "publish",
    "record_session",
]

FloatArray = npt.NDArray[np.float64]

_LOG = logging.getLogger("teletwin.missions")

SESSION_FILE = "session.mcap"


def _unpack(d: Mapping[str, Any]) -> FloatArray:
    a = np.frombuffer(base64.b64decode(d["f64"]), dtype=np.float64)
    return a.reshape(d["shape"])


def _packed_json(name: str, rows: list[Any]) -> str:
    """``"name": {"shape": [...], "f64": "..."}`` as ``json.dumps`` writes it: the rows of a
    series as float64 bytes (base64) and their shape, exact, NaN included. Base64 needs no
    escaping: the text is joined, not scanned."""
    a = np.asarray(rows, dtype=np.float64)
    f64 = base64.b64encode(a.tobytes()).decode("ascii")
    return f'{json.dumps(name)}: {{"shape": {json.dumps(list(a.shape))}, "f64": "{f64}"}}'


def _packed_columns(columns: Iterator[tuple[str, list[Any]]]) -> Generator[None, None, bytes]:
    """The JSON text of the packed columns, one column a stage (yield between them)."""
    parts = []
    for name, rows in columns:
        parts.append(_packed_json(name, rows))
        yield
    return ("{" + ", ".join(parts) + "}").encode()


def _rows(t_s: list[float], t_from_s: float, t_to_s: float) -> slice:
    return slice(bisect.bisect_right(t_s, t_from_s), bisect.bisect_right(t_s, t_to_s))


def _batch_bytes(t_s: list[float], t_from_s: float, columns: int) -> int:
    """About the size of a batch of the rows after ``t_from_s``: 3 float64 a column, base64."""
    return 256 + 32 * columns * (len(t_s) - bisect.bisect_right(t_s, t_from_s))


def _master_log_rows(log: Any, t_from_s: float, t_to_s: float) -> Generator[None, None, bytes]:
    """The master log's rows logged in (t_from_s, t_to_s], packed per column (JSON text),
    a column a stage: the rows are found when the first stage runs."""
    rows = _rows(log.t_s, t_from_s, t_to_s)
    columns = list(vars(log).items())
    return (yield from _packed_columns((k, v[rows]) for k, v in columns))


def _truth_columns(truth: Any, rows: slice) -> Iterator[tuple[str, list[Any]]]:
    objects = list(truth.objects.items())  # as they are at the first stage
    yield "t_s", truth.t_s[rows]
    yield "tcp_m", truth.tcp_m[rows]
    yield "finger_n", truth.finger_n[rows]
    yield "wrist_force_n", truth.wrist_force_n[rows]
    yield "lever_angle_rad", truth.lever_angle_rad[rows]
    for name, obj_rows in objects:
        yield f"object.{name}", obj_rows[rows]


def _truth_rows(truth: Any, t_from_s: float, t_to_s: float) -> Generator[None, None, bytes]:
    """The ground truth's rows logged in (t_from_s, t_to_s], packed per column (JSON text),
    a column a stage."""
    rows = _rows(truth.t_s, t_from_s, t_to_s)
    return (yield from _packed_columns(_truth_columns(truth, rows)))


def _exact(value: Any) -> dict[str, str]:
    """A JSON message holding ``value`` as Python's JSON text (NaN kept, as metrics.json)."""
    return {"json": json.dumps(value, default=json_default)}


class SessionRecording:
    """Records a session as it runs; add it to ``session.taps``.

    Args:
        recorder: where it goes (a disabled one records nothing).
        mission: the mission's name (in ``/mission/settings``).
        settings: the run's settings, JSON-able.
        fast_hz: rate of tf, force, command and state.
        series_hz: rate of the batches of master-log and ground-truth rows (every row is
            recorded; a batch every 0.25 s keeps the steps that pay for one rare).
        link_hz: rate of the link statistics.
        eval_tf_hz: rate of the ground-truth poses on ``/eval/tf``.
        cloud_stride: every n-th point of an RGB-D cloud is recorded.
    """

    def __init__(
        self,
        recorder: Recorder,
        *,
        mission: str,
        settings: Mapping[str, Any],
        fast_hz: float = 100.0,
        series_hz: float = 4.0,
        link_hz: float = 10.0,
        eval_tf_hz: float = 20.0,
        cloud_stride: int = 4,
    ) -> None:
        self.recorder = recorder
        self.mission = mission
        self._fast_s = 1.0 / fast_hz
        self._link_s = 1.0 / link_hz
        self._eval_tf_s = 1.0 / eval_tf_hz
        self._stride = max(1, int(cloud_stride))
        # Phases within a fast period: the 100 Hz channels on one step, the rest on others.
        h = self._fast_s / 2
        self._next = {"tf": 0.0, "force": 0.0, "state": 0.0, "log": 0.7 * h, "truth": 0.3 * h}
        self._next["link"], self._next["eval_tf"] = h, h
        self._period = {k: self._fast_s for k in self._next}
        self._period["log"] = self._period["truth"] = 1.0 / series_hz
        self._period["link"], self._period["eval_tf"] = self._link_s, self._eval_tf_s
        self._soonest = 0.0  # the earliest of self._next: a step before it checks none
        self._seen: tuple[object, object] = (None, None)  # the station's state, command
        self._waited = False  # the last step's channels waited (it was a busy one)
        self._looping = False  # called from a loop's step yet
        self._log_t = -math.inf  # time of the last master-log row recorded
        self._truth_t = -math.inf  # and of the last ground-truth row
        self._events_i = 0
        self._command_seq = -1
        self._state_seq = -1
        self._scene: object = None
        self._history_i = 0
        self._images: dict[str, float] = {}
        self._rgbd_t: float | None = None
        self._cameras_done: set[str] = set()
        self._watchdog = 0
        self._dropped = 0
        self._settings = dict(settings)
        recorder.json(
            "/mission/settings", 0.0, {"mission": mission, **_exact(self._settings)},
            schema="MissionSettings",
        )  # fmt: skip

    # ----------------------------------------------------------------- the tap
    def __call__(self, session: AnySession) -> None:
        rec = self.recorder
        if not rec.active:
            return
        if not self._looping:  # the loop runs: the messages are built off its thread
            self._looping = True
            rec.build_in_background()
        now = session.now_s
        if session.twin.scene is not self._scene:
            self._twin(session, now)
        st = session.station
        # The step on which the station took a site state in or sent a command is its
        # heaviest (~2.5× the median tick): the timed channels wait one step then (never
        # two in a row), so that their work does not add to the slowest steps.
        busy = st.state is not self._seen[0] or st.last_command is not self._seen[1]
        if busy:
            self._seen = (st.state, st.last_command)
        if busy and not self._waited:
            self._waited = True
        elif now >= self._soonest - 1e-9:
            self._waited = False
            due = self._due
            if due("tf", now):
                self._tf(session, now)
            if due("force", now):
                self._force(session, now)
            if due("state", now):
                self._state(session, now)
            if due("log", now):
                self._master_log(session, now)
            if due("truth", now):
                self._truth(session, now)
            if due("eval_tf", now):
                self._eval_tf(session, now)
            if due("link", now):
                self._link(session, now)
            self._soonest = min(self._next.values())
        else:
            self._waited = False
        if len(st.events) > self._events_i:
            self._events(session, now)
        for cam, (arrival, _img) in st.images.items():
            if self._images.get(cam) != arrival:
                self._image(session, cam, now)
        if st.rgbd is not None and st.rgbd[0] != self._rgbd_t:
            self._rgbd(session, now)

    def _due(self, key: str, now: float) -> bool:
        """True once a period of ``key``: on a fixed grid (no drift), never twice a step."""
        nxt = self._next[key]
        if now < nxt - 1e-9:  # steps of 1 ms summed are not exact
            return False
        nxt += self._period[key]
        self._next[key] = nxt if nxt > now + 1e-9 else now + self._period[key]
        return True

    def note(self, t_s: float, text: str) -> None:
        """A mission step (the progress line) as an event."""
        self.recorder.event(t_s, text, name="mission")

    def publish(self, topic: str, t_s: float, data: Mapping[str, Any]) -> None:
        """A result the mission computed (a calibration in full …) on ``topic``: a copy,
        since a mission goes on filling its metrics after publishing a part of them."""
        schema = topic.strip("/").replace("/", ".")
        self.recorder.json(topic, t_s, copy.deepcopy(dict(data)), schema=schema)

    def catch_up(self, session: AnySession) -> None:
        """Record the master-log and ground-truth rows not yet recorded, now: call it
        before trimming the heads of those logs (a console keeps only the recent past)."""
        if self.recorder.active:
            self._master_log(session, session.now_s)
            self._truth(session, session.now_s)
            self.recorder.drain()  # packed now, before the heads go

    def finish(
        self, session: AnySession, results: Mapping[str, Any], end: Mapping[str, Any]
    ) -> None:
        """The run's end: the series' last rows, the results so far, the end snapshot."""
        now = session.now_s
        self._master_log(session, now)
        self._truth(session, now)
        self._events(session, now)
        self._link(session, now)
        self.recorder.json("/mission/results", now, _exact(dict(results)), schema="Results")
        self.recorder.json("/mission/end", now, _exact(dict(end)), schema="RunEnd")
        self.recorder.flush()

    def close(self) -> None:
        self.recorder.close()

    # ----------------------------------------------------------------- channels
    def _twin(self, session: AnySession, now: float) -> None:
        twin = session.twin
        self._scene = twin.scene
        scene = twin.scene
        self.recorder.scene(now, scene.geoms())
        self.recorder.tf(now, {f"twin/{n}": scene.T_world_object(n) for n in scene.objects})
        for upd in twin.history[self._history_i :]:
            self.recorder.json(
                "/twin/updates", now,
                {"source": upd.source, "t_s": upd.t_s, "values": dict(upd.values),
                 "sigma": dict(upd.sigma)},
                schema="TwinUpdate",
            )  # fmt: skip
        self._history_i = len(twin.history)

    def _tf(self, session: AnySession, now: float) -> None:
        st = session.station
        at: dict[str, FloatArray] = {}
        est = st.estimate
        if est is not None:
            at["phantom/tcp"] = est.position_m
            if est.ghost_position_m is not None:
                at["ghost/tcp"] = est.ghost_position_m
        ball = session.twin.ball
        if ball is not None:
            at[f"twin/{session.twin.ball_name}"] = ball.centre_m
        frames = {"site/ee": st.state.T_world_ee} if st.state is not None else {}
        self.recorder.tf(now, frames, p_world_frames=at)

    def _force(self, session: AnySession, now: float) -> None:
        st = session.station
        f = st.force
        if f is not None:
            measured = st.state.finger_force_n if st.state is not None else np.full(2, np.nan)
            self.recorder.force(
                now,
                virtual_finger_n=f.finger_n,
                measured_finger_n=measured,
                total_n=f.total_n,
                case=int(f.case) if f.case is not None else 0,
            )

    def _state(self, session: AnySession, now: float) -> None:
        st = session.station
        cmd = st.last_command
        if cmd is not None and cmd.seq != self._command_seq:
            self._command_seq = cmd.seq
            self.recorder.command(now, cmd)
        if st.state is not None and st.state.seq != self._state_seq:
            self._state_seq = st.state.seq
            self.recorder.site_state(now, st.state)

    # The two series are packed when the recorder writes its queue (not on this step): the
    # batch holds the rows logged after t_from_s up to t_to_s, the last one now. Rows are
    # found by time, not index: a console trims its logs' heads (after a catch_up).
    def _master_log(self, session: AnySession, now: float) -> None:
        t = session.station.log.t_s
        if not t or t[-1] <= self._log_t:
            return
        span = (self._log_t, t[-1])
        size = _batch_bytes(t, self._log_t, len(vars(session.station.log)))
        self._log_t = t[-1]
        make = functools.partial(_master_log_rows, session.station.log, *span)
        self.recorder.json_from("/master/log", now, make, schema="MasterLog", nbytes=size)

    def _truth(self, session: AnySession, now: float) -> None:
        t = session.truth.t_s
        if not t or t[-1] <= self._truth_t:
            return
        span = (self._truth_t, t[-1])
        size = _batch_bytes(t, self._truth_t, 5 + len(session.truth.objects))
        self._truth_t = t[-1]
        make = functools.partial(_truth_rows, session.truth, *span)
        self.recorder.json_from("/eval/truth", now, make, schema="Eval.truth", nbytes=size)

    def _eval_tf(self, session: AnySession, now: float) -> None:
        tr = session.truth
        if not tr.t_s:
            return
        at = {"truth/tcp": tr.tcp_m[-1]}
        for name, rows in tr.objects.items():
            at[f"truth/{name}"] = rows[-1]
        self.recorder.tf(now, {}, p_world_frames=at, topic="/eval/tf")

    def _link(self, session: AnySession, now: float) -> None:
        counters = session.link_counters()
        tau = session.station.tau_s
        self.recorder.link_stats(
            now,
            {**counters, "tau_s": tau, "delay_s": session.config.delay_s},
        )
        # A remote site tells its guard's counters on its evaluation keys only: a master
        # that does not read them (a console) has none.
        trips = counters.get("watchdog_trips")
        if isinstance(trips, int) and trips > self._watchdog:
            self.recorder.event(
                now, f"the site's watchdog held the arm ({trips} trips so far)", level="warning",
                name="site",
            )  # fmt: skip
            self._watchdog = trips
        dropped = sum(counters["master_dropped"].values())
        if dropped > self._dropped:
            self.recorder.event(
                now, f"the master dropped {dropped - self._dropped} site message(s): "
                f"{dict(counters['master_dropped'])}", level="warning", name="master",
            )  # fmt: skip
            self._dropped = dropped

    def _events(self, session: AnySession, now: float) -> None:
        events = session.station.events
        for e in events[self._events_i :]:
            self.recorder.json(
                "/master/events", now, {"name": e.name, "t_s": e.t_s, "data": dict(e.data)},
                schema="SiteEvent",
            )  # fmt: skip
            self.recorder.event(now, f"site event {e.name} {dict(e.data) or ''}", name="site")
        self._events_i = len(events)

    def _camera(self, now: float, camera: Camera) -> None:
        if camera.name not in self._cameras_done:
            self._cameras_done.add(camera.name)
            self.recorder.camera_calibration(now, camera)
            self.recorder.tf(now, {f"camera/{camera.name}": camera.T_world_camera})

    def _image(self, session: AnySession, cam: str, now: float) -> None:
        arrival, img = session.station.images[cam]
        self._images[cam] = arrival
        if cam in session.twin.scene.cameras:
            self._camera(now, session.twin.scene.camera(cam))
        if img.encoding == "raw":
            img = CameraImage.compress(img.seq, img.t_s, img.camera, img.to_array())
        fmt = "jpeg" if img.encoding == "jpeg" else "png"
        self.recorder.camera_image(now, cam, img.data, fmt=fmt)

    def _rgbd(self, session: AnySession, now: float) -> None:
        assert session.station.rgbd is not None
        arrival, frame = session.station.rgbd
        self._rgbd_t = arrival
        depth = frame.depth_m()
        K = frame.K
        intr = Intrinsics(K[0, 0], K[1, 1], K[0, 2], K[1, 2], depth.shape[1], depth.shape[0])
        self._camera(now, Camera(frame.sensor, intr, frame.T_world_sensor))
        png = CameraImage.compress(frame.seq, frame.t_s, frame.sensor, frame.rgb)
        self.recorder.camera_image(now, frame.sensor, png.data, fmt="png")
        cloud = depth_to_cloud(depth, intr, rgb=frame.rgb)
        s = self._stride
        rgb = cloud.rgb[::s] if cloud.rgb is not None else None
        self.recorder.point_cloud(
            now, cloud.points[::s], frame_id=f"camera/{frame.sensor}", rgb=rgb
        )


def _settings_json(name: str, session: AnySession, settings: MissionSettings) -> dict[str, Any]:
    out = {k: v for k, v in asdict(settings).items() if k != "out_dir"}
    out["session"] = asdict(session.config)
    out["mission"] = name
    return out


def record_session(
    name: str, session: AnySession, settings: MissionSettings, *, path: Path | None = None
) -> SessionRecording | None:
    """Start taping ``session`` to ``path`` (default ``settings.out_dir/session.mcap``) when
    ``settings.record`` and a folder are given; None otherwise (nothing is recorded)."""
    if path is None:
        if not getattr(settings, "record", False) or settings.out_dir is None:
            return None
        path = settings.out_dir / SESSION_FILE
    taps = getattr(session, "taps", None)
    if taps is None:
        _LOG.warning("this session (%s) takes no taps: it is not recorded", type(session).__name__)
        return None
    recorder = Recorder.open(
        path, metadata={"mission": name, "seed": str(settings.seed), "created_by": "teletwin"}
    )
    tape = SessionRecording(
        recorder, mission=name, settings=_settings_json(name, session, settings)
    )
    port = getattr(settings, "foxglove_port", None)
    if port is not None and recorder.active:
        port = recorder.serve(port)
        _LOG.warning("%s: Foxglove live view on ws://127.0.0.1:%d", name, port)
    taps.append(tape)
    return tape


def _tapes(session: AnySession) -> list[SessionRecording]:
    return [t for t in getattr(session, "taps", ()) if isinstance(t, SessionRecording)]


def publish(session: AnySession, topic: str, data: Mapping[str, Any]) -> None:
    """Put a result on ``topic`` of every recording of ``session`` (none: nothing)."""
    for tape in _tapes(session):
        tape.publish(topic, session.now_s, data)


def finish_run(
    session: AnySession, results: Mapping[str, Any], end: Mapping[str, Any]
) -> RunRecord:
    """What the final metrics are computed from, live — and recorded, so that a replay
    computes them from the same values.

    Args:
        results: the metrics the mission computed so far (recorded as they stand).
        end: the end-of-run snapshot the final section reads (JSON-able scalars, dicts).
    """
    for tape in _tapes(session):
        tape.finish(session, results, end)
    return RunRecord(
        truth=session.truth.arrays(),
        master=session.station.log.arrays(),
        events=tuple((e.name, float(e.t_s)) for e in session.station.events),
        end=dict(end),
    )


# ----------------------------------------------------------------------- reading back
@dataclass(frozen=True)
class LoadedRun:
    """A recorded run, as far as its file goes.

    Attributes:
        mission: the mission's name.
        settings: the run's settings as recorded.
        results: the metrics computed before the final section, or None (not reached).
        run: the final section's inputs, or None when the run did not get there.
        recording: the file's channels, counts and how far it could be read.
    """

    mission: str
    settings: dict[str, Any]
    results: dict[str, Any] | None
    run: RunRecord | None
    recording: Recording = field(repr=False)


def _concat(parts: list[FloatArray]) -> FloatArray:
    if not parts:
        return np.asarray([], dtype=np.float64)
    return np.concatenate(parts, axis=0)


def _series(rec: Recording, topic: str) -> dict[str, FloatArray]:
    cols: dict[str, list[FloatArray]] = {}
    for _t, msg in rec.json(topic):
        for k, v in msg.items():
            cols.setdefault(k, []).append(_unpack(v))
    return {k: _concat(v) for k, v in cols.items()}


def load_run(path: str | Path) -> LoadedRun:
    """Read a session recording back.

    Raises:
        RecordError: not a recording, or not one of a mission run.
    """
    rec = read_recording(path)
    head = rec.last("/mission/settings")
    meta = rec.metadata.get(PROFILE, {})
    if head is not None:
        mission, settings = str(head["mission"]), json.loads(head["json"])
    elif "mission" in meta:  # cut short before its first chunk: the metadata says what it is
        mission, settings = meta["mission"], {"seed": int(meta.get("seed", 0))}
    else:
        raise RecordError(f"{path} is not a recording of a teletwin mission (no /mission/settings)")
    results_msg, end_msg = rec.last("/mission/results"), rec.last("/mission/end")
    results = json.loads(results_msg["json"]) if results_msg else None
    run = None
    if end_msg is not None:
        events = tuple((m["name"], float(m["t_s"])) for _t, m in rec.json("/master/events"))
        run = RunRecord(
            truth=_series(rec, "/eval/truth"),
            master=_series(rec, "/master/log"),
            events=events,
            end=json.loads(end_msg["json"]),
        )
    return LoadedRun(mission, settings, results, run, rec)


def noting(
    tape: SessionRecording | None, session: AnySession, say: Callable[[str], Any]
) -> Callable[[str], Any]:
    """``say`` that also records each progress line as an event of ``tape``."""
    if tape is None:
        return say

    def note(text: str) -> Any:
        tape.note(session.now_s, text)
        return say(text)

    return note
