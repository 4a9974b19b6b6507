"""The recorder, checked with the independent ``mcap`` reader (not the Foxglove SDK's writer).

Files are read with :func:`mcap.reader.make_reader` (its summary: schemas, channels, counts,
chunk compression) and, for files cut short, with the library's linear
:class:`~mcap.reader.NonSeekingReader`, which is what ``make_reader`` gives for a stream.
"""

from __future__ import annotations

import errno
import io
import logging
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, make_reader

from teletwin.clock import SimClock
from teletwin.errors import RecordError
from teletwin.geometry import SE3
from teletwin.record import Recorder
from teletwin.scene import load_world


def _summary(path: Path):
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    return summary


def _topics(path: Path) -> dict[str, tuple[str, int]]:
    """topic → (schema name, message count) from the file's summary."""
    s = _summary(path)
    assert s.statistics is not None
    return {
        c.topic: (s.schemas[c.schema_id].name, s.statistics.channel_message_counts.get(c.id, 0))
        for c in s.channels.values()
    }


def _linear(path: Path) -> list[tuple[str, bytes]]:
    """(topic, data) of every message the linear reader gets to before the file breaks."""
    out = []
    with open(path, "rb") as f:
        try:
            for _schema, channel, message in NonSeekingReader(f).iter_messages(
                log_time_order=False
            ):
                out.append((channel.topic, message.data))
        except McapError:
            pass  # a file without its footer ends in a broken record
    return out


def test_every_channel_has_its_foxglove_schema_and_its_count(tmp_path):
    world = load_world("space-ball")
    path = tmp_path / "s.mcap"
    cam = world.scene.camera(next(iter(world.scene.cameras)))
    with Recorder.open(path) as rec:
        for k in range(50):
            t = 0.01 * k
            rec.tf(
                t, {"twin/ball": SE3.from_translation([0.1, 0.0, t]), "site/tcp": SE3.identity()}
            )
            rec.tf(t, {"ball": SE3.identity()}, topic="/eval/tf")
            rec.force(
                t, virtual_finger_n=[1.0, 2.0], measured_finger_n=[0.9, np.nan], total_n=[0, 0, 1],
                case=4,
            )  # fmt: skip
        for k in range(5):
            rec.link_stats(0.1 * k, {"uplink": {"sent": k}})
        rec.event(0.2, "grasping")
        rec.event(0.3, "site lost", level="warning")
        rec.scene(0.0, world.scene.geoms())
        rec.camera_calibration(0.0, cam)
        rec.camera_image(0.0, cam.name, b"\x89PNG\r\n\x1a\n....", fmt="png")
        rec.point_cloud(0.0, np.zeros((7, 3)), frame_id="world", rgb=np.zeros((7, 3), np.uint8))
        rec.calibration(0.4, {"result": {"rms_px_after": 0.5}})
        rec.evaluation("truth", 0.4, {"t_s": [0.4]})
    topics = _topics(path)
    assert topics == {
        "/tf": ("foxglove.FrameTransforms", 50),
        "/eval/tf": ("foxglove.FrameTransforms", 50),
        "/master/force": ("teletwin.Force", 50),
        "/link/stats": ("teletwin.LinkStats", 5),
        "/events": ("foxglove.Log", 2),
        "/twin/scene": ("foxglove.SceneUpdate", 1),
        f"/site/camera/{cam.name}/calibration": ("foxglove.CameraCalibration", 1),
        f"/site/camera/{cam.name}/image": ("foxglove.CompressedImage", 1),
        "/site/rgbd/cloud": ("foxglove.PointCloud", 1),
        "/calibration": ("teletwin.Calibration", 1),
        "/eval/truth": ("teletwin.Eval.truth", 1),
    }
    s = _summary(path)
    assert {c.message_encoding for c in s.channels.values() if c.topic.startswith("/master")} == {
        "json"
    }
    assert {ci.compression for ci in s.chunk_indexes} == {"zstd"}
    # NaN is not JSON: it is recorded as null.
    force = [d for t, d in _linear(path) if t == "/master/force"]
    assert force[0] == b'{"virtual_finger_n": [1.0, 2.0], "measured_finger_n": [0.9, null], ' \
        b'"total_n": [0.0, 0.0, 1.0], "case": 4}'  # fmt: skip


