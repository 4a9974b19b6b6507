"""The session recorder: typed channels streamed to one MCAP file (Foxglove SDK writer).

A :class:`Recorder` owns a Foxglove :class:`~foxglove.Context` of its own (no global state)
and the MCAP writer on it: chunked, zstd- or lz4-compressed chunks of at most
``chunk_size_bytes``, so memory stays bounded however long the session. Every
``flush_period_s`` of wall time (default 0.8 s) the queued messages are written and the open
chunk is closed and written through to the operating system, so a process killed with
SIGKILL loses at most the messages of the last period (≤ 1 s) — the kernel keeps what was
written; the file only lacks its summary, which the ``mcap`` library's linear reader does
without (see :mod:`teletwin.record.reader`).

Cheap calls, the work off the caller's thread. A call hands its values over (references:
frozen results, fresh arrays) and returns; the message is built (Foxglove's message objects,
JSON text) and written later, in the order of the calls, with the log times the calls gave.
A real-time loop has :meth:`Recorder.build_in_background` do that on a thread of the
recorder's own, a stage at a time with the GIL released between stages, and the flush too
(the chunk compressed by zstd's worker, GIL released): the loop's steps then only queue, and
never pay for the queue's building or the chunk's compression (``bench/README.md``, section
recording). A message whose build is long comes in stages: :meth:`Recorder.json_from`'s
``make`` may be a generator that yields between parts of its work. Without the thread the
queue is built and written whole with each flush, or once it holds ``max_pending`` messages
or about half of ``chunk_size_bytes``, on the caller's thread. What is handed over must not be
changed afterwards (the queue reads it later): frozen messages and poses, fresh arrays; a
mapping given to :meth:`Recorder.json` is encoded at once unless the caller says ``defer``.

A disk that fills up, a folder that cannot be written or any other I/O error stops the
recording: one message on the ``teletwin.record`` logger says which file and why, and every
later call returns at once — the session it records goes on. :meth:`Recorder.disabled` is a
recorder that records nothing (each call one attribute test).

Topics and schemas. Where Foxglove has a well-known schema the channel uses it
(``foxglove.FrameTransforms`` on ``/tf``, ``foxglove.SceneUpdate``, ``foxglove.CompressedImage``,
``foxglove.CameraCalibration``, ``foxglove.PointCloud``, ``foxglove.Log`` on ``/events``);
teletwin's own values are JSON with a JSON schema titled ``teletwin.<Name>``. A non-finite
number is recorded as ``null`` (JSON has no NaN) and read back as NaN. The site's ground
truth goes on ``/eval/...`` topics only.
"""

from __future__ import annotations

import json
import logging
import math
import threading
import time
import types
from collections import deque
from collections.abc import Callable, Generator, Mapping, Sequence
from pathlib import Path
from typing import Any, BinaryIO, Literal

import foxglove
import numpy as np
import numpy.typing as npt
from foxglove.channels import (
    CameraCalibrationChannel,
    CompressedImageChannel,
    FrameTransformsChannel,
    LogChannel,
    PointCloudChannel,
    SceneUpdateChannel,
)
from foxglove.mcap import MCAPCompression, MCAPWriteOptions
from foxglove.messages import Log, LogLevel

from teletwin.camera import Camera
from teletwin.clock import Clock, WallClock
from teletwin.errors import RecordError
from teletwin.geometry import SE3
from teletwin.link import Command, SiteState
from teletwin.record.foxglove_messages import (
    camera_calibration,
    compressed_image,
    frame_transforms,
    point_cloud,
    scene_update,
    timestamp,
)
from teletwin.scene import Geom

__all__ = ["PROFILE", "Recorder", "jsonable"]

_LOG = logging.getLogger("teletwin.record")

