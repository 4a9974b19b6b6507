"""``teletwin console --replay``: a recorded console session played back as the snapshots the
live session gave, and the playhead (play, pause, scrub, speed) on an injected clock."""

from __future__ import annotations

import itertools
import math

import numpy as np
import numpy.typing as npt
import pytest

from teletwin.camera import Intrinsics
from teletwin.clock import SimClock
from teletwin.console.replay import ReplaySession
from teletwin.console.session import ConsoleConfig, ConsoleSession, ConsoleSnapshot
from teletwin.errors import ConsoleError
from teletwin.perception import BallEstimate, depth_to_cloud

APPLY_AT_STEP = 1200
SCAN_AT_STEP = 100


def _ns(t_s: float) -> int:
    return round(t_s * 1e9)


@pytest.fixture(scope="module")
def live(tmp_path_factory) -> tuple[ReplaySession, dict[int, ConsoleSnapshot], float]:
    """2 s of a space-ball console stepped 1 ms at a time, every snapshot kept: an RGB-D
    frame asked for at 0.1 s, the target moved and the gripper closed at 0.4 s, the twin's
    ball re-fitted (perception) at 1.2 s."""
    path = tmp_path_factory.mktemp("console") / "c.mcap"
    wall = SimClock(100.0)
    config = ConsoleConfig(mission="space-ball", delay_s=0.1, site_lag_s=0.0, record_path=path)
    cs = ConsoleSession(config, wall=wall)
    cs.start(threaded=False)
    snaps: dict[int, ConsoleSnapshot] = {}
    applied_s = math.nan
    for k in range(2000):
        wall.advance(0.001)
        cs.advance()
        if k == SCAN_AT_STEP:
            cs.request_rgbd()  # the operator scans: the frame arrives before the fit below
        if k == 400:
            target = cs.snapshot().target_m + np.array([0.02, -0.03, 0.01])
            cs.command_target(target, closed=True)
        if k == APPLY_AT_STEP:
            c = cs.station.twin.ball.centre_m + np.array([0.012, 0.0, 0.0])  # type: ignore[union-attr]
            cs.apply_ball(
                BallEstimate(c, 0.05, np.full(3, 1e-3), 1e-3, np.eye(4) * 1e-6, 500, 1e-3)
            )
            applied_s = cs.session.now_s
        s = cs.snapshot(with_link=True)
        snaps[_ns(s.t_s)] = s
    cs.stop()
    return ReplaySession(path, wall=SimClock(0.0)), snaps, applied_s


def _pairs(replay: ReplaySession, times: list[float], snaps: dict[int, ConsoleSnapshot]):
    """(replayed, live) snapshots at each recorded time a live snapshot was taken at (all
    but the build's first step, recorded before the first snapshot)."""
    out = [(replay.snapshot_at(t), snaps[_ns(t)]) for t in times if _ns(t) in snaps]
    assert len(out) >= len(times) - 1
    return out


def _same(a: npt.ArrayLike | None, b: npt.ArrayLike | None) -> bool:
    if a is None or b is None:
        return a is None and b is None
    return np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True)


def test_the_operators_view_replays_exactly_at_its_50_hz_times(live):
    replay, snaps, _ = live
    times = replay.times_s("/console/view")
    assert len(times) == pytest.approx(50 * 2.0, abs=2)
    pairs = _pairs(replay, times, snaps)
    resets = []
    for got, want in pairs:  # JSON floats round-trip exactly: tolerance 0
        assert got.t_s == pytest.approx(want.t_s, abs=1e-9)
        assert _same(got.target_m, want.target_m)
        assert (got.pitch_rad, got.gripper_m, got.gripper_closed) == (
            want.pitch_rad,
            want.gripper_m,
            want.gripper_closed,
        )
        assert want.estimate is not None and got.estimate is not None
        for f in ("position_m", "correction_m", "ghost_position_m"):
            assert _same(getattr(got.estimate, f), getattr(want.estimate, f)), f
        assert got.estimate.gripper_m == want.estimate.gripper_m
        assert _same(got.finger_force_xyz_n, want.finger_force_xyz_n)
        assert _same(got.ball_lift_m, want.ball_lift_m)
        assert (got.smoke_beta_per_m, got.stream_camera, got.targets_taken) == (
            want.smoke_beta_per_m,
            want.stream_camera,
            want.targets_taken,
        )
        assert got.max_force_n == want.max_force_n and got.rgbd is None and got.remote is None
        resets.append((got.target_resets, tuple(got.target_m), got.pitch_rad))
    assert pairs[-1][1].gripper_closed and not pairs[0][1].gripper_closed
    # the page's gizmo follows the recorded target: target_resets changes when it does
    for (r0, p0, a0), (r1, p1, a1) in itertools.pairwise(resets):
        assert (r0 != r1) == ((p0, a0) != (p1, a1))
    assert len({r for r, _, _ in resets}) >= 2  # the target moved at 0.4 s