def test_lz4_chunks_when_asked(tmp_path):
    path = tmp_path / "s.mcap"
    with Recorder.open(path, compression="lz4") as rec:
        for k in range(20):
            rec.json("/x", 0.01 * k, {"k": k}, schema="X")
    assert {ci.compression for ci in _summary(path).chunk_indexes} == {"lz4"}


def test_a_flush_every_period_of_the_injected_wall_clock(tmp_path):
    # Messages are in the file (readable without its footer) only once a flush period of
    # wall time has passed since the last flush; the recording itself is not closed.
    wall = SimClock()
    path = tmp_path / "s.mcap"
    rec = Recorder.open(path, wall=wall, flush_period_s=0.5)
    for k in range(10):
        rec.json("/x", 0.01 * k, {"k": k}, schema="X")
    assert _linear(path) == []
    wall.advance(0.49)
    rec.json("/x", 0.1, {"k": 10}, schema="X")
    assert _linear(path) == []
    wall.advance(0.01)
    rec.json("/x", 0.11, {"k": 11}, schema="X")  # 0.5 s after the start: flushed with it
    assert len(_linear(path)) == 12
    rec.json("/x", 0.12, {"k": 12}, schema="X")
    assert len(_linear(path)) == 12
    rec.close()
    assert _topics(path) == {"/x": ("teletwin.X", 13)}


def test_a_long_recording_is_streamed_to_disk_not_held(tmp_path):
    # 2000 messages of ~2.4 kB (4.8 MB) with chunks of 256 kB: before close nearly all of it
    # is on disk, so memory holds at most about a chunk.
    rng = np.random.default_rng(0)
    path = tmp_path / "s.mcap"
    rec = Recorder.open(path, compression="lz4", chunk_size_bytes=256 * 1024)
    for k in range(2000):
        rec.series("/big", 0.001 * k, {"v": rng.random(100)}, schema="Big")
    on_disk = path.stat().st_size
    rec.close()
    assert on_disk > 0.8 * path.stat().st_size
    assert _topics(path) == {"/big": ("teletwin.Big", 2000)}


# ------------------------------------------------------------------ the queue
def _linear_times(path: Path) -> list[tuple[str, int]]:
    """(topic, log time ns) of every message, in file order, by the linear reader."""
    with open(path, "rb") as f:
        return [
            (channel.topic, message.log_time)
            for _s, channel, message in NonSeekingReader(f).iter_messages(log_time_order=False)
        ]


def test_messages_are_written_in_the_order_of_the_calls_with_their_log_times(tmp_path):
    # Five channels interleaved, log times not monotonic across channels: the file holds
    # them in call order, each with the log time its call gave (ns), though built later.
    path = tmp_path / "s.mcap"
    calls = []
    with Recorder.open(path, wall=SimClock()) as rec:
        for k in range(30):
            t = 0.01 * k
            rec.tf(t, {"a": SE3.identity()})
            rec.json("/x", t + 0.005, {"k": k}, schema="X")
            rec.force(t, virtual_finger_n=[1, 2], measured_finger_n=[1, 2], total_n=[0, 0, 1],
                      case=1)  # fmt: skip
            rec.event(t + 0.001, f"line {k}")
            rec.link_stats(t + 0.002, {"k": k})
            calls += [("/tf", t), ("/x", t + 0.005), ("/master/force", t), ("/events", t + 0.001),
                      ("/link/stats", t + 0.002)]  # fmt: skip
        assert rec.counts == {}  # 150 messages queued, none written: the wall clock stood
    assert _linear_times(path) == [(topic, round(t * 1e9)) for topic, t in calls]