PROFILE = "teletwin"
# While a live view is served, the queue is written at least this often (s), so that the
# Foxglove app sees each message within it; the chunks are still flushed at flush_period_s.
LIVE_PERIOD_S = 0.1
# Recorder.build_in_background's thread builds stages for HOLD_S (s) at most (the stage
# that passes it is finished; a stage takes ≈ 10–40 µs), then sleeps YIELD_S (s, the GIL
# released), IDLE_S when nothing is queued. It polls rather than being woken by the calls:
# measured, waking it at each message put costs the loop more (bench recording). A 1 kHz
# loop taped at the default rates queues ≈ 0.45 messages a step.
HOLD_S = 40e-6
YIELD_S = 50e-6
IDLE_S = 1e-3
# With the thread, a call that queues a message leaves the flush to it unless the flush is
# this late (s): kill -9 still loses < 1 s if the thread falls behind.
PACED_GRACE_S = 0.05
# The thread's flush first writes the messages queued at least this long ago (s), so that
# none waits in the queue past the next flush if it falls behind.
STALE_S = 0.05
# How long close() waits for the thread to end (s): a stage or a flush takes ms.
THREAD_WAIT_S = 10.0
Level = Literal["debug", "info", "warning", "error"]
_LEVELS = {
    "debug": LogLevel.Debug,
    "info": LogLevel.Info,
    "warning": LogLevel.Warning,
    "error": LogLevel.Error,
}


def jsonable(value: Any) -> Any:
    """``value`` with numpy arrays and scalars as lists and floats, non-finite as None."""
    if isinstance(value, np.ndarray):
        out = value.tolist()
        if value.dtype.kind == "f" and not np.isfinite(value).all():
            return jsonable(out)
        return out
    if isinstance(value, float | np.floating):
        v = float(value)
        return v if math.isfinite(v) else None
    if isinstance(value, np.integer | np.bool_):
        return value.item()
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    return value


# What the SDK's writer may raise: I/O errors, its RuntimeError, and a Rust panic, which
# PyO3 raises as PanicException — a BaseException, so it is caught as one and anything
# that is an interrupt is raised again (see _reraise_interrupts).
_WRITER_ERRORS = (BaseException,)


def _reraise_interrupts(exc: BaseException) -> BaseException:
    """``exc`` itself, unless it is an interrupt or an exit: those are raised again."""
    if isinstance(exc, KeyboardInterrupt | SystemExit | GeneratorExit):
        raise exc
    return exc


def _plain(value: Any) -> Any:
    """``json.dumps``'s ``default``: numpy arrays and scalars as lists and numbers."""
    if isinstance(value, np.ndarray | np.generic):
        return value.tolist()
    if isinstance(value, Mapping):
        return dict(value)
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


class _GuardedFile:
    """The file the Rust writer writes through; remembers the first OSError.

    It keeps the file position itself. After a failed write it goes on as if every write
    and seek succeeded (nothing more reaches the disk): the writer's own bookkeeping stays
    consistent — it checks positions, and panics on a file that lost bytes — and the
    recorder, seeing :attr:`error` after the call, stops with its own single message.
    """

    def __init__(self, raw: BinaryIO) -> None:
        self.raw = raw
        self.error: OSError | None = None
        self._pos = 0
        self._end = 0

    def _failed(self, exc: OSError) -> None:
        self.error = self.error or exc

    def write(self, data: bytes | bytearray) -> int:
        n = len(data)
        if self.error is None:
            try:
                got = self.raw.write(data)
                n = n if got is None else int(got)
            except OSError as exc:
                self._failed(exc)
        self._pos += n
        self._end = max(self._end, self._pos)
        return n

    def seek(self, offset: int, whence: int = 0) -> int:
        base = (0, self._pos, self._end)[whence]
        target = base + offset
        if self.error is None:
            try:
                target = self.raw.seek(offset, whence)
            except OSError as exc:
                self._failed(exc)
        self._pos = target
        return target

    def flush(self) -> None:
        if self.error is None:
            try:
                self.raw.flush()
            except OSError as exc:
                self._failed(exc)


def _schema(name: str) -> dict[str, Any]:
    return {"title": f"teletwin.{name}", "type": "object"}


def _json_bytes(data: Mapping[str, Any]) -> bytes:
    try:  # the C encoder, numpy arrays by _plain; NaN (rare) takes the slow path
        text = json.dumps(data, default=_plain, allow_nan=False)
    except ValueError:
        text = json.dumps(jsonable(data), allow_nan=False)
    return text.encode()


