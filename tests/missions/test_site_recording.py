"""``teletwin site serve`` records the site's side: what it sent and received, its verdicts on
commands with their reasons, and its ground truth apart on ``/eval/...`` — read back with the
independent ``mcap`` reader. The site runs in this process on the wall clock, a master's
endpoint talks to it over Zenoh on 127.0.0.1."""

from __future__ import annotations

import datetime as dt
import json
import socket
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from teletwin.clock import WallClock
from teletwin.geometry import SE3
from teletwin.link import Command, Event, connect_master
from teletwin.missions import ServeConfig, ServedSite
from teletwin.missions.site_recording import site_recording_path
from teletwin.scene import load_world

N_COMMANDS = 20


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def taped(tmp_path_factory) -> tuple[Path, float, int]:
    """A served smoke-lever site, recorded; a master that never asked for control sends
    20 commands (the site rejects them: not the commander) and asks for a left image."""
    path = tmp_path_factory.mktemp("site") / "site.mcap"
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    clock = WallClock()
    served = ServedSite(
        load_world("smoke-lever"),
        ServeConfig(listen=(endpoint,), site_id="rec", record_path=path),
        clock=clock,
    )
    master = connect_master(endpoint, site_id="rec", clock=WallClock())
    t0 = clock.now_s()
    try:
        p = served.site.observe().T_world_tcp
        for i in range(N_COMMANDS):
            master.send(Command(i, clock.now_s(), clock.now_s() + 1.0, SE3(p.wxyz_xyz), 0.04))
            if i == 0:
                master.send(Event(i, clock.now_s(), "request.image", {"camera": "left"}))
            end = time.monotonic() + 0.05
            while time.monotonic() < end:
                served.tick()
                time.sleep(0.001)
        end = time.monotonic() + 1.0  # the last commands' way in, the guard's 10 Hz record
        while time.monotonic() < end:
            served.tick()
            time.sleep(0.001)
        ticks = served.ticks
        duration_s = clock.now_s() - t0
    finally:
        master.close()
        served.close()
    return path, duration_s, ticks


def _read(path: Path):
    with open(path, "rb") as f:
        reader = make_reader(f)
        s = reader.get_summary()
        assert s is not None and s.statistics is not None
        topics = {
            c.topic: (s.schemas[c.schema_id].name, s.statistics.channel_message_counts.get(c.id, 0))
            for c in s.channels.values()
        }
    return topics


def _json(path: Path, topic: str) -> list[dict]:
    with open(path, "rb") as f:
        return [json.loads(m.data) for _s, _c, m in make_reader(f).iter_messages(topics=[topic])]


def test_the_file_is_named_for_the_world_and_the_time():
    now = dt.datetime(2026, 12, 15, 4, 5, 6)
    assert site_recording_path(Path("runs/x"), "smoke-lever", now=now) == Path(
        "runs/x/site-smoke-lever-20261215-040506.mcap"
    )
    assert site_recording_path(Path("r"), "worlds/lab.yaml", now=now).name == (
        "site-lab-20261215-040506.mcap"
    )


def test_what_the_site_sent_with_its_schemas(taped):
    path, duration_s, _ = taped
    topics = _read(path)
    schemas = {t: s for t, (s, _n) in topics.items()}
    counts = {t: n for t, (_s, n) in topics.items()}
    assert schemas["/site/state"] == "teletwin.SiteState"
    assert schemas["/tf"] == "foxglove.FrameTransforms"
    assert schemas["/site/events"] == "teletwin.SiteEvent"
    assert schemas["/site/camera/left/image"] == "foxglove.CompressedImage"
    assert schemas["/site/images"] == "teletwin.SiteImage"
    # the state rate is 100 Hz; a loaded machine ticks less often: at least a quarter of it
    assert 25 * duration_s <= counts["/site/state"] <= 100 * duration_s + 2
    assert counts["/tf"] == counts["/site/state"]
    image = _json(path, "/site/images")[0]
    assert (image["camera"], image["encoding"]) == ("left", "png") and image["bytes"] > 1000
    # the site announces who commands (nobody) on its events
    assert any(e["name"] == "control.commander" for e in _json(path, "/site/events"))


def test_what_the_site_received_and_its_verdicts_with_reasons(taped):
    path, _, _ = taped
    received = _json(path, "/site/commands_in")
    assert [c["seq"] for c in received] == list(range(N_COMMANDS))  # every one, in order
    assert [r["name"] for r in _json(path, "/site/requests")].count("request.image") == 1
    last = _json(path, "/site/guard")[-1]
    assert last["accepted"] == 0
    assert last["rejected"] == {"not_commander": N_COMMANDS}
    with open(path, "rb") as f:
        lines = [
            m.data for _s, c, m in make_reader(f).iter_messages(topics=["/events"])
        ]  # foxglove.Log, protobuf: the text is in the bytes
    assert any(b"rejected.not_commander" in x for x in lines)


def test_the_ground_truth_only_on_eval_topics(taped):
    path, duration_s, _ = taped
    topics = _read(path)
    assert topics["/eval/truth"][0] == "teletwin.Eval.truth"
    assert topics["/eval/tf"][0] == "foxglove.FrameTransforms"
    truth = _json(path, "/eval/truth")
    assert len(truth) >= 25 * duration_s  # one per state
    assert {"tcp.x", "finger.0", "wrist_force_n"} <= set(truth[-1])
    assert any(k.startswith("lever.") for k in truth[-1])
    truth_topics = {t for t in topics if "truth" in t or t.startswith("/eval")}
    assert all(t.startswith("/eval/") for t in truth_topics)


def test_a_site_without_a_path_records_nothing(tmp_path):
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    served = ServedSite(load_world("smoke-lever"), ServeConfig(listen=(endpoint,), site_id="n"))
    try:
        served.tick()
        assert served.tape is None
    finally:
        served.close()
    assert not any(tmp_path.iterdir())


def test_site_serve_records_by_default_and_no_record_turns_it_off():
    from teletwin.cli.main import build_parser
    from teletwin.cli.serve_cmd import _record_path

    base = ["site", "serve", "smoke-lever", "--listen", "tcp/127.0.0.1:7447"]
    parse = build_parser().parse_args
    assert _record_path(parse([*base, "--no-record"])) is None
    path = _record_path(parse(base))
    assert path is not None and path.parent.parent == Path("runs")
    stamp = path.parent.name
    assert path.name == f"site-smoke-lever-{stamp}.mcap" and len(stamp) == len("20261215-040506")