def test_a_message_is_built_when_the_queue_is_written(tmp_path):
    # json_from's make() runs at the flush, not at the call; json() encodes at once, so a
    # later change of its dict does not reach the file; json(defer=True) encodes at the flush.
    wall = SimClock()
    path = tmp_path / "s.mcap"
    made = []
    rec = Recorder.open(path, wall=wall, flush_period_s=0.5)
    rec.json_from("/big", 0.0, lambda: made.append(1) or {"rows": [1, 2]}, schema="Big")
    now, later = {"v": 1}, {"v": 1}
    rec.json("/now", 0.0, now, schema="V")
    rec.json("/later", 0.0, later, schema="V", defer=True)
    now["v"] = later["v"] = 2
    assert made == [] and _linear(path) == []
    wall.advance(0.5)
    rec.json("/x", 0.1, {"k": 0}, schema="X")  # the period is up: the queue is written
    assert made == [1]
    got = dict(_linear(path))
    assert got["/big"] == b'{"rows": [1, 2]}'
    assert got["/now"] == b'{"v": 1}' and got["/later"] == b'{"v": 2}'
    rec.close()


def test_the_queue_is_written_once_it_holds_max_pending_messages_or_half_a_chunk(tmp_path):
    path = tmp_path / "s.mcap"
    rec = Recorder.open(path, wall=SimClock(), max_pending=10, chunk_size_bytes=64 * 1024)
    for k in range(9):
        rec.json("/x", 0.001 * k, {"k": k}, schema="X")
    assert rec.counts == {}
    rec.json("/x", 0.009, {"k": 9}, schema="X")  # the 10th
    assert rec.counts == {"/x": 10}
    image = bytes(20_000)
    rec.camera_image(0.01, "left", image, fmt="jpeg")
    assert rec.counts == {"/x": 10}
    rec.camera_image(0.02, "left", image, fmt="jpeg")  # 40 kB queued > half a 64 kB chunk
    assert rec.counts == {"/x": 10, "/site/camera/left/image": 2}
    rec.close()
    assert _topics(path) == {
        "/x": ("teletwin.X", 10),
        "/site/camera/left/image": ("foxglove.CompressedImage", 2),
    }


def test_a_live_view_gets_the_queue_every_tenth_of_a_second(tmp_path):
    from teletwin.record.recorder import LIVE_PERIOD_S

    wall = SimClock()
    rec = Recorder.open(tmp_path / "s.mcap", wall=wall)
    try:
        rec.serve(0)
        rec.json("/x", 0.0, {"k": 0}, schema="X")
        wall.advance(0.5 * LIVE_PERIOD_S)
        rec.json("/x", 0.01, {"k": 1}, schema="X")
        assert rec.counts == {}  # queued: not yet a tenth of a second
        wall.advance(0.5 * LIVE_PERIOD_S)
        rec.json("/x", 0.02, {"k": 2}, schema="X")
        assert rec.counts == {"/x": 3}  # to the writer, so to the live view
    finally:
        rec.close()


def test_a_message_built_in_stages_is_written_whole_and_in_its_place(tmp_path):
    # json_from's make may be a generator: one part of the work a stage; the message is
    # written once it returns (a mapping or its JSON text), between the messages queued
    # before and after it.
    path = tmp_path / "s.mcap"
    parts: list[int] = []

    def staged(n: int):
        for i in range(n):
            parts.append(i)
            yield
        return {"parts": n}

    def staged_text():
        yield
        return b'{"text": true}'

    with Recorder.open(path, wall=SimClock()) as rec:
        rec.json("/x", 0.0, {"k": 0}, schema="X")
        rec.json_from("/big", 0.001, lambda: staged(3), schema="Big")
        rec.json("/x", 0.002, {"k": 1}, schema="X")
        rec.json_from("/big", 0.003, staged_text, schema="Big")
        assert parts == []  # nothing built at the calls
    assert parts == [0, 1, 2]
    assert _linear(path) == [
        ("/x", b'{"k": 0}'),
        ("/big", b'{"parts": 3}'),
        ("/x", b'{"k": 1}'),
        ("/big", b'{"text": true}'),
    ]


