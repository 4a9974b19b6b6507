"""The console's session in a process of its own: snapshots, commands, bad input, ending."""

import time

import numpy as np
import pytest

from teletwin.console.process import SessionProcess
from teletwin.console.session import ConsoleConfig
from teletwin.errors import ConsoleError

_SPAWNED_AT_S: list[float] = []  # time.monotonic() just before the child was started


@pytest.fixture(scope="module")
def site():
    # without the lag model, so a target's preview is the station's next estimate
    sp = SessionProcess(ConsoleConfig(mission="smoke-lever", delay_s=0.1, site_lag_s=0.0))
    _SPAWNED_AT_S.append(time.monotonic())
    sp.start()
    yield sp
    sp.stop()


def _books(snap) -> float:
    """Simulated + still owed + dropped time, s: the child's wall clock less a constant."""
    return snap.t_s + snap.pace.behind_s + snap.pace.dropped_s


def test_snapshots_follow_the_wall_clock_and_carry_the_camera(site, wait_until):
    # Nothing here depends on this machine's speed: a loaded or slow machine runs fewer
    # steps, and what it cannot run is owed or dropped and counted, never lost.
    s0 = site.snapshot()
    assert wait_until(lambda: site.snapshot().t_s > s0.t_s + 0.2, 30.0)
    s1 = site.snapshot()
    # the child's clock is the wall clock: it has not run longer than the child has lived
    assert 0.0 < s1.pace.wall_s <= time.monotonic() - _SPAWNED_AT_S[0]
    wall_s = s1.pace.wall_s - s0.pace.wall_s
    assert wall_s >= s1.t_s - s0.t_s - 0.25  # it catches up at most its 0.25 s backlog
    # every wall second the child saw was simulated, owed or dropped (to a step)
    assert _books(s1) - _books(s0) == pytest.approx(wall_s, abs=1e-3)
    assert wait_until(lambda: "left" in site.snapshot().images, 30.0)
    assert site.snapshot().twin_scene.name == site.world.scene.name
    assert site.force_limit_n() > 0


def test_a_target_reaches_the_phantom_and_is_pending_until_then(site, wait_until):
    s0 = site.snapshot()
    target = s0.target_m + np.array([0.02, 0.0, 0.0])
    preview, _ = site.preview_phantom(target)
    site.command_target(target)
    assert site.target_pending()
    assert wait_until(lambda: not site.target_pending(), 30.0)
    assert site.phantom_event.wait(30.0)
    est = site.snapshot().estimate
    assert est.position_m == pytest.approx(preview, abs=1e-3)
    assert site.snapshot().target_m == pytest.approx(target, abs=1e-12)


def test_bad_input_raises_at_once(site):
    with pytest.raises(ConsoleError, match="finite"):
        site.command_target([np.nan, 0.0, 0.5])
    with pytest.raises(ConsoleError, match="smoke density"):
        site.set_smoke(-1.0)
    with pytest.raises(ConsoleError, match="no RGB-D sensor"):
        site.request_rgbd()
    with pytest.raises(ConsoleError, match="unknown camera"):
        site.stream_camera("top")


def test_a_dead_site_is_reported_not_hung(wait_until):
    sp = SessionProcess(ConsoleConfig(mission="smoke-lever"))
    with pytest.raises(ConsoleError, match="not been started"):
        sp.snapshot()
    sp.start()
    sp._proc.kill()
    assert wait_until(lambda: sp._failure is not None, 30.0)
    with pytest.raises(ConsoleError, match="stopped"):
        sp.snapshot()
    with pytest.raises(ConsoleError, match="stopped"):
        sp.command_target([0.4, 0.0, 0.6])
    sp.stop()
    assert not sp._proc.is_alive()
