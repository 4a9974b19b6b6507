"""The pacer never runs the simulation ahead of the wall clock and says when it falls behind."""

import pytest

from teletwin.console.pacing import RealtimePacer
from teletwin.errors import ConsoleError


def test_steps_follow_wall_time_and_never_run_ahead():
    pacer = RealtimePacer(step_s=0.001, start_wall_s=10.0, max_steps=1000)
    sim = 0.0
    for wall in (10.0, 10.0004, 10.0031, 10.1, 10.1):
        rep = pacer.plan(wall, sim)
        sim += rep.steps * 0.001
        # never ahead of the wall clock, and at most one step behind it
        assert sim <= (wall - 10.0) + 1e-9
        assert (wall - 10.0) - sim < 0.001 + 1e-9
    assert sim == pytest.approx(0.1)


def test_max_steps_caps_one_round():
    pacer = RealtimePacer(step_s=0.001, start_wall_s=0.0, max_steps=20)
    rep = pacer.plan(0.1, 0.0)
    assert rep.steps == 20
    # 100 ms due, 20 ms granted: 80 ms still behind
    assert rep.behind_s == pytest.approx(0.08)
    assert rep.falling_behind


def test_backlog_beyond_the_limit_is_dropped_and_counted():
    pacer = RealtimePacer(step_s=0.001, start_wall_s=0.0, max_steps=10_000, max_behind_s=0.25)
    rep = pacer.plan(2.0, 0.0)  # the machine stalled for 2 s
    assert rep.steps == 250  # only the last 250 ms are run
    assert rep.dropped_s == pytest.approx(1.75)
    # after the drop the mapping moved: 10 ms later, 10 more steps
    rep2 = pacer.plan(2.01, 0.25)
    assert rep2.steps == 10
    assert rep2.dropped_s == pytest.approx(1.75)


def test_keeping_up_is_not_reported_as_falling_behind():
    pacer = RealtimePacer(step_s=0.001, start_wall_s=0.0)
    assert not pacer.plan(0.005, 0.0).falling_behind


@pytest.mark.parametrize("kw", [{"step_s": 0.0}, {"step_s": float("nan")}, {"max_steps": 0}])
def test_bad_settings_are_refused(kw):
    args = {"step_s": 0.001, "start_wall_s": 0.0, **kw}
    with pytest.raises(ConsoleError):
        RealtimePacer(**args)


def test_every_wall_second_is_simulated_owed_or_dropped():
    # A machine at a quarter of this one's speed: a 1 ms step costs 1.33 ms of wall time, and
    # now and then it stalls. The simulation falls behind and drops backlog, and the books
    # balance at every report.
    pacer = RealtimePacer(step_s=0.001, start_wall_s=50.0, start_sim_s=2.0, max_steps=20)
    sim, wall = 2.0, 50.0
    rep = pacer.plan(wall, sim)
    for k in range(400):
        rep = pacer.plan(wall, sim)
        sim += rep.steps * 0.001
        assert rep.wall_s == wall
        assert sim + rep.behind_s + rep.dropped_s == pytest.approx(wall - 48.0, abs=1e-6)
        assert sim <= wall - 48.0 + 1e-9  # never ahead
        wall += 0.0005 + rep.steps * 0.00133 + (0.3 if k % 100 == 99 else 0.0)
    assert rep.dropped_s > 0.3 and rep.falling_behind