def _until(cond, timeout_s: float = 30.0) -> bool:
    """Poll ``cond`` until it holds (True) or ``timeout_s`` of wall time passed (False)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.005)
    return cond()


def test_in_background_the_calls_only_queue_and_the_recorders_thread_writes(tmp_path):
    # After build_in_background the calls build nothing: every message is built on the
    # recorder's own thread, in the order of the calls, none lost at close.
    path = tmp_path / "s.mcap"
    built_on: dict[int, int] = {}  # k → the thread that built it

    def make(k: int):
        built_on[k] = threading.get_ident()
        yield
        return {"k": k}

    rec = Recorder.open(path, wall=SimClock())
    rec.build_in_background()
    rec.build_in_background()  # once is enough; again does nothing
    names = [t.name for t in threading.enumerate() if t.name == f"teletwin-record {path}"]
    assert names == [f"teletwin-record {path}"]
    for k in range(300):
        rec.json_from("/x", 0.001 * k, lambda k=k: make(k), schema="X")
    assert _until(lambda: rec.counts.get("/x", 0) == 300)  # written without a call
    for k in range(300, 600):  # and these still queued at close: written by close
        rec.json_from("/x", 0.001 * k, lambda k=k: make(k), schema="X")
    rec.close()
    main = threading.get_ident()
    assert sorted(built_on) == list(range(600))
    assert all(built_on[k] != main for k in range(300))
    assert not [t for t in threading.enumerate() if t.name == f"teletwin-record {path}"]
    import json

    assert [json.loads(d)["k"] for _t, d in _linear(path)] == list(range(600))
    assert _topics(path) == {"/x": ("teletwin.X", 600)}


class _SteppingClock:
    """A wall clock that advances ``step_s`` each time it is read."""

    def __init__(self, step_s: float) -> None:
        self.t_s, self.step_s = 0.0, step_s

    def now_s(self) -> float:
        self.t_s += self.step_s
        return self.t_s


def test_in_background_the_thread_builds_for_its_budget_then_lets_the_gil_go(tmp_path, monkeypatch):
    # On a clock that advances 10 µs a read, the thread builds 4 messages (HOLD_S, 40 µs)
    # and then sleeps (the GIL released) before the next ones; all 40 are written, in order.
    import teletwin.record.recorder as recorder_module

    events: list[str] = []
    real_sleep = time.sleep

    class _Time:
        @staticmethod
        def sleep(s: float) -> None:
            events.append("sleep")
            real_sleep(s)

    monkeypatch.setattr(recorder_module, "time", _Time)
    assert recorder_module.HOLD_S == 40e-6
    path = tmp_path / "s.mcap"
    rec = Recorder.open(path, wall=_SteppingClock(10e-6))
    for k in range(40):
        rec.json_from("/x", 0.001 * k, lambda k=k: events.append("build") or {"k": k}, schema="X")
    rec.build_in_background()
    assert _until(lambda: rec.counts.get("/x", 0) == 40)
    rec.close()
    runs = [len(r.split()) for r in " ".join(events).split("sleep") if r.strip()]
    assert sum(runs) == 40
    assert max(runs) <= 5 and runs.count(4) >= 8  # 4 a hold (5 if the sum rounds below)
    import json

    assert [json.loads(d)["k"] for _t, d in _linear(path)] == list(range(40))


def test_in_background_the_thread_flushes_every_period_of_the_wall_clock(tmp_path):
    # The loop makes no call at all after queueing: the thread writes the messages and,
    # once the flush period of the injected wall clock is up, the chunk to the file.
    wall = SimClock()
    path = tmp_path / "s.mcap"
    rec = Recorder.open(path, wall=wall, flush_period_s=0.5)
    rec.build_in_background()
    for k in range(20):
        rec.json("/x", 0.01 * k, {"k": k}, schema="X")
    assert _until(lambda: rec.counts.get("/x", 0) == 20)
    time.sleep(0.2)  # several of the thread's wake-ups: the period is not up
    assert _linear(path) == []
    wall.advance(0.5)
    assert _until(lambda: len(_linear(path)) == 20)  # flushed by the thread alone
    rec.close()
    assert _topics(path) == {"/x": ("teletwin.X", 20)}


def test_in_background_a_full_disk_stops_recording_with_one_message(caplog):
    wall = SimClock()
    with caplog.at_level(logging.WARNING):
        rec = Recorder(_FullDisk(3000), where="full.mcap", wall=wall, flush_period_s=0.1)  # type: ignore[arg-type]
        rec.build_in_background()
        for k in range(400):
            wall.advance(0.01)
            rec.json("/x", 0.01 * k, {"k": k, "pad": "x" * 50}, schema="X")
        assert _until(lambda: not rec.active)
        rec.event(5.0, "after")  # the caller goes on
        rec.close()
    assert rec.stopped is not None and "No space left on device" in rec.stopped
    (msg,) = _errors(caplog)
    assert "full.mcap" in msg.getMessage()


def test_a_message_that_cannot_be_encoded_is_left_out_with_one_message(tmp_path, caplog):
    path = tmp_path / "s.mcap"
    with caplog.at_level(logging.WARNING), Recorder.open(path, wall=SimClock()) as rec:
        rec.json("/x", 0.0, {"k": 0}, schema="X")
        rec.json("/x", 0.1, {"k": object()}, schema="X", defer=True)
        rec.json("/x", 0.2, {"k": 2}, schema="X")
    assert rec.stopped is None and rec.counts == {"/x": 2}
    (msg,) = _errors(caplog)
    assert "/x" in msg.getMessage() and "0.100 s" in msg.getMessage()
    assert [d for _t, d in _linear(path)] == [b'{"k": 0}', b'{"k": 2}']


def test_a_time_before_zero_is_refused_at_the_call(tmp_path):
    with Recorder.open(tmp_path / "s.mcap") as rec:
        with pytest.raises(RecordError, match=r"finite and >= 0 s, got -0.1 \(/x\)"):
            rec.json("/x", -0.1, {"k": 0}, schema="X")
        with pytest.raises(RecordError, match="got nan"):
            rec.tf(float("nan"), {"a": SE3.identity()})
        with pytest.raises(RecordError, match="max_pending"):
            Recorder(None, max_pending=0)


def test_disabled_records_nothing_and_creates_no_file(tmp_path):
    rec = Recorder.disabled()
    assert not rec.active
    rec.tf(0.0, {"a": SE3.identity()})
    rec.json("/x", 0.0, {"k": 1}, schema="X")
    rec.event(0.0, "x")
    rec.close()
    assert rec.counts == {}
    assert list(tmp_path.iterdir()) == []


def test_bad_settings_are_refused():
    with pytest.raises(RecordError, match="flush_period_s"):
        Recorder(None, flush_period_s=2.0)
    with pytest.raises(RecordError, match="compression"):
        Recorder(None, compression="gzip")  # type: ignore[arg-type]


def _errors(caplog) -> list[logging.LogRecord]:
    return [r for r in caplog.records if r.levelno >= logging.WARNING]


def test_an_unwritable_folder_stops_recording_with_one_message(tmp_path, caplog):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    path = blocker / "run" / "session.mcap"  # its folder cannot be made, even by root
    with caplog.at_level(logging.WARNING):
        rec = Recorder.open(path)
        for k in range(100):
            rec.json("/x", 0.01 * k, {"k": k}, schema="X")
            rec.tf(0.01 * k, {"a": SE3.identity()})
        rec.close()
    assert not rec.active
    assert rec.stopped is not None and "NotADirectoryError" in rec.stopped
    (msg,) = _errors(caplog)
    assert str(path) in msg.getMessage() and "goes on" in msg.getMessage()


class _FullDisk(io.RawIOBase):
    """A file that takes ``room`` bytes, then fails every write with ENOSPC."""

    def __init__(self, room: int) -> None:
        self.buf = io.BytesIO()
        self.room = room

    def writable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def write(self, b) -> int:  # type: ignore[override]
        if self.buf.tell() + len(b) > self.room:
            raise OSError(errno.ENOSPC, "No space left on device")
        return self.buf.write(b)

    def seek(self, offset: int, whence: int = 0) -> int:
        return self.buf.seek(offset, whence)


@pytest.mark.parametrize("room", [0, 3000])  # full at the header; full after some chunks
def test_a_full_disk_stops_recording_with_one_message_and_the_caller_goes_on(room, caplog):
    wall = SimClock()
    disk = _FullDisk(room)
    with caplog.at_level(logging.WARNING):
        rec = Recorder(disk, where="full.mcap", wall=wall, flush_period_s=0.1)  # type: ignore[arg-type]
        for k in range(400):
            wall.advance(0.01)  # a flush every 10 messages
            rec.json("/x", 0.01 * k, {"k": k, "pad": "x" * 50}, schema="X")
        rec.event(5.0, "after")
        rec.close()
    assert not rec.active
    assert rec.stopped is not None and "No space left on device" in rec.stopped
    (msg,) = _errors(caplog)
    assert "full.mcap" in msg.getMessage() and "No space left" in msg.getMessage()
    assert rec.counts.get("/x", 0) < 400
    if room:
        assert rec.counts["/x"] >= 10  # it did record until the disk was full


# ------------------------------------------------------------------ kill -9
_CHILD = r"""
import os, sys, time
from teletwin.record import Recorder
path, side, background = sys.argv[1], sys.argv[2], sys.argv[3] == "1"
rec = Recorder.open(path)  # the default flush period, with its queue
if background:
    rec.build_in_background()
