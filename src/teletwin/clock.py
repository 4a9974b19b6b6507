"""Clocks: every component takes one; nothing else reads the system time.

The embedded default runs on a :class:`SimClock` (advanced explicitly, deterministic, faster
than real time); the console and the Zenoh link run on a :class:`WallClock`.
"""

from __future__ import annotations

import math
import time
from typing import Protocol, runtime_checkable

from teletwin.errors import ClockError

__all__ = ["Clock", "ShiftedClock", "SimClock", "WallClock"]


@runtime_checkable
class Clock(Protocol):
    """A source of monotonic time in seconds."""

    def now_s(self) -> float:
        """Current time, seconds; never decreases."""
        ...


class SimClock:
    """A simulated clock, advanced explicitly by whoever drives the simulation.

    Args:
        start_s: initial time, seconds (finite).

    Raises:
        ClockError: if a time is not finite or would move the clock backwards.
    """

    __slots__ = ("_t_s",)

    def __init__(self, start_s: float = 0.0) -> None:
        self._t_s = _finite(start_s, "start_s")

    def now_s(self) -> float:
        """Current simulated time, seconds."""
        return self._t_s

    def advance(self, dt_s: float) -> float:
        """Move the clock forward by ``dt_s`` ≥ 0 seconds and return the new time."""
        dt_s = _finite(dt_s, "dt_s")
        if dt_s < 0.0:
            raise ClockError(f"SimClock.advance: dt_s={dt_s!r} is negative; must be >= 0")
        self._t_s += dt_s
        return self._t_s

    def set(self, t_s: float) -> None:
        """Jump to ``t_s`` ≥ the current time (the clock is monotonic)."""
        t_s = _finite(t_s, "t_s")
        if t_s < self._t_s:
            raise ClockError(
                f"SimClock.set: t_s={t_s!r} is before the current time {self._t_s!r}; "
                "the clock is monotonic"
            )
        self._t_s = t_s

    def __repr__(self) -> str:
        return f"SimClock(t_s={self._t_s!r})"


class WallClock:
    """The wall clock: ``time.monotonic`` shifted so that it starts at ``start_s``.

    This is the only place in teletwin allowed to read the system time.
    """

    __slots__ = ("_offset_s",)

    def __init__(self, start_s: float = 0.0) -> None:
        self._offset_s = _finite(start_s, "start_s") - time.monotonic()

    def now_s(self) -> float:
        """Seconds since construction, plus ``start_s``."""
        return time.monotonic() + self._offset_s


class ShiftedClock:
    """Another clock plus a fixed offset: a second machine whose clock was never set alike.

    Args:
        clock: the clock read.
        offset_s: this clock reads ``offset_s`` more, seconds.
    """

    __slots__ = ("_clock", "offset_s")

    def __init__(self, clock: Clock, offset_s: float) -> None:
        self._clock = clock
        self.offset_s = _finite(offset_s, "offset_s")

    def now_s(self) -> float:
        return self._clock.now_s() + self.offset_s


def _finite(value: float, name: str) -> float:
    value = float(value)
    if not math.isfinite(value):
        raise ClockError(f"clock: {name}={value!r} is not a finite number of seconds")
    return value
