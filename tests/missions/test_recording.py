"""Taping a session: channels, schemas and counts read back with the independent ``mcap``
reader, and the judged series recorded losslessly."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from teletwin.missions import MissionSettings, Session, SessionConfig
from teletwin.missions.recording import finish_run, load_run, publish, record_session
from teletwin.scene import load_world


def _topics(path: Path) -> dict[str, tuple[str, int]]:
    with open(path, "rb") as f:
        s = make_reader(f).get_summary()
    assert s is not None and s.statistics is not None
    return {
        c.topic: (s.schemas[c.schema_id].name, s.statistics.channel_message_counts.get(c.id, 0))
        for c in s.channels.values()
    }


@pytest.fixture(scope="module")
def taped(tmp_path_factory) -> tuple[Path, Session, dict]:
    """2 s of a space-ball session: hold, ask for an RGB-D frame and a camera image."""
    out = tmp_path_factory.mktemp("run")
    session = Session(load_world("space-ball"), seed=0, config=SessionConfig(delay_s=0.1))
    settings = MissionSettings(seed=0, out_dir=out, record=True)
    tape = record_session("space-ball", session, settings)
    assert tape is not None
    p, pitch, g = session.current_target()
    session.station.command(p, pitch, gripper_m=g)
    session.station.request("request.rgbd")
    session.station.request("request.image", camera="left")
    session.run_for(2.0)
    publish(session, "/calibration", {"result": {"rms_px_after": 0.4}})
    end = {"sim_s": session.now_s, "note": float("nan")}
    run = finish_run(session, {"delay_s": 0.1, "x": float("nan")}, end)
    tape.close()
    session.close()
    return out / "session.mcap", session, {"run": run}


def test_record_session_is_off_unless_asked(tmp_path):
    session = Session(load_world("space-ball"), seed=0)
    try:
        assert record_session("space-ball", session, MissionSettings(out_dir=tmp_path)) is None
        assert record_session("space-ball", session, MissionSettings(record=True)) is None
        assert session.taps == []
    finally:
        session.close()


def test_the_channels_with_their_schemas_and_rates(taped):
    path, session, _ = taped
    topics = _topics(path)
    schemas = {t: s for t, (s, _n) in topics.items()}
    counts = {t: n for t, (_s, n) in topics.items()}
    cam = "left"
    sensor = session.station.rgbd[1].sensor  # type: ignore[index]
    assert schemas["/tf"] == "foxglove.FrameTransforms"
    assert schemas["/eval/tf"] == "foxglove.FrameTransforms"
    assert schemas["/twin/scene"] == "foxglove.SceneUpdate"
    assert schemas["/events"] == "foxglove.Log"
    assert schemas[f"/site/camera/{cam}/image"] == "foxglove.CompressedImage"
    assert schemas[f"/site/camera/{sensor}/image"] == "foxglove.CompressedImage"
    assert schemas[f"/site/camera/{sensor}/calibration"] == "foxglove.CameraCalibration"
    assert schemas["/site/rgbd/cloud"] == "foxglove.PointCloud"
    for t in ("/master/force", "/master/command", "/site/state", "/link/stats", "/master/log"):
        assert schemas[t].startswith("teletwin."), t
    assert schemas["/eval/truth"] == "teletwin.Eval.truth"
    # 2 s at the default rates: tf/force 100 Hz (the tf plus the twin's frames once and each
    # camera's mount once), link 10 Hz, ground-truth poses 20 Hz; one RGB-D frame and one
    # image arrived. ±1 for the grid's ends.
    assert 200 + 1 + 2 <= counts["/tf"] <= 201 + 1 + 2
    assert 199 <= counts["/master/force"] <= 201
    assert 20 <= counts["/link/stats"] <= 22
    assert 39 <= counts["/eval/tf"] <= 41
    assert counts["/site/rgbd/cloud"] == 1
    assert counts[f"/site/camera/{cam}/image"] == 1
    assert counts[f"/site/camera/{sensor}/image"] == 1
    assert counts["/twin/scene"] == 1  # the twin did not change after the start
    assert counts["/master/command"] == 1  # one command was sent
    assert 150 <= counts["/site/state"] <= 201  # states as they arrive, at most 100 Hz
    assert counts["/calibration"] == 1
    assert counts["/mission/results"] == counts["/mission/end"] == 1
    # nothing of the ground truth outside /eval
    assert [t for t in topics if "truth" in t and not t.startswith("/eval/")] == []


def test_the_judged_series_come_back_exactly(taped):
    path, _session, extra = taped
    loaded = load_run(path)
    assert loaded.mission == "space-ball"
    assert loaded.settings["seed"] == 0 and loaded.settings["record"] is True
    assert loaded.recording.complete
    assert loaded.results is not None and loaded.results["delay_s"] == 0.1
    assert np.isnan(loaded.results["x"])  # NaN kept, as metrics.json keeps it
    run, live = loaded.run, extra["run"]
    assert run is not None
    assert set(run.truth) == set(live.truth) and set(run.master) == set(live.master)
    for k, v in live.truth.items():
        np.testing.assert_array_equal(run.truth[k], v, err_msg=k)
    for k, v in live.master.items():
        np.testing.assert_array_equal(run.master[k], v, err_msg=k)
    assert len(live.master["t_s"]) == 2000  # one row a tick: nothing lost or doubled
    assert run.events == live.events
    assert run.end["sim_s"] == pytest.approx(2.0) and np.isnan(run.end["note"])


def test_the_live_view_of_a_taped_session(tmp_path):
    import json

    from websockets.sync.client import connect
    from websockets.typing import Subprotocol

    session = Session(load_world("space-ball"), seed=0, config=SessionConfig(delay_s=0.1))
    settings = MissionSettings(out_dir=tmp_path, record=True, foxglove_port=0)
    tape = record_session("space-ball", session, settings)
    try:
        assert tape is not None and tape.recorder.live_port
        p, pitch, g = session.current_target()
        session.station.command(p, pitch, gripper_m=g)
        session.run_for(0.05)
        url = f"ws://127.0.0.1:{tape.recorder.live_port}"
        with connect(url, subprotocols=[Subprotocol("foxglove.sdk.v1")], open_timeout=10) as ws:
            assert json.loads(ws.recv(timeout=10))["op"] == "serverInfo"
            topics = {c["topic"] for c in json.loads(ws.recv(timeout=10))["channels"]}
        assert {"/tf", "/master/force", "/twin/scene", "/link/stats"} <= topics
    finally:
        if tape is not None:
            tape.close()
        session.close()


def test_the_live_view_needs_recording():
    from teletwin.errors import MissionError

    with pytest.raises(MissionError, match="needs recording on"):
        MissionSettings(foxglove_port=8765)


def test_a_full_disk_stops_the_tape_and_the_session_goes_on(caplog):
    import errno
    import io
    import logging

    from teletwin.missions.recording import SessionRecording
    from teletwin.record import Recorder

    class FullAfter(io.RawIOBase):
        def __init__(self, room: int) -> None:
            self.buf, self.room = io.BytesIO(), room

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

    session = Session(load_world("space-ball"), seed=0, config=SessionConfig(delay_s=0.1))
    try:
        recorder = Recorder(FullAfter(20_000), where="full.mcap", flush_period_s=0.01)  # type: ignore[arg-type]
        tape = SessionRecording(recorder, mission="space-ball", settings={})
        session.taps.append(tape)
        p, pitch, g = session.current_target()
        session.station.command(p, pitch, gripper_m=g)
        with caplog.at_level(logging.WARNING):
            session.run_for(1.5)
        assert session.now_s == pytest.approx(1.5)  # the session went on
        assert len(session.station.log.t_s) == 1500
        assert not recorder.active and "No space left" in (recorder.stopped or "")
        errors = [r for r in caplog.records if r.levelno >= logging.WARNING]
        assert len(errors) == 1 and "full.mcap" in errors[0].getMessage()
    finally:
        session.close()


def _log_times(path: Path, topics: set[str]) -> dict[str, list[int]]:
    from mcap.reader import NonSeekingReader

    out: dict[str, list[int]] = {t: [] for t in topics}
    with open(path, "rb") as f:
        for _s, ch, msg in NonSeekingReader(f).iter_messages(log_time_order=False):
            if ch.topic in topics:
                out[ch.topic].append(msg.log_time)
    return out


def test_the_timed_channels_wait_a_step_when_the_station_took_a_state_in(tmp_path):
    # The step on which a site state arrives (or a command goes) is the station's heaviest;
    # no message of the timed channels is taken on it, unless the step before was one too.
    session = Session(load_world("space-ball"), seed=0, config=SessionConfig(delay_s=0.1))
    busy: list[int] = []
    seen: list[object] = [None, None]

    def probe(s: Session) -> None:  # runs before the tape, on the same step
        st = s.station
        if st.state is not seen[0] or st.last_command is not seen[1]:
            seen[:] = [st.state, st.last_command]
            busy.append(round(s.now_s * 1e3))

    settings = MissionSettings(seed=0, out_dir=tmp_path, record=True)
    tape = record_session("space-ball", session, settings)
    assert tape is not None
    session.taps.insert(0, probe)
    p, pitch, g = session.current_target()
    for k in range(30):  # a command every 50 ms: states and commands on many steps
        session.station.command(p + np.array([0.0, 0.0, 0.001 * k]), pitch, gripper_m=g)
        session.run_for(0.05)
    tape.close()
    session.close()
    timed = {"/tf", "/master/force", "/site/state", "/link/stats", "/eval/tf"}
    got = _log_times(tmp_path / "session.mcap", timed)
    # (step 1 records the twin's objects on /tf, as any step the twin changes on)
    alone = {ms for ms in busy if ms - 1 not in busy and ms > 1}
    assert len(alone) >= 100  # states arrive at 100 Hz once the first has come
    for topic, ns in got.items():
        taken = {round(t * 1e-6) for t in ns}
        assert not taken & alone, f"{topic} at busy steps {sorted(taken & alone)[:5]}"
    # still 100 Hz over the 1.5 s (one at each 10 ms, the first on step 1), /tf with the twin
    assert 150 <= len(got["/master/force"]) <= 151 and 151 <= len(got["/tf"]) <= 152


def test_rows_caught_up_before_a_trim_are_all_recorded(tmp_path):
    # A console trims its logs' heads after catch_up; the rows are packed at catch_up, so
    # the recording still holds every row, once.
    session = Session(load_world("space-ball"), seed=0, config=SessionConfig(delay_s=0.1))
    tape = record_session("space-ball", session, MissionSettings(out_dir=tmp_path, record=True))
    assert tape is not None
    p, pitch, g = session.current_target()
    session.station.command(p, pitch, gripper_m=g)
    for _ in range(3):
        session.run_for(0.6)
        tape.catch_up(session)
        for lst in vars(session.station.log).values():
            del lst[:-5]
    run = finish_run(session, {}, {"sim_s": session.now_s})
    tape.close()
    session.close()
    loaded = load_run(tmp_path / "session.mcap")
    assert loaded.run is not None
    t = loaded.run.master["t_s"]
    assert len(t) == 1800 and np.all(np.diff(t) > 0)  # one row a tick, none twice
    np.testing.assert_allclose(t, 1e-3 * np.arange(1, 1801), atol=1e-9)  # each tick's
    assert len(run.master["t_s"]) == 5  # what the session itself still holds


def test_the_tape_only_queues_a_thread_of_the_recorder_builds(tmp_path):
    # From the tape's first step the recorder builds and writes on its own thread (named
    # after the file); close ends it, and the file holds the 100 Hz channel's messages.
    import threading

    session = Session(load_world("space-ball"), seed=0, config=SessionConfig(delay_s=0.1))
    tape = record_session("space-ball", session, MissionSettings(out_dir=tmp_path, record=True))
    assert tape is not None
    name = f"teletwin-record {tmp_path / 'session.mcap'}"
    assert not [t for t in threading.enumerate() if t.name == name]  # not before the loop
    session.run_for(0.5)
    assert [t.name for t in threading.enumerate() if t.name == name] == [name]
    tape.close()
    session.close()
    assert not [t for t in threading.enumerate() if t.name == name]
    counts = {t: n for t, (_s, n) in _topics(tmp_path / "session.mcap").items()}
    assert 51 <= counts["/tf"] <= 52  # 0.5 s at 100 Hz, and the twin's objects once


def test_a_series_batch_is_packed_a_column_a_stage(taped):
    # The batch of master-log rows is built in stages (the recorder's thread lets the GIL
    # go between them): one a column, the JSON text what json.dumps gives, exact.
    import json

    from teletwin.missions.recording import _master_log_rows, _unpack

    _path, session, _extra = taped
    log = session.station.log
    t = log.t_s
    gen = _master_log_rows(log, t[99], t[349])  # rows 100..349
    stages = 0
    try:
        while True:
            next(gen)
            stages += 1
    except StopIteration as done:
        text = done.value
    assert stages == len(vars(log)) == 9
    got = json.loads(text)
    assert list(got) == list(vars(log))
    for k, rows in vars(log).items():
        np.testing.assert_array_equal(_unpack(got[k]), np.asarray(rows[100:350], dtype=float))
    assert text == json.dumps(got).encode()  # as json.dumps writes it