fd = os.open(side, os.O_WRONLY | os.O_CREAT | os.O_APPEND)
k = 0
while True:
    now = time.time()
    rec.json("/x", 0.001 * k, {"k": k, "wall_s": now}, schema="X")
    # after the call returned: what the child had handed to the recorder, and when
    os.write(fd, f"{k} {now!r}\n".encode())
    k += 1
    time.sleep(0.002)
"""


def _side(path: Path) -> list[tuple[int, float]]:
    if not path.exists():
        return []
    rows = []
    for line in path.read_text().splitlines():
        parts = line.split()
        if len(parts) == 2:
            rows.append((int(parts[0]), float(parts[1])))
    return rows


@pytest.mark.parametrize("run_s", [1.3, 2.2, 3.7])
@pytest.mark.parametrize("background", [False, True], ids=["calls", "thread"])
def test_kill_9_loses_at_most_the_last_second(tmp_path, run_s, background):
    # Written by the calls themselves, or by the recorder's thread (build_in_background).
    path, side = tmp_path / "s.mcap", tmp_path / "side.txt"
    proc = subprocess.Popen(
        [sys.executable, "-c", _CHILD, str(path), str(side), "1" if background else "0"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline:  # until it has recorded for run_s of wall time
            rows = _side(side)
            if rows and time.time() - rows[0][1] >= run_s:
                break
            assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
            time.sleep(0.05)
        else:
            pytest.fail("the recording child did not start within 60 s")
        t_kill = time.time()
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    import json

    got = [json.loads(d)["k"] for t, d in _linear(path) if t == "/x"]
    assert got == list(range(len(got)))  # a prefix, in order
    handed = _side(side)
    due = [k for k, t in handed if t <= t_kill - 1.0]
    assert due, "the child recorded nothing for a whole second"
    assert set(due) <= set(got), f"lost {sorted(set(due) - set(got))[:5]}…"


# ------------------------------------------------------------------ live view
def test_the_live_view_serves_the_channels_on_localhost(tmp_path):
    import json

    from websockets.sync.client import connect
    from websockets.typing import Subprotocol

    rec = Recorder.open(tmp_path / "s.mcap")
    try:
        port = rec.serve(0)
        rec.json("/master/force", 0.0, {"case": 4}, schema="Force")
        rec.tf(0.0, {"a": SE3.identity()})
        with connect(
            f"ws://127.0.0.1:{port}", subprotocols=[Subprotocol("foxglove.sdk.v1")], open_timeout=10
        ) as ws:
            info = json.loads(ws.recv(timeout=10))
            adverts = json.loads(ws.recv(timeout=10))
        assert info["op"] == "serverInfo" and info["name"] == "teletwin"
        assert adverts["op"] == "advertise"
        got = {c["topic"]: c["schemaName"] for c in adverts["channels"]}
        assert got == {"/master/force": "teletwin.Force", "/tf": "foxglove.FrameTransforms"}
    finally:
        rec.close()
    with pytest.raises(RecordError, match="not recording"):
        rec.serve(0)
    assert _topics(tmp_path / "s.mcap")["/tf"] == ("foxglove.FrameTransforms", 1)
