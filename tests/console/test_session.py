"""The console session on an injected wall clock: real-time pacing, phantom and ghost, input."""

import numpy as np
import pytest

import teletwin.missions.common
from teletwin.clock import SimClock
from teletwin.console.session import ConsoleConfig, ConsoleSession, preview_phantom
from teletwin.errors import ConsoleError
from teletwin.master import PhantomEstimate
from teletwin.missions import MissionSettings, SessionConfig, get_mission, mission_names
from teletwin.scene import load_world

DELAY_S = 0.2


@pytest.fixture(scope="module")
def console():
    # Zhu eq. 7 without the lag model, so a new target's phantom is exact at once
    wall = SimClock(100.0)
    config = ConsoleConfig(mission="smoke-lever", delay_s=DELAY_S, site_lag_s=0.0)
    cs = ConsoleSession(config, wall=wall)
    cs.start(threaded=False)
    yield cs, wall
    cs.stop()


def _run(cs, wall, seconds, dt=0.005):
    for _ in range(round(seconds / dt)):
        wall.advance(dt)
        cs.advance()


def test_the_simulation_never_runs_ahead_of_the_wall_clock(console):
    cs, wall = console
    t0_sim, t0_wall = cs.session.now_s, wall.now_s()
    for _ in range(50):
        cs.advance()  # the wall clock does not move: nothing may run
    assert cs.session.now_s == t0_sim
    _run(cs, wall, 0.3)
    assert cs.session.now_s - t0_sim == pytest.approx(wall.now_s() - t0_wall, abs=0.002)


def test_the_phantom_moves_at_once_and_the_ghost_after_the_delay(console):
    cs, wall = console
    _run(cs, wall, 0.6)  # settle: ghost and phantom agree
    before = cs.snapshot()
    assert before.estimate is not None and before.estimate.ghost_position_m is not None
    p0 = before.estimate.position_m.copy()
    g0 = before.estimate.ghost_position_m.copy()
    step = np.array([0.0, 0.05, -0.03])
    cs.command_target(before.target_m + step)
    _run(cs, wall, 0.005)
    soon = cs.snapshot()
    # Zhu eq. 7 without a lag model: the phantom takes the new target on the next tick
    assert np.linalg.norm(soon.estimate.position_m - p0 - step) < 0.002
    assert np.linalg.norm(soon.estimate.ghost_position_m - g0) < 0.001
    _run(cs, wall, DELAY_S - 0.05)  # still less than the one-way delay τ (plus site lag)
    assert np.linalg.norm(cs.snapshot().estimate.ghost_position_m - g0) < 0.002
    _run(cs, wall, 2 * DELAY_S + 0.8)
    late = cs.snapshot()
    assert np.linalg.norm(late.estimate.ghost_position_m - g0 - step) < 0.01
    assert cs.latest_phantom is not None and cs.phantom_event.is_set()


def test_streaming_keeps_the_watchdog_quiet_and_stopping_it_holds(console):
    cs, wall = console
    _run(cs, wall, 1.0)
    snap = cs.snapshot(with_link=True)
    trips = snap.link["watchdog_trips"]
    assert snap.state is not None and not snap.state.holding
    cs.set_streaming(False)
    _run(cs, wall, 0.5 + 2 * DELAY_S + 0.2)  # watchdog 0.5 s, then the state travels back
    snap = cs.snapshot(with_link=True)
    assert snap.state.holding and snap.link["watchdog_trips"] == trips + 1
    cs.set_streaming(True)
    _run(cs, wall, 2 * DELAY_S + 0.1)
    assert not cs.snapshot().state.holding


def test_camera_frames_stream_from_the_selected_camera(console):
    cs, wall = console
    cs.stream_camera("right")
    _run(cs, wall, 0.05)
    seq = cs.snapshot().images["right"][1].seq
    _run(cs, wall, DELAY_S + 0.35)
    # 10 frames/s: at least three new right frames in 0.35 s after the first arrives
    assert cs.snapshot().images["right"][1].seq >= seq + 3
    cs.stream_camera("left")


def test_smoke_and_bad_input(console):
    cs, wall = console
    cs.set_smoke(2.0)
    _run(cs, wall, DELAY_S + 0.01)
    assert cs.session.site.smoke_beta_per_m == 2.0
    assert cs.snapshot().smoke_beta_per_m == 2.0
    with pytest.raises(ConsoleError, match="smoke density"):
        cs.set_smoke(-1.0)
    with pytest.raises(ConsoleError, match="finite"):
        cs.command_target([np.nan, 0.0, 0.0])
    with pytest.raises(ConsoleError, match="valid"):
        cs.stream_camera("front")
    with pytest.raises(ConsoleError, match="no RGB-D sensor"):
        cs.request_rgbd()


