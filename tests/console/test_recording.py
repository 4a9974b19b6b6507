"""A console session's recording: its channels read with the independent ``mcap`` reader,
every log row kept although the console trims its logs, and memory bounded by the chunk
size however long the session."""

from __future__ import annotations

import base64
import datetime as dt
import json
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from teletwin.clock import SimClock
from teletwin.console.recording import recording_path
from teletwin.console.session import ConsoleConfig, ConsoleSession
from teletwin.geometry import SE3
from teletwin.record import Recorder


def _summary(path: Path) -> dict[str, tuple[str, int]]:
    with open(path, "rb") as f:
        s = make_reader(f).get_summary()
    assert s is not None and s.statistics is not None
    return {
        c.topic: (s.schemas[c.schema_id].name, s.statistics.channel_message_counts.get(c.id, 0))
        for c in s.channels.values()
    }


def _messages(path: Path, topic: str) -> list[dict]:
    with open(path, "rb") as f:
        return [json.loads(m.data) for _s, _c, m in make_reader(f).iter_messages(topics=[topic])]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory, lever_calibration) -> tuple[Path, ConsoleSession]:
    """3.5 s of a smoke-lever console (the wall clock injected), a target moved at 0.5 s."""
    path = tmp_path_factory.mktemp("console") / "c.mcap"
    wall = SimClock(100.0)
    config = ConsoleConfig(mission="smoke-lever", delay_s=0.2, site_lag_s=0.0, record_path=path)
    cs = ConsoleSession(config, wall=wall)
    cs.start(threaded=False)
    result, clicks = lever_calibration
    for k in range(700):
        wall.advance(0.005)
        cs.advance()
        if k == 100:
            cs.command_target(cs.snapshot().target_m + np.array([0.0, 0.05, 0.02]))
        if k == 200:  # the operator estimates (the panel records it) …
            cs.record_calibration(result, clicks, applied=False)
        if k == 300:  # … and applies it
            cs.apply_calibration(result)
            cs.record_calibration(result, clicks, applied=True)
    cs.stop()
    return path, cs


def test_each_estimate_is_recorded_in_full_on_calibration_and_again_when_applied(
    recorded, lever_calibration
):
    path, _cs = recorded
    assert _summary(path)["/calibration"] == ("teletwin.Calibration", 2)
    result, clicks = lever_calibration
    made, applied = _messages(path, "/calibration")
    assert (made["applied"], applied["applied"]) == (False, True)
    assert made["result"] == applied["result"] == json.loads(json.dumps(result.to_json()))
    assert len(made["clicks"]) == len(clicks) > 8
    assert made["clicks"][0] == json.loads(json.dumps(clicks[0].to_json()))
    # the applied estimate changed the twin at that step: one update from the calibration
    updates = _messages(path, "/twin/updates")
    assert [u["source"] for u in updates] == ["calibration"]


def test_the_file_is_named_for_the_mission_and_the_time():
    now = dt.datetime(2026, 12, 15, 4, 5, 6)
    assert recording_path(Path("runs/x"), "space-ball", now=now) == Path(
        "runs/x/console-space-ball-20261215-040506.mcap"
    )


def test_a_console_session_records_its_channels_at_their_rates(recorded):
    path, cs = recorded
    topics = _summary(path)  # the summary is there: the console closed the file
    schemas = {t: s for t, (s, _n) in topics.items()}
    counts = {t: n for t, (_s, n) in topics.items()}
    assert schemas["/tf"] == "foxglove.FrameTransforms"
    assert schemas["/twin/scene"] == "foxglove.SceneUpdate"
    assert schemas["/site/camera/left/image"] == "foxglove.CompressedImage"
    assert schemas["/console/view"] == "teletwin.ConsoleView"
    assert schemas["/console/settings"] == "teletwin.ConsoleSettings"
    for t in ("/master/force", "/master/command", "/site/state", "/link/stats"):
        assert schemas[t].startswith("teletwin."), t
    sim_s = cs.session.now_s  # 3.5 s and the build's first step
    assert sim_s == pytest.approx(3.501, abs=1e-6)
    # /console/view at 50 Hz, /tf and force at 100 Hz, link stats at 10 Hz (±1: grid ends)
    assert abs(counts["/console/view"] - 50 * sim_s) <= 1
    assert abs(counts["/master/force"] - 100 * sim_s) <= 1
    assert abs(counts["/link/stats"] - 10 * sim_s) <= 1
    assert counts["/tf"] >= 100 * sim_s - 1
    # the left camera streams at the console's 10 Hz image rate (after the delay)
    assert 10 * (sim_s - 1.0) <= counts["/site/camera/left/image"] <= 10 * sim_s + 2
    settings = _messages(path, "/console/settings")[0]
    assert settings["mission"] == "smoke-lever" and settings["delay_s"] == 0.2
    assert settings["max_force_n"] == cs.station.device.max_force_n


