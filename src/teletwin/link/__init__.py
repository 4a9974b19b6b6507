"""The link between master and site: clocks, messages, delay line, command guard."""

from teletwin.link.clock import Clock, SimClock, WallClock

__all__ = ["Clock", "SimClock", "WallClock"]