def _json_size(data: Mapping[str, Any]) -> int:
    """About the size of ``data``'s JSON text, bytes: its arrays' (≈ 2.5 characters a byte
    of float64) and 256 for the rest."""
    n = 256
    for v in data.values():
        if isinstance(v, np.ndarray):
            n += int(2.5 * v.nbytes)
    return n


# What json_from's make returns: the mapping or its JSON text, or a generator of stages that
# returns one of them.
Made = Mapping[str, Any] | bytes
Make = Callable[[], Made | Generator[None, None, Made]]


def _made_json_bytes(make: Make) -> Generator[None, None, bytes]:
    """The JSON text of ``make()``, in ``make``'s stages when it is a generator."""
    data = make()
    if isinstance(data, Generator):
        data = yield from data
    return data if isinstance(data, bytes) else _json_bytes(data)


def _site_state_bytes(state: SiteState) -> bytes:
    return _json_bytes(
        {
            "seq": state.seq,
            "stamp_s": state.t_s,
            "q_rad": state.q_rad.tolist(),
            "qd_rad_per_s": state.qd_rad_per_s.tolist(),
            "wxyz_xyz_world_ee": state.T_world_ee.wxyz_xyz.tolist(),
            "gripper_opening_m": state.gripper_opening_m,
            "finger_force_n": state.finger_force_n.tolist(),
            "wrist_wrench_n_nm": state.wrist_wrench_n_nm.tolist(),
            "task_state": dict(state.task_state),
            "executed_command_seq": state.executed_command_seq,
            "holding": state.holding,
        }
    )


def _command_bytes(cmd: Command) -> bytes:
    return _json_bytes(
        {
            "seq": cmd.seq,
            "t_s": cmd.t_s,
            "expires_s": cmd.expires_s,
            "wxyz_xyz_world_target": cmd.T_world_ee_target.wxyz_xyz.tolist(),
            "gripper_target_m": cmd.gripper_target_m,
            "gripper_force_n": cmd.gripper_force_n,
            "mode": cmd.mode,
        }
    )


def _force_bytes(
    virtual_finger_n: npt.ArrayLike, measured_finger_n: npt.ArrayLike, total_n: npt.ArrayLike,
    case: int,
) -> bytes:  # fmt: skip
    return _json_bytes(
        {
            "virtual_finger_n": np.asarray(virtual_finger_n, dtype=np.float64).tolist(),
            "measured_finger_n": np.asarray(measured_finger_n, dtype=np.float64).tolist(),
            "total_n": np.asarray(total_n, dtype=np.float64).tolist(),
            "case": case,
        }
    )


def _same(msg: Any) -> Any:
    return msg


def _log_message(t_s: float, text: str, level: Level, name: str) -> Log:
    return Log(timestamp=timestamp(t_s), level=_LEVELS[level], message=text, name=name)


def _image_message(t_s: float, camera: str, data: bytes, fmt: Literal["png", "jpeg"]) -> Any:
    return compressed_image(t_s, data, fmt=fmt, frame_id=f"camera/{camera}")


def _scene_message(
    t_s: float,
    geoms: Sequence[Geom],
    prefix: str,
    rgba: tuple[float, float, float, float] | None,
) -> Any:
    return scene_update(t_s, geoms, prefix=prefix, rgba=rgba)


def _tf_message(t_s: float, T: Mapping[str, SE3], p: Mapping[str, npt.ArrayLike] | None) -> Any:
    return frame_transforms(t_s, T, p_parent_child=p)


# A queued message: topic, log time s, the function that builds the message (or returns a
# generator of its stages that returns it), its arguments, about its size in bytes, the
# wall time it was queued at (s).
_Pending = tuple[str, float, Callable[..., Any], tuple[Any, ...], int, float]