def test_site_states_and_forces_replay_at_their_100_hz_times(live):
    replay, snaps, _ = live
    states = _pairs(replay, replay.times_s("/site/state"), snaps)
    assert len(states) >= 150  # 100 Hz after the first state (τ = 0.1 s)
    for got, want in states:
        assert got.state is not None and want.state is not None
        assert got.state.seq == want.state.seq and got.state.t_s == want.state.t_s
        assert _same(got.state.q_rad, want.state.q_rad)
        assert _same(got.state.finger_force_n, want.state.finger_force_n)
        assert got.state.gripper_opening_m == want.state.gripper_opening_m
        # the pose's quaternion is normalised again on reading: 1e-12
        np.testing.assert_allclose(
            got.state.T_world_ee.wxyz_xyz, want.state.T_world_ee.wxyz_xyz, rtol=0, atol=1e-12
        )
    forces = _pairs(replay, replay.times_s("/master/force"), snaps)
    assert len(forces) >= 190
    for got, want in forces:
        assert got.force is not None and want.force is not None
        assert _same(got.force.finger_n, want.force.finger_n)
        assert _same(got.force.total_n, want.force.total_n)
        assert got.force.case == want.force.case


def test_camera_images_replay_as_the_bytes_that_arrived(live):
    replay, snaps, _ = live
    assert set(replay.cameras) >= {"left"} and "rgbd" not in replay.cameras
    n = 0
    for cam, topic in replay.cameras.items():
        for got, want in _pairs(replay, replay.times_s(topic), snaps):
            g, w = got.images[cam], want.images[cam]
            # the arrival time: the tap sees an image at the end of the 1 ms step it came in
            assert -1e-9 <= g[0] - w[0] <= 0.001 + 1e-9
            assert g[1].data == w[1].data and g[1].encoding == w[1].encoding
            n += 1
    assert n >= 10  # the left camera at the 10 Hz image rate after the delay
    got, want = replay.snapshot_at(replay.end_s), snaps[max(snaps)]
    assert np.array_equal(got.images["left"][1].to_array(), want.images["left"][1].to_array())


def test_the_twin_replays_its_perception_update_when_it_happened(live):
    replay, snaps, applied_s = live
    before, after = [], []
    for got, want in _pairs(replay, replay.times_s("/console/view"), snaps):
        p_got = got.twin_scene.T_world_object("ball").translation()
        p_want = want.twin_scene.T_world_object("ball").translation()
        np.testing.assert_allclose(p_got, p_want, rtol=0, atol=1e-12)
        assert got.twin_sources == want.twin_sources
        (after if got.t_s > applied_s else before).append(got)
    assert before and after
    assert before[-1].twin_sources == () and after[0].twin_sources == ("perception",)
    ball = [s.twin_scene.T_world_object("ball").translation() for s in (before[-1], after[0])]
    np.testing.assert_allclose(ball[1] - ball[0], [0.012, 0.0, 0.0], atol=1e-9)
    # one Scene object per twin version, as live: the page redraws the twin only on a change
    assert after[0].twin_scene is after[-1].twin_scene


def test_events_and_link_counters_at_the_end(live):
    replay, snaps, _ = live
    got, want = replay.snapshot_at(replay.end_s), snaps[max(snaps)]
    assert got.events == want.events
    assert got.link is not None and want.link is not None
    assert got.link["watchdog_trips"] == want.link["watchdog_trips"]


def test_the_force_plot_is_the_recorded_force_over_the_window(live):
    replay, snaps, _ = live
    replay.seek(replay.end_s)
    t, v, m = replay.force_history()
    assert len(t) == len(v) == len(m) >= 190  # 100 Hz, 2 s (less than the 10 s window)
    # each point is the mean virtual finger force the live session had at that time
    n = 0
    for ti, vi in zip(t, v, strict=True):
        s = snaps.get(_ns(ti))
        if s is not None and s.force is not None:
            assert vi == float(np.mean(s.force.finger_n))
            n += 1
    assert n >= len(t) - 1


