"""Replay: the run folder rebuilt from a recording alone equals the live run's.

The missions run once as ``teletwin demo`` runs them (``run_missions``, seed 0, recorded);
each recording is replayed into a folder of its own and the two metrics.json are compared
as text (NaN included). A recording cut short replays as far as it goes. Nothing here
depends on how fast the machine is: the missions run on their simulated clocks.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from teletwin.cli.main import main
from teletwin.errors import RecordError
from teletwin.missions import replay_run

pytestmark = pytest.mark.slow


def _text(metrics: dict) -> str:
    return json.dumps(metrics, sort_keys=True, indent=1)


@pytest.fixture(scope="module")
def live(recorded_run) -> tuple[Path, dict]:
    # run_missions(["smoke-lever", "space-ball"], seed 0, recorded): test_smoke_lever and
    # test_space_ball judge the same run
    return recorded_run(["smoke-lever", "space-ball"], 0)


@pytest.mark.parametrize("name", ["smoke-lever", "space-ball"])
def test_the_replayed_metrics_equal_the_live_ones(live, tmp_path, name):
    out, metrics = live
    got = replay_run(out / name / "session.mcap", tmp_path)
    assert got.complete and got.problem is None
    replayed = json.loads((tmp_path / "metrics.json").read_text())
    assert _text(replayed) == _text({name: metrics[name]})
    assert got.metrics["success"] is metrics[name]["success"] is True
    html = (tmp_path / "report.html").read_text()
    assert "teletwin replay" in html and "recorded messages" in html
    import cv2

    if name == "space-ball":  # the time-series figures are drawn again, and the cloud's
        assert {p.name for p in got.figures} == {"phantom_ghost.png", "force.png", "cloud_fit.png"}
        assert (tmp_path / name / "force.png").stat().st_size > 10_000
        a = cv2.imread(str(out / name / "cloud_fit.png"))
        b = cv2.imread(str(tmp_path / name / "cloud_fit.png"))
        assert a is not None and b is not None and np.array_equal(a, b)
    if name == "smoke-lever":  # the image figures, from the recorded images and twin
        figures = ("overlay_before.png", "overlay_after.png", "smoke_wireframe.png",
                   "virtual_view.png")  # fmt: skip
        assert {p.name for p in got.figures} == set(figures)
        for f in figures:
            a = cv2.imread(str(out / name / f))
            b = cv2.imread(str(tmp_path / name / f))
            assert a is not None and b is not None and a.shape == b.shape, f
            assert np.array_equal(a, b), f"{f}: {np.count_nonzero(a != b)} values differ"


@pytest.fixture(scope="module")
def live_unknown(recorded_run) -> tuple[Path, dict]:
    # Not in the default demo; run_missions(["unknown-object"], seed 0, recorded), the run
    # test_unknown_object judges for seed 0
    return recorded_run(["unknown-object"], 0)


def test_unknown_objects_replayed_metrics_equal_the_live_ones(live_unknown, tmp_path):
    import cv2

    out, metrics = live_unknown
    name = "unknown-object"
    got = replay_run(out / name / "session.mcap", tmp_path)
    assert got.complete and got.problem is None
    replayed = json.loads((tmp_path / "metrics.json").read_text())
    assert _text(replayed) == _text({name: metrics[name]})
    m = metrics[name]
    # the final section is recomputed: the lift, the hold and the force comparison from
    # the recorded ground truth and the virtual grasp force the mission recorded
    # (whether seed 0 succeeds is the grasp's business, not the replay's)
    from teletwin.missions.recording import load_run

    loaded = load_run(out / name / "session.mcap")
    assert loaded.results is not None
    for key in ("success", "lift_mm", "held_s", "force", "peak_finger_force_n"):
        assert key not in loaded.results and key in got.metrics
    assert got.metrics["force"] == m["force"] and got.metrics["lift_mm"] == m["lift_mm"]
    # the force figure from the recorded grasp force, the mesh figure from the twin's
    # recorded mesh and the seed's true one, the residual maps from their recorded z-scores:
    # pixel-equal to the live run's
    figures = ["mesh_vs_truth.png", "force.png", "residual.png"]
    assert [p.name for p in got.figures] == figures
    for f in figures:
        a = cv2.imread(str(out / name / f))
        b = cv2.imread(str(tmp_path / name / f))
        assert a is not None and b is not None and np.array_equal(a, b), f


def test_the_final_metrics_are_recomputed_not_copied(live, tmp_path):
    # The recorded results stop before the final section: success, the lift, the force
    # comparison are nowhere in the file but come out of the recorded series.
    from teletwin.missions.recording import load_run

    out, metrics = live
    loaded = load_run(out / "space-ball" / "session.mcap")
    assert loaded.results is not None and loaded.run is not None
    for key in ("success", "ball_lift_mm", "force", "phantom_free_motion_rms_mm"):
        assert key not in loaded.results
    assert metrics["space-ball"]["ball_lift_mm"] > 40  # and yet replay gives them back (above)
    assert len(loaded.run.master["t_s"]) > 10_000  # every tick of the master's log


@pytest.mark.parametrize("fraction", [0.02, 0.5, 0.97])
def test_a_recording_cut_short_replays_as_far_as_it_goes(live, tmp_path, fraction):
    out, _ = live
    whole = (out / "space-ball" / "session.mcap").read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(whole[: int(fraction * len(whole))])
    got = replay_run(cut, tmp_path / "replay")
    assert not got.complete and got.problem
    assert got.mission == "space-ball"
    assert got.metrics == {}  # the run's end is not in the file
    assert got.end_s is None or got.end_s > 0
    html = (tmp_path / "replay" / "report.html").read_text()
    assert "cut short" in html
    assert json.loads((tmp_path / "replay" / "metrics.json").read_text()) == {}


def test_teletwin_replay_on_the_command_line(live, tmp_path, capsys):
    out, metrics = live
    path = out / "smoke-lever" / "session.mcap"
    assert main(["replay", str(path), "--out", str(tmp_path / "a")]) == 0
    said = capsys.readouterr().out
    assert "replayed the whole recording" in said and "success: True" in said
    replayed = json.loads((tmp_path / "a" / "metrics.json").read_text())
    assert _text(replayed) == _text({"smoke-lever": metrics["smoke-lever"]})
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    assert main(["replay", str(cut), "--out", str(tmp_path / "b")]) == 1
    err = capsys.readouterr().err
    assert "cut short" in err and "replayed up to" in err
    bad = tmp_path / "bad.mcap"
    bad.write_text("not a recording")
    assert main(["replay", str(bad), "--out", str(tmp_path / "c")]) == 2
    assert "not an MCAP recording" in capsys.readouterr().err


def test_replay_refuses_what_is_not_a_mission_recording(tmp_path):
    from teletwin.record import Recorder

    with Recorder.open(tmp_path / "x.mcap") as rec:
        rec.json("/x", 0.0, {"k": 1}, schema="X")
    with pytest.raises(RecordError, match="not a recording of a teletwin mission"):
        replay_run(tmp_path / "x.mcap", tmp_path / "out")