class Recorder:
    """One session's recording.

    Args:
        file: a writable, seekable binary file the recording is written to (the recorder
            closes it); None: a recorder that records nothing.
        where: the file's name in messages (its path).
        wall: the wall clock flushes are timed on (tests inject one).
        flush_period_s: wall time between flushes, s, in (0, 1]: SIGKILL loses at most
            this much.
        compression: chunk compression.
        chunk_size_bytes: a chunk is written out once it holds this much (uncompressed).
        metadata: ``teletwin`` metadata record written at the start (strings).
        max_pending: the queue is written once it holds this many messages, or about
            half of ``chunk_size_bytes`` (between flushes): what it holds is so bounded.

    Attributes:
        stopped: why recording stopped early (an I/O error), else None.
        counts: topic → messages written so far (queued ones not yet).
        live_port: the live view's port on 127.0.0.1 (:meth:`serve`), else None.
    """

    def __init__(
        self,
        file: BinaryIO | None,
        *,
        where: str = "<stream>",
        wall: Clock | None = None,
        flush_period_s: float = 0.8,
        compression: Literal["zstd", "lz4"] = "zstd",
        chunk_size_bytes: int = 1 << 20,
        metadata: Mapping[str, str] | None = None,
        max_pending: int = 1024,
    ) -> None:
        if not (math.isfinite(flush_period_s) and 0.0 < flush_period_s <= 1.0):
            raise RecordError(f"flush_period_s must be in (0, 1] s, got {flush_period_s!r}")
        if compression not in ("zstd", "lz4"):
            raise RecordError(f"compression must be zstd or lz4, got {compression!r}")
        if not (isinstance(max_pending, int) and max_pending >= 1):
            raise RecordError(f"max_pending must be an int >= 1, got {max_pending!r}")
        self.where = where
        self.stopped: str | None = None
        self._live = file is not None
        self._wall = wall or WallClock()
        self._period_s = float(flush_period_s)
        self._next_flush_s = -math.inf
        self._next_write_s = math.inf  # serving a live view: the queue written this often
        self._channels: dict[str, Any] = {}
        self._server: Any = None
        self.live_port: int | None = None
        self.counts: dict[str, int] = {}
        self._pending: deque[_Pending] = deque()
        self._staged: Generator[None, None, Any] | None = None  # the head's build, begun
        self._pending_bytes = 0
        self._late_s = 0.0  # how late the flush may be at a call: PACED_GRACE_S once paced
        self._max_pending = max_pending
        # half a chunk: the queue and the writer's open chunk hold < 2 chunks together
        self._max_pending_bytes = max(1, int(chunk_size_bytes) // 2)
        # build_in_background: the thread, and the lock every use of the writer holds.
        self._thread: threading.Thread | None = None
        self._closing = False
        self._lock = threading.RLock()
        # The thread flushes at half a chunk too: a chunk closed by a log() call would be
        # compressed while that call holds the GIL.
        self._logged_bytes = 0  # about what was logged since the last flush
        self._flush_bytes = max(1, int(chunk_size_bytes) // 2)
        if file is None:
            return
        self._file = _GuardedFile(file)
        self._context = foxglove.Context()
        options = MCAPWriteOptions(
            compression=MCAPCompression.Zstd if compression == "zstd" else MCAPCompression.Lz4,
            profile=PROFILE,
            chunk_size=int(chunk_size_bytes),
            # zstd's own worker compresses a chunk when it is closed, with the GIL
            # released, not the log() calls (build_in_background: on the thread).
            compression_threads=1,
        )
        try:
            self._writer = foxglove.open_mcap(
                self._file, context=self._context, writer_options=options
            )
            if metadata:
                self._writer.write_metadata(PROFILE, {str(k): str(v) for k, v in metadata.items()})
            self._writer.flush()  # header and metadata on disk at once: a file killed early
        except _WRITER_ERRORS as exc:  # still says what it is
            self._stop(self._file.error or _reraise_interrupts(exc))
            return
        if self._file.error is not None:
            self._stop(self._file.error)
            return
        self._next_flush_s = self._wall.now_s() + self._period_s

    # ------------------------------------------------------------------ lifecycle
    @classmethod
    def open(cls, path: str | Path, **options: Any) -> Recorder:
        """A recorder writing to ``path`` (its folder created); one that records nothing,
        with :attr:`stopped` saying why, when the file cannot be created."""
        path = Path(path)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            raw = open(path, "wb")  # noqa: SIM115 - the recorder owns and closes it
        except OSError as exc:
            rec = cls(None, where=str(path), **options)
            rec._stop(exc)
            return rec
        return cls(raw, where=str(path), **options)

    @classmethod
    def disabled(cls) -> Recorder:
        """A recorder that records nothing and costs one attribute test per call."""
        return cls(None, where="<disabled>")

    @property
    def active(self) -> bool:
        """True while messages are being recorded."""
        return self._live

    def serve(self, port: int = 8765) -> int:
        """Stream every message live to the Foxglove app too: the SDK's WebSocket server on
        127.0.0.1 (never another interface). Returns the port (``port`` 0: a free one).
        While it serves, the queue is written every ``LIVE_PERIOD_S`` (0.1 s) of wall time:
        the app sees each message within that.

        Raises:
            RecordError: the recorder records nothing, or the port cannot be bound.
        """
        if not self._live:
            raise RecordError(f"no live view of {self.where}: it is not recording")
        if not (isinstance(port, int) and 0 <= port <= 65535):
            raise RecordError(f"the Foxglove port must be 0 to 65535, got {port!r}")
        try:
            with self._lock:
                self._server = foxglove.start_server(
                    name="teletwin", host="127.0.0.1", port=port, context=self._context
                )
        except RuntimeError as exc:
            raise RecordError(f"cannot serve the live view on 127.0.0.1:{port}: {exc}") from exc
        self.live_port = int(self._server.port)
        self._next_write_s = self._wall.now_s() + LIVE_PERIOD_S
        return self.live_port

    def _stop_server(self) -> None:
        server, self._server = self._server, None
        self._next_write_s = math.inf
        if server is not None:
            server.stop()

    def drain(self) -> None:
        """Build and write every queued message now (the open chunk stays open): before
        the values they were handed over from change (a log whose head is trimmed)."""
        with self._lock:
            if self._live and self._pending:
                self._write_pending()

    def build_in_background(self) -> None:
        """From now on build and write the queued messages, and flush the file, on a thread
        of the recorder's own: for a real-time loop, whose calls then only queue.

        The thread builds stages of messages for ``HOLD_S`` (40 µs) and sleeps ``YIELD_S``
        (the GIL released; ``IDLE_S``, 1 ms, with nothing queued), so that the loop's
        thread, when it wants the GIL back, waits for about that at most; it mostly works
        while the loop does not need the GIL (a sleep until its next tick, MuJoCo's step).
        It flushes every ``flush_period_s`` and at half a chunk; the flush compresses the
        chunk in zstd's own worker with the GIL released. Messages queued ``STALE_S`` ago
        or more are written before each flush (kill -9 still loses < 1 s). A call that
        queues a message writes the queue itself only when the thread falls far behind
        (``max_pending`` messages, about half a chunk, or the flush ``PACED_GRACE_S``
        late). Calling it again does nothing; :meth:`close` ends the thread.
        """
        if not self._live or self._thread is not None:
            return
        self._late_s = PACED_GRACE_S
        self._thread = threading.Thread(
            target=self._run_background, name=f"teletwin-record {self.where}", daemon=True
        )
        self._thread.start()

    def _run_background(self) -> None:
        wall, pending, lock = self._wall, self._pending, self._lock
        while not self._closing:
            with lock:
                if not self._live:
                    return
                start_s = wall.now_s()
                while pending and self._live:
                    self._build_stage()
                    if wall.now_s() - start_s >= HOLD_S:
                        break
                now = wall.now_s()
                if self._server is not None:
                    self._next_write_s = now + LIVE_PERIOD_S
                if now >= self._next_flush_s or self._logged_bytes >= self._flush_bytes:
                    stale_s = now - STALE_S
                    while pending and pending[0][5] <= stale_s and self._live:
                        self._build_stage()
                    self._next_flush_s = now + self._period_s  # first: a call sees it
                    self._flush_writer()
            time.sleep(YIELD_S if pending else IDLE_S)

    def _end_background(self) -> bool:
        """End the background thread (it finishes its stage or flush first); True when it
        ended within ``THREAD_WAIT_S``."""
        thread, self._thread = self._thread, None
        if thread is None or thread is threading.current_thread():
            return True
        self._closing = True
        thread.join(THREAD_WAIT_S)
        if thread.is_alive():
            _LOG.error(
                "recording to %s stopped: its thread did not end within %.0f s", self.where,
                THREAD_WAIT_S,
            )  # fmt: skip
            return False
        return True

    def flush(self) -> None:
        """Write the queued messages and the open chunk out now."""
        with self._lock:
            if not self._live:
                return
            self._write_pending()
            if self._live:
                self._flush_writer()
                self._next_flush_s = self._wall.now_s() + self._period_s

    def _flush_writer(self) -> None:
        self._logged_bytes = 0
        try:
            self._writer.flush()
        except _WRITER_ERRORS as exc:
            self._stop(self._file.error or _reraise_interrupts(exc))
            return
        if self._file.error is not None:
            self._stop(self._file.error)

    def close(self) -> None:
        """Finish the file (summary, footer) and close it; later calls record nothing."""
        if not self._end_background():  # its file hangs: leave the writer to it
            self._live = False
            self.stopped = self.stopped or "RecordError: the recorder's thread did not end"
            return
        with self._lock:
            self._stop_server()
            if not self._live:
                return
            self._write_pending()
            if not self._live:
                return
            try:
                self._writer.close()
                self._file.raw.close()
            except _WRITER_ERRORS as exc:
                self._stop(self._file.error or _reraise_interrupts(exc))
                return
            if self._file.error is not None:
                self._stop(self._file.error)
                return
            self._live = False
            self._channels.clear()

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _stop(self, exc: BaseException) -> None:
        """Stop recording after an I/O error: one message, the file closed as far as it goes."""
        was_live, self._live = self._live, False
        self._closing = True
        self._channels.clear()
        self._pending.clear()
        self._pending_bytes = 0
        staged, self._staged = self._staged, None
        if staged is not None:
            staged.close()
        if self.stopped is None:
            self.stopped = f"{type(exc).__name__}: {exc}"
            _LOG.error(
                "recording to %s stopped: %s; the session goes on without a recording",
                self.where,
                self.stopped,
            )
        self._stop_server()
        if not was_live:
            return
        writer = getattr(self, "_writer", None)
        for close in (writer.close if writer is not None else None, self._file.raw.close):
            try:
                if close is not None:
                    close()
            except _WRITER_ERRORS as exc:
                _reraise_interrupts(exc)  # else reported above; the file ends where the disk did

    # ------------------------------------------------------------------ writing
    def _put(
        self,
        topic: str,
        t_s: float,
        kind: Any,
        schema: str,
        build: Callable[..., Any],
        args: tuple[Any, ...],
        nbytes: int = 256,
    ) -> None:
        """Queue a message (``nbytes``: about its size); write the queue when it is full,
        flush when the period is up."""
        if not 0.0 <= t_s < math.inf:
            raise RecordError(f"a recorded time must be finite and >= 0 s, got {t_s!r} ({topic})")
        if topic not in self._channels:  # at once: a live view advertises it now
            with self._lock:  # the writer may take the channel in (not during a flush)
                if not self._live:
                    return
                if kind is None:
                    ch = foxglove.Channel(topic, schema=_schema(schema), context=self._context)
                else:
                    ch = kind(topic, context=self._context)
                self._channels[topic] = ch
        now = self._wall.now_s()
        self._pending.append((topic, t_s, build, args, nbytes, now))
        self._pending_bytes += nbytes
        late = self._late_s
        if now >= self._next_flush_s + late:
            self.flush()
        elif (
            len(self._pending) >= self._max_pending
            or self._pending_bytes >= self._max_pending_bytes
            or now >= self._next_write_s + late
        ):
            with self._lock:
                self._write_pending()

    def _write_pending(self) -> None:
        """Build the queued messages and hand them to the writer, in the order queued (the
        caller holds the lock)."""
        if self._server is not None:
            self._next_write_s = self._wall.now_s() + LIVE_PERIOD_S
        while self._pending and self._live:
            self._build_stage()

    def _build_stage(self) -> None:
        """One stage of building the oldest queued message, and the message written when it
        was its last (the caller holds the lock)."""
        topic, t_s, build, args, nbytes, _queued_s = self._pending[0]
        msg: Any = None
        try:
            if self._staged is None:
                msg = build(*args)
                if isinstance(msg, types.GeneratorType):  # a build in stages: begun
                    self._staged = msg
            if self._staged is not None:
                try:
                    next(self._staged)
                    return
                except StopIteration as done:
                    msg = done.value
        except Exception as exc:  # a bad value handed over: that message only, loudly
            self._unqueue(nbytes)
            _LOG.error(
                "recording to %s: the message on %s at %.3f s is left out: %s",
                self.where, topic, t_s, exc,
            )  # fmt: skip
            return
        self._unqueue(nbytes)
        try:
            self._channels[topic].log(msg, log_time=round(t_s * 1e9))
        except _WRITER_ERRORS as exc:
            self._stop(self._file.error or _reraise_interrupts(exc))
            return
        if self._file.error is not None:  # a chunk write inside log() failed
            self._stop(self._file.error)
            return
        self.counts[topic] = self.counts.get(topic, 0) + 1
        self._logged_bytes += nbytes

    def _unqueue(self, nbytes: int) -> None:
        self._pending.popleft()
        self._staged = None
        self._pending_bytes -= nbytes

    def json(
        self,
        topic: str,
        t_s: float,
        data: Mapping[str, Any],
        *,
        schema: str,
        defer: bool = False,
    ) -> None:
        """``data`` (JSON-able, numpy allowed) on ``topic``, schema ``teletwin.<schema>``.

        Args:
            defer: encode it when the queue is written, not now — for ``data`` built for
                this call from values nobody changes afterwards (frozen messages, fresh
                arrays); by default it is encoded now, so later changes do not reach it.
        """
        if not self._live:
            return
        if defer:
            self._put(topic, t_s, None, schema, _json_bytes, (data,), _json_size(data))
        else:
            text = _json_bytes(data)
            self._put(topic, t_s, None, schema, _same, (text,), 256 + len(text))

    def json_from(
        self,
        topic: str,
        t_s: float,
        make: Make,
        *,
        schema: str,
        nbytes: int = 256,
    ) -> None:
        """The JSON of ``make()`` on ``topic`` at ``t_s``: ``make`` is called when the
        message is built (within a flush period, or at :meth:`drain`), so that the work of
        building a large message is not done now. It returns the mapping or its JSON text
        (bytes), or is a generator that yields between parts of that work and returns one
        of them: the background thread does one part a stage. ``nbytes``: about its size."""
        if self._live:
            self._put(topic, t_s, None, schema, _made_json_bytes, (make,), nbytes)

    def tf(
        self,
        t_s: float,
        T_world_frames: Mapping[str, SE3],
        *,
        p_world_frames: Mapping[str, npt.ArrayLike] | None = None,
        topic: str = "/tf",
    ) -> None:
        """Frame poses in the world: ``/tf`` for the twin, the phantom, the ghost and the
        measured robot; ``/eval/tf`` for the site's ground truth. ``p_world_frames``: frames
        known by their position alone (unrotated), metres."""
        if not self._live or not (T_world_frames or p_world_frames):
            return
        args = (t_s, T_world_frames, p_world_frames)
        self._put(topic, t_s, FrameTransformsChannel, "", _tf_message, args)

    def site_state(self, t_s: float, state: SiteState, *, topic: str = "/site/state") -> None:
        """The site's measured state as the master received it (site stamp in the message)."""
        if self._live:
            self._put(topic, t_s, None, "SiteState", _site_state_bytes, (state,))

    def command(self, t_s: float, cmd: Command, *, topic: str = "/master/command") -> None:
        """A command the master sent."""
        if self._live:
            self._put(topic, t_s, None, "Command", _command_bytes, (cmd,))

    def force(
        self,
        t_s: float,
        *,
        virtual_finger_n: npt.ArrayLike,
        measured_finger_n: npt.ArrayLike,
        total_n: npt.ArrayLike,
        case: int,
        topic: str = "/master/force",
    ) -> None:
        """Virtual (twin) and measured (site) force per finger, N; the hand's net force, N;
        Zhu's contact case (1–4, 0 without a ball)."""
        if self._live:
            args = (virtual_finger_n, measured_finger_n, total_n, int(case))
            self._put(topic, t_s, None, "Force", _force_bytes, args)

    def link_stats(
        self, t_s: float, stats: Mapping[str, Any], *, topic: str = "/link/stats"
    ) -> None:
        """Link counters: delays, drops by reason, τ estimate — a mapping built for the
        call (``Session.link_counters()``): it is encoded when the queue is written."""
        if self._live:
            self.json(topic, t_s, stats, schema="LinkStats", defer=True)

    def calibration(
        self, t_s: float, result: Mapping[str, Any], *, topic: str = "/calibration"
    ) -> None:
        """A calibration result in full (``CalibrationResult.to_json()`` and its clicks)."""
        if self._live:
            self.json(topic, t_s, result, schema="Calibration")

    def evaluation(
        self, name: str, t_s: float, data: Mapping[str, Any], *, defer: bool = False
    ) -> None:
        """Ground truth or its evaluation on ``/eval/<name>`` (never read by master logic);
        ``defer`` as for :meth:`json`."""
        if self._live:
            self.json(f"/eval/{name}", t_s, data, schema=f"Eval.{name}", defer=defer)

    def series(
        self,
        topic: str,
        t_s: float,
        columns: Mapping[str, Sequence[Any] | npt.ArrayLike],
        *,
        schema: str,
    ) -> None:
        """Rows of a time series since the last message, as columns of equal length."""
        if not self._live:
            return
        self.json(topic, t_s, {k: np.asarray(v) for k, v in columns.items()}, schema=schema)

    def event(
        self,
        t_s: float,
        text: str,
        *,
        level: Level = "info",
        name: str = "teletwin",
        topic: str = "/events",
    ) -> None:
        """A line of the session's log: mission steps, watchdog trips, site lost (foxglove.Log)."""
        if not self._live:
            return
        if level not in _LEVELS:
            raise RecordError(f"an event's level is one of {sorted(_LEVELS)}, got {level!r}")
        self._put(topic, t_s, LogChannel, "", _log_message, (t_s, text, level, name))

    def camera_image(
        self, t_s: float, camera: str, data: bytes, *, fmt: Literal["png", "jpeg"]
    ) -> None:
        """A compressed camera image on ``/site/camera/<camera>/image``."""
        if not self._live:
            return
        if fmt not in ("png", "jpeg"):
            raise RecordError(f"a compressed image is png or jpeg, got {fmt!r}")
        topic = f"/site/camera/{camera}/image"
        args = (t_s, camera, data, fmt)
        nbytes = 256 + len(data)
        self._put(topic, t_s, CompressedImageChannel, "", _image_message, args, nbytes)

    def camera_calibration(self, t_s: float, camera: Camera) -> None:
        """The camera's model on ``/site/camera/<name>/calibration``."""
        if not self._live:
            return
        topic = f"/site/camera/{camera.name}/calibration"
        self._put(topic, t_s, CameraCalibrationChannel, "", camera_calibration, (t_s, camera))

    def point_cloud(
        self,
        t_s: float,
        points_m: npt.ArrayLike,
        *,
        frame_id: str,
        rgb: npt.ArrayLike | None = None,
        topic: str = "/site/rgbd/cloud",
    ) -> None:
        """An (N, 3) cloud in ``frame_id`` with optional (N, 3) uint8 colours (built now:
        the arrays are packed at once, and a wrong shape is refused here)."""
        if not self._live:
            return
        msg = point_cloud(t_s, points_m, frame_id=frame_id, rgb=rgb)
        nbytes = 256 + 16 * int(np.shape(points_m)[0])  # at most 16 bytes a point
        self._put(topic, t_s, PointCloudChannel, "", _same, (msg,), nbytes)

    def scene(
        self,
        t_s: float,
        geoms: Sequence[Geom],
        *,
        topic: str = "/twin/scene",
        prefix: str = "twin",
        rgba: tuple[float, float, float, float] | None = None,
    ) -> None:
        """The twin (or any set of solids) as a SceneUpdate of primitives with colours."""
        if not self._live:
            return
        args = (t_s, tuple(geoms), prefix, rgba)
        self._put(topic, t_s, SceneUpdateChannel, "", _scene_message, args)