def test_the_playhead_plays_pauses_scrubs_and_stops_at_the_end(live):
    replay, _, _ = live
    wall = replay.wall
    assert isinstance(wall, SimClock)
    replay.pause()
    replay.seek(1.0)
    assert replay.t_s == 1.0 and not replay.playing
    replay.play()
    wall.advance(0.5)
    assert replay.t_s == pytest.approx(1.5, abs=1e-12) and replay.playing
    replay.pause()
    wall.advance(1.0)
    assert replay.t_s == pytest.approx(1.5, abs=1e-12)
    replay.set_speed(0.25)
    replay.play()
    wall.advance(0.4)
    assert replay.t_s == pytest.approx(1.6, abs=1e-12)
    assert replay.snapshot().t_s == pytest.approx(1.6, abs=1e-12)
    wall.advance(100.0)  # past the end: it stops there
    assert replay.t_s == replay.end_s and not replay.playing
    replay.play()  # from the start again
    assert replay.t_s == replay.start_s
    replay.pause()
    replay.seek(-5.0)
    assert replay.t_s == replay.start_s  # clamped
    with pytest.raises(ConsoleError, match="finite"):
        replay.seek(math.nan)
    with pytest.raises(ConsoleError, match="speed"):
        replay.set_speed(3.0)
    with pytest.raises(ConsoleError, match="takes no commands"):
        replay.command_target([0.0, 0.0, 0.5])
    with pytest.raises(ConsoleError, match="unknown camera"):
        replay.stream_camera("front")


def test_the_console_app_draws_a_replay_with_its_slider(live):
    from teletwin.console.app import ConsoleApp

    replay, snaps, _ = live
    wall = replay.wall
    assert isinstance(wall, SimClock)
    replay.pause()
    replay.set_speed(1.0)
    replay.seek(replay.start_s)
    app = ConsoleApp(replay, port=0)
    try:
        panel = app.replay_panel
        assert panel is not None
        assert (panel.slider.min, panel.slider.max) == (
            round(replay.start_s, 2),
            round(replay.end_s, 2),
        )
        replay.seek(1.5)
        replay.play()
        wall.advance(0.2)
        app._redraw(status=True)
        assert panel.slider.value == pytest.approx(1.7, abs=0.005)  # the slider follows
        assert app.frames_shown >= 1  # the camera view, from the recorded image
        # the gizmo is where the recorded target was (it moved at 0.4 s)
        want = snaps[max(k for k in snaps if k <= _ns(replay.t_s))]
        np.testing.assert_allclose(app.gizmo.position, want.target_m, atol=1e-6)
        replay.pause()
        panel.slider.value = 0.5  # the operator scrubs
        panel._scrubbed()
        assert replay.t_s == pytest.approx(0.5, abs=1e-9)
    finally:
        app.server.stop()
        replay.pause()


def test_the_scanned_rgbd_frame_replays_as_its_cloud_and_the_ball_fitted_to_it(live):
    replay, snaps, applied_s = live
    arrived = [s for s in snaps.values() if s.rgbd is not None]
    assert arrived, "the RGB-D frame asked for at 0.1 s did not arrive within 2 s"
    first = min(arrived, key=lambda s: s.t_s)
    assert first.rgbd is not None
    t_arrival, frame = first.rgbd
    assert t_arrival < applied_s  # the fit (at 1.2 s) follows the frame
    assert replay.rgbd_at(t_arrival - 0.01) is None
    got = replay.rgbd_at(t_arrival + 0.001)
    assert got is not None and got.ball is None  # arrived, not fitted yet
    assert abs(got.t_s - t_arrival) <= 0.001 + 1e-9  # seen at the end of its 1 ms step
    # the recorded cloud is every 4th point of the frame's, float32, in the world
    K, depth = frame.K, frame.depth_m()
    intr = Intrinsics(K[0, 0], K[1, 1], K[0, 2], K[1, 2], depth.shape[1], depth.shape[0])
    cloud = depth_to_cloud(depth, intr, rgb=frame.rgb)
    want = frame.T_world_sensor.apply(cloud.points[::4])
    assert got.points_world_m.shape == want.shape and len(want) > 10_000
    np.testing.assert_allclose(got.points_world_m, want, rtol=0, atol=1e-6)  # float32: µm
    assert cloud.rgb is not None and got.rgb is not None
    assert np.array_equal(got.rgb, cloud.rgb[::4])
    fitted = replay.rgbd_at(applied_s + 0.01)
    assert fitted is not None and fitted.ball is not None and fitted.t_s == got.t_s
    centre, radius = fitted.ball
    want_c = snaps[max(snaps)].twin_scene.T_world_object("ball").translation()
    np.testing.assert_allclose(centre, want_c, rtol=0, atol=1e-12)
    assert radius == 0.05