def test_every_log_row_is_recorded_although_the_console_trims_its_logs(recorded):
    path, cs = recorded
    # The console keeps 2000 master-log rows and 200 ground-truth rows (trimmed each second):
    # the recording still has every row, in order, without a gap — the master's every 1 ms
    # tick, the referee's samples at the site's 100 Hz state rate (10 or 11 ms apart).
    assert len(cs.station.log.t_s) <= 3000 and len(cs.session.truth.t_s) <= 300  # trimmed
    sim_s = cs.session.now_s
    for topic, n_min, gap_s in (("/master/log", 1000 * sim_s, 0.001), ("/eval/truth", 300, 0.011)):
        t = np.concatenate(
            [np.frombuffer(base64.b64decode(m["t_s"]["f64"])) for m in _messages(path, topic)]
        )
        assert len(t) >= n_min, topic
        assert t[0] == pytest.approx(0.001, abs=1e-9) and t[-1] == pytest.approx(sim_s, abs=0.011)
        assert np.diff(t).min() > 0 and np.diff(t).max() <= gap_s + 1e-9, topic


def test_a_console_without_a_path_records_nothing(tmp_path):
    cs = ConsoleSession(ConsoleConfig(mission="smoke-lever"), wall=SimClock(0.0))
    cs.start(threaded=False)
    try:
        assert cs.tape is None
        assert not any(tmp_path.iterdir())
    finally:
        cs.stop()


def _rss_bytes() -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
    raise AssertionError("no VmRSS in /proc/self/status")


def test_five_minutes_at_the_consoles_rates_hold_no_growing_buffer(tmp_path):
    """The message mix of a console at its default rates for 5 simulated minutes: the
    writer puts each chunk out once it holds ``chunk_size_bytes`` (the wall clock is
    frozen, so no timed flush helps), and the process's memory does not grow with the file."""
    chunk = 256 * 1024
    path = tmp_path / "long.mcap"
    rec = Recorder.open(path, wall=SimClock(0.0), chunk_size_bytes=chunk)
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, 8000, dtype=np.uint8).tobytes()  # incompressible, as a JPEG
    q = rng.normal(size=7)
    logged = 0  # payload bytes handed to the writer
    unwritten_max = 0  # most payload held between two growths of the file
    logged_at_growth, size = 0, path.stat().st_size
    rss = {}
    for ms in range(0, 5 * 60_000, 10):  # every 10 ms of simulated time
        t = ms * 1e-3
        rec.tf(t, {"site/ee": SE3.identity()}, p_world_frames={"phantom/tcp": q[:3]})
        rec.json("/master/force", t, {"virtual_finger_n": q[:2], "case": 1}, schema="Force")
        rec.json("/site/state", t, {"seq": ms, "q_rad": q, "qd_rad_per_s": q}, schema="SiteState")
        rec.json("/master/command", t, {"seq": ms, "wxyz_xyz": q}, schema="Command")
        logged += 4 * 200
        if ms % 20 == 0:
            rec.json("/console/view", t, {"target_m": q[:3], "pitch_rad": 0.1}, schema="View")
            logged += 100
        if ms % 100 == 0:
            rec.camera_image(t, "left", image, fmt="jpeg")
            rec.link_stats(t, {"delay_s": 0.1, "dropped": {"late": ms}})
            logged += len(image) + 100
        if ms % 250 == 0:
            rows = np.full((250, 12), t)
            rec.json("/master/log", t, {"rows": rows}, schema="MasterLog")
            logged += rows.size * 20
        grown = path.stat().st_size
        if grown > size:
            size, logged_at_growth = grown, logged
        unwritten_max = max(unwritten_max, logged - logged_at_growth)
        if ms in (60_000, 5 * 60_000 - 10):
            rss[ms] = _rss_bytes()
    rec.close()
    assert rec.stopped is None
    # ≈ 1.2 × 10⁸ payload bytes went through; the recorder's queue (about a chunk at most)
    # and the writer's open chunk (zstd's worker compresses it when it closes) never held
    # more than two chunks of them (plus the message that filled one: an image or a log
    # batch, < 64 kB).
    assert logged > 100e6
    assert unwritten_max <= 2 * chunk + 64_000, unwritten_max
    # from minute 1 to minute 5 about 98 MB of payload were written; memory grew < 16 MB
    assert rss[5 * 60_000 - 10] - rss[60_000] < 16e6, rss
    with open(path, "rb") as f:
        s = make_reader(f).get_summary()
    assert s is not None and s.statistics is not None
    # 100 Hz × 4 channels, 50 Hz view, 10 Hz image and link stats, 4 Hz log batches
    assert s.statistics.message_count == sum(rec.counts.values()) == 142_200
    assert len(s.chunk_indexes) > 100  # streamed as many chunks, not one


def test_an_unwritable_folder_stops_the_recording_with_one_message_and_the_console_goes_on(
    tmp_path, caplog
):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    wall = SimClock(100.0)
    config = ConsoleConfig(mission="smoke-lever", record_path=blocker / "c.mcap")
    cs = ConsoleSession(config, wall=wall)
    with caplog.at_level("ERROR", logger="teletwin.record"):
        cs.start(threaded=False)
    try:
        t0 = cs.session.now_s
        for _ in range(100):
            wall.advance(0.005)
            cs.advance()
        assert cs.session.now_s - t0 == pytest.approx(0.5, abs=0.002)  # it went on
        assert cs.tape is not None and cs.tape.stopped is not None
        assert "a-file" in cs.tape.stopped or "Not a directory" in cs.tape.stopped
    finally:
        cs.stop()
    errors = [r for r in caplog.records if r.name == "teletwin.record"]
    assert len(errors) == 1 and f"recording to {blocker / 'c.mcap'} stopped" in errors[0].message
