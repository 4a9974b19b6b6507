"""The console's session in a process of its own: snapshots, commands, bad input, ending."""

import time

import numpy as np
import pytest

from teletwin.console.process import SessionProcess
from teletwin.console.session import ConsoleConfig
from teletwin.errors import ConsoleError


@pytest.fixture(scope="module")
def site():
    sp = SessionProcess(ConsoleConfig(mission="smoke-lever", delay_s=0.1))
    sp.start()
    yield sp
    sp.stop()


def test_snapshots_follow_the_wall_clock_and_carry_the_camera(site, wait_until):
    t0, w0 = site.snapshot().t_s, time.monotonic()
    time.sleep(0.5)
    dt_sim = site.snapshot().t_s - t0
    assert dt_sim == pytest.approx(time.monotonic() - w0, abs=0.15)
    assert wait_until(lambda: "left" in site.snapshot().images, 2.0)
    assert site.snapshot().twin_scene.name == site.world.scene.name
    assert site.force_limit_n() > 0


def test_a_target_reaches_the_phantom_and_is_pending_until_then(site, wait_until):
    s0 = site.snapshot()
    target = s0.target_m + np.array([0.02, 0.0, 0.0])
    preview, _ = site.preview_phantom(target)
    site.command_target(target)
    assert site.target_pending()
    assert wait_until(lambda: not site.target_pending(), 1.0)
    assert site.phantom_event.wait(1.0)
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
    assert wait_until(lambda: sp._failure is not None, 5.0)
    with pytest.raises(ConsoleError, match="stopped"):
        sp.snapshot()
    with pytest.raises(ConsoleError, match="stopped"):
        sp.command_target([0.4, 0.0, 0.6])
    sp.stop()
    assert not sp._proc.is_alive()
