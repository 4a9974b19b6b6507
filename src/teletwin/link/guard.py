"""The site never trusts the link: the command guard and its watchdog.

:class:`CommandGuard` sits between the site's link endpoint and its controller. It accepts a
decoded :class:`~teletwin.link.messages.Command` only if it is newer than every command
accepted before and not expired, counts every drop by reason, and tells the controller to
hold its pose when no valid command has arrived for ``watchdog_s`` (or the operator asked to
hold). Pure logic on times passed in: no clock reads, no sleep.

Clock note: ``expires_s`` and ``t_s`` are on the master's clock and compared with the site's
``now_s``; on the embedded default both sides share one SimClock, across machines the clocks
must be synchronised (or the master stamps expiry in site time).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from teletwin.errors import LinkError
from teletwin.link.messages import Command

__all__ = ["CommandGuard", "DropReason", "GuardStats"]

DropReason = Literal["duplicate", "out_of_order", "stale", "expired"]
"""Why a command was dropped, in the order the checks run."""


@dataclass(frozen=True)
class GuardStats:
    """Counters of a :class:`CommandGuard` (a snapshot).

    Attributes:
        accepted: commands accepted.
        dropped: drops by reason (every reason present, zero if none).
        watchdog_trips: times the guard went from "commands flowing" to "hold" because
            ``watchdog_s`` passed without a valid command (counted by :meth:`should_hold`).
    """

    accepted: int
    dropped: dict[DropReason, int]
    watchdog_trips: int

    @property
    def dropped_total(self) -> int:
        return sum(self.dropped.values())


class CommandGuard:
    """Site-side filter of incoming commands with a hold watchdog.

    A command is dropped, in this order of checks, if its seq equals the newest accepted one
    (``duplicate``), is below it (``out_of_order``), its ``t_s`` is older than the newest
    accepted command's ``t_s`` or older than ``now_s - max_age_s`` (``stale``), or
    ``expires_s < now_s`` (``expired``).

    Args:
        watchdog_s: hold when no valid command has been accepted for this long, seconds > 0.
        max_age_s: optionally also drop commands issued more than this long ago (must
            exceed the link delay, or nothing is ever accepted). None = only expiry counts.
    """

    def __init__(self, *, watchdog_s: float, max_age_s: float | None = None) -> None:
        if not (math.isfinite(watchdog_s) and watchdog_s > 0.0):
            raise LinkError(f"CommandGuard: watchdog_s={watchdog_s!r} must be finite and > 0")
        if max_age_s is not None and not (math.isfinite(max_age_s) and max_age_s > 0.0):
            raise LinkError(f"CommandGuard: max_age_s={max_age_s!r} must be finite and > 0")
        self.watchdog_s = float(watchdog_s)
        self.max_age_s = max_age_s
        self._current: Command | None = None
        self._accepted_at_s = -math.inf
        self._accepted = 0
        self._dropped: dict[DropReason, int] = {
            "duplicate": 0,
            "out_of_order": 0,
            "stale": 0,
            "expired": 0,
        }
        self._trips = 0
        self._tripped = True  # no command yet: holding, but that is not a trip

    def accept(self, command: Command, now_s: float) -> DropReason | None:
        """Offer a command received at site time ``now_s``.

        Returns:
            None if accepted (it becomes :attr:`current`), else the reason it was dropped.
        """
        reason = self._check(command, now_s)
        if reason is not None:
            self._dropped[reason] += 1
            return reason
        self._current = command
        self._accepted_at_s = now_s
        self._accepted += 1
        self._tripped = False
        return None

    def _check(self, command: Command, now_s: float) -> DropReason | None:
        newest = self._current
        if newest is not None:
            if command.seq == newest.seq:
                return "duplicate"
            if command.seq < newest.seq:
                return "out_of_order"
            if command.t_s < newest.t_s:
                return "stale"
        if self.max_age_s is not None and command.t_s < now_s - self.max_age_s:
            return "stale"
        if command.expires_s < now_s:
            return "expired"
        return None

    @property
    def current(self) -> Command | None:
        """The newest accepted command (None before the first)."""
        return self._current

    def should_hold(self, now_s: float) -> bool:
        """True if the site must hold its pose at ``now_s``.

        Holds before the first valid command, when the newest command says ``"hold"``, and
        when more than ``watchdog_s`` has passed since the last valid command (watchdog).
        """
        if self._current is None:
            return True
        if now_s - self._accepted_at_s > self.watchdog_s:
            if not self._tripped:
                self._tripped = True
                self._trips += 1
            return True
        return self._current.mode == "hold"

    def target(self, now_s: float) -> Command | None:
        """The command to track at ``now_s``, or None to hold."""
        return None if self.should_hold(now_s) else self._current

    def stats(self) -> GuardStats:
        """A snapshot of the counters."""
        return GuardStats(
            accepted=self._accepted, dropped=dict(self._dropped), watchdog_trips=self._trips
        )
