import math
from types import SimpleNamespace

import pytest

import teletwin.clock
from teletwin.clock import Clock, SimClock, WallClock
from teletwin.errors import ClockError


def test_sim_clock_advances_and_sets():
    clock = SimClock(1.5)
    assert clock.now_s() == 1.5
    assert clock.advance(0.25) == 1.75
    clock.set(10.0)
    assert clock.now_s() == 10.0
    clock.set(10.0)  # setting to the same time is not going backwards
    assert clock.now_s() == 10.0


@pytest.mark.parametrize("bad", [-1e-9, math.nan, math.inf])
def test_sim_clock_rejects_bad_advance(bad):
    clock = SimClock()
    with pytest.raises(ClockError, match="dt_s"):
        clock.advance(bad)
    assert clock.now_s() == 0.0


def test_sim_clock_rejects_going_backwards():
    clock = SimClock(5.0)
    with pytest.raises(ClockError, match="monotonic"):
        clock.set(4.999)
    assert clock.now_s() == 5.0


def test_sim_clock_rejects_non_finite_start():
    with pytest.raises(ClockError, match="start_s"):
        SimClock(math.nan)


def test_wall_clock_is_monotonic_time_shifted_to_its_start(monkeypatch):
    # The system's monotonic clock injected: exact, whatever this machine's speed or load.
    ticks = iter([5000.0, 5000.25, 5003.5])
    monkeypatch.setattr(teletwin.clock, "time", SimpleNamespace(monotonic=lambda: next(ticks)))
    clock = WallClock(100.0)
    assert clock.now_s() == 100.25
    assert clock.now_s() == 103.5


def test_both_satisfy_the_protocol():
    assert isinstance(SimClock(), Clock)
    assert isinstance(WallClock(), Clock)