def test_logs_stay_bounded(console):
    cs, wall = console
    _run(cs, wall, 1.2)
    # 1 kHz station log trimmed to the last 2 s (plus at most 1 s between trims)
    assert len(cs.station.log.t_s) <= 3000
    t, v, m = cs.force_history()
    assert len(t) == len(v) == len(m) > 10


def test_bad_config_is_refused():
    with pytest.raises(ConsoleError, match="unknown mission"):
        ConsoleConfig(mission="moon")  # type: ignore[arg-type]
    with pytest.raises(ConsoleError, match="between 0 and 30"):
        ConsoleConfig(delay_s=-1.0)
    with pytest.raises(ConsoleError, match="not been started"):
        ConsoleSession(ConsoleConfig(), wall=SimClock()).snapshot()


def test_the_preview_is_the_stations_next_estimate(console):
    # Zhu eq. 7 without a lag model: target + current correction, drawn before the sim
    # thread has even taken the command
    cs, wall = console
    _run(cs, wall, 0.1)
    target = cs.snapshot().target_m + np.array([0.02, 0.0, 0.0])
    preview, _ = cs.preview_phantom(target)
    cs.command_target(target)
    _run(cs, wall, 0.002, dt=0.001)
    assert cs.snapshot().estimate.position_m == pytest.approx(preview, abs=2e-4)


class _Built(Exception):
    pass


def _mission_session_config(monkeypatch, name: str) -> SessionConfig:
    """The SessionConfig mission ``name``'s scripted run builds its session with."""
    seen: list[SessionConfig | None] = []

    def record(world, *, seed, config=None, server=None):
        seen.append(config)
        raise _Built

    # Both missions open their session through missions.common.run_in_session.
    monkeypatch.setattr(teletwin.missions.common, "Session", record)
    with pytest.raises(_Built):
        get_mission(name).run(load_world(name), MissionSettings())
    assert seen[0] is not None
    return seen[0]


@pytest.mark.parametrize("name", mission_names())
def test_the_console_runs_a_mission_with_the_missions_own_settings(monkeypatch, name):
    # The console once kept its own table (smoke-lever's phantom lag 0, space-ball's 60 ms,
    # against the missions' 90 ms); now both read the registry.
    scripted = _mission_session_config(monkeypatch, name)
    console = ConsoleConfig(mission=name).session_config()
    assert console == scripted
    assert (console.delay_s, console.site_lag_s) == (
        get_mission(name).defaults.delay_s,
        get_mission(name).defaults.site_lag_s,
    )
    assert ConsoleConfig(mission=name).effective_delay_s == scripted.delay_s
    # a console's own delay is the one thing it changes
    assert ConsoleConfig(mission=name, delay_s=0.7).session_config() == SessionConfig.for_mission(
        name, delay_s=0.7
    )


def test_the_session_is_built_with_the_consoles_settings(console):
    cs, _ = console
    assert cs.session.config == cs.config.session_config()
    assert cs.session.config.site_lag_s == 0.0 and cs.session.config.delay_s == DELAY_S


def test_a_preview_is_offered_only_without_the_lag_model():
    est = PhantomEstimate(
        t_s=1.0,
        position_m=np.zeros(3),
        gripper_m=0.05,
        correction_m=np.array([0.001, -0.002, 0.0]),
        ghost_position_m=None,
        ghost_gripper_m=None,
        ghost_t_s=None,
        tau_s=None,
    )
    preview = preview_phantom(0.0, est, [0.4, 0.0, 0.5])
    assert preview is not None
    p, g = preview
    assert p == pytest.approx([0.401, -0.002, 0.5], abs=1e-12) and g == 0.05
    assert preview_phantom(0.09, est, [0.4, 0.0, 0.5]) is None  # the station's estimate draws it
    assert preview_phantom(0.0, None, [0.4, 0.0, 0.5]) is None


@pytest.mark.parametrize("lag", [-0.1, float("nan"), 2.0])
def test_a_bad_site_lag_is_refused(lag):
    with pytest.raises(ConsoleError, match="site lag"):
        ConsoleConfig(site_lag_s=lag)