def test_the_console_app_draws_the_rgbd_cloud_at_the_playhead(live):
    from teletwin.console.app import ConsoleApp

    replay, _, _ = live
    replay.pause()
    app = ConsoleApp(replay, port=0)
    try:
        panel = app.replay_panel
        assert panel is not None
        replay.seek(replay.end_s)
        app._redraw(status=True)
        assert app.view._cloud is not None and app.view._fit is not None
        assert panel.rgbd_shown is not None and panel.rgbd_shown[1]
        assert app.panels.perception_md.content.startswith("Ball fitted: r = **50.00 mm**")
        replay.seek(replay.start_s)  # scrubbed back before the scan: nothing of it shows
        app._redraw(status=True)
        assert app.view._cloud is None and app.view._fit is None
        assert panel.rgbd_shown is None and app.panels.perception_md.content == ""
    finally:
        app.server.stop()
        replay.pause()


def test_the_mission_conditions_say_what_they_said_at_the_playhead_after_a_scrub(live):
    from teletwin.console.app import ConsoleApp

    replay, _, applied_s = live
    replay.pause()
    replay.seek(replay.start_s)
    app = ConsoleApp(replay, port=0)
    try:
        panel = app.replay_panel
        assert panel is not None
        fitted = "ball fitted from RGB-D into the twin"
        app._redraw(status=True)
        assert f"⬜ {fitted}" in app.panels.mission_md.content
        replay.seek(replay.end_s)  # ahead: the judge reads what it skipped, every 0.25 s
        app._redraw(status=True)
        conds = {c.text: c for c in app.panels.judge.update(_reading_at(replay, replay.end_s))}
        assert conds[fitted].met and conds[fitted].since_s is not None
        assert applied_s <= conds[fitted].since_s <= applied_s + 0.25 + 1e-9
        assert f"✅ {fitted}" in app.panels.mission_md.content
        replay.seek(0.5)  # back before the fit: the condition is not met there
        app._redraw(status=True)
        assert f"⬜ {fitted}" in app.panels.mission_md.content
        assert panel.rejudged == 2
    finally:
        app.server.stop()
        replay.pause()


def _reading_at(replay: ReplaySession, t_s: float):
    from teletwin.console.status import mission_reading

    return mission_reading(replay.snapshot_at(t_s, with_link=False, with_images=False))


def test_the_force_limit_the_live_console_judged_against_is_replayed(tmp_path):
    path = tmp_path / "limit.mcap"
    wall = SimClock(0.0)
    cs = ConsoleSession(ConsoleConfig(mission="smoke-lever", record_path=path), wall=wall)
    cs.start(threaded=False)
    for _ in range(100):
        wall.advance(0.001)
        cs.advance()
    live = cs.force_limit_n()
    cs.stop()
    replay = ReplaySession(path, wall=SimClock(0.0))
    assert math.isfinite(live) and replay.force_limit_n() == live
    replay.stop()


def test_the_calibration_panel_shows_the_estimate_recorded_by_the_playhead(
    tmp_path, lever_calibration
):
    from teletwin.console.app import ConsoleApp

    result, clicks = lever_calibration
    path = tmp_path / "c.mcap"
    wall = SimClock(100.0)
    config = ConsoleConfig(mission="smoke-lever", delay_s=0.1, site_lag_s=0.0, record_path=path)
    cs = ConsoleSession(config, wall=wall)
    cs.start(threaded=False)
    made_s = applied_s = math.nan
    for k in range(300):
        wall.advance(0.005)
        cs.advance()
        if k == 100:
            cs.record_calibration(result, clicks, applied=False)
            made_s = cs.session.now_s
        if k == 200:
            cs.apply_calibration(result)
            cs.record_calibration(result, clicks, applied=True)
            applied_s = cs.session.now_s
    cs.stop()
    replay = ReplaySession(path, wall=SimClock(0.0))
    assert replay.calibration_at(made_s - 0.01) is None
    at_s, back, applied = replay.calibration_at(made_s + 0.05)  # type: ignore[misc]
    assert (at_s, applied) == (pytest.approx(made_s), False)
    assert back.estimate == result.estimate and back.sigma == result.sigma
    np.testing.assert_array_equal(back.covariance, result.covariance)
    assert replay.calibration_at(applied_s)[2] is True  # type: ignore[index]
    app = ConsoleApp(replay, port=0)
    try:
        md = app.calibration.result_md
        replay.seek(made_s - 0.01)
        app._redraw(status=False)
        assert md.content == "_No estimate yet._"
        replay.seek(made_s + 0.1)
        app._redraw(status=False)
        assert "lever.position.x" in md.content and "not applied._" in md.content
        assert f"Recorded at {made_s:.1f} s" in md.content
        replay.seek(replay.end_s)
        app._redraw(status=False)
        assert "applied to the twin._" in md.content
    finally:
        app.server.stop()
