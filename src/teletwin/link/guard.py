"""The site never trusts the link: the command guard and its watchdog.

:class:`CommandGuard` sits between the site's link endpoint and its controller. It accepts a
decoded :class:`~teletwin.link.messages.Command` only if it is newer than every command
accepted before, plausible (see the class) and not expired; it counts every drop by reason,
and tells the controller to hold its pose when no accepted command has arrived for
``watchdog_s`` (or the operator asked to hold). Pure logic on times passed in: no clock
reads, no sleep.

A rejected command changes no state (DESIGN §10): neither the newest seq and ``t_s`` nor the
watchdog. When the site has its own checks after this guard (workspace, NaN, range), the
caller asks :meth:`CommandGuard.check` first, runs its own checks, and only then
:meth:`CommandGuard.commit` s the command, so that acceptance is decided by both.

Sessions (a master restart). A master draws a random ``session_id`` when it starts and
stamps it on every command; its seq restarts from 0 and its clock may differ, so seq and
``t_s`` are compared only within one session. The rule, checked before anything else:

- the guard follows one session at a time, the *current* one (the first it accepts);
- a command of another session is *adopted* (it becomes current, compared afresh from
  ``(0, 0.0)``) only when the current session has **lapsed**: no command of it accepted
  for more than ``watchdog_s``, the watchdog's hold. Until then it is dropped as
  ``foreign_session``: a second master cannot hijack a live one by sending commands, the
  first step towards "one commander at a time";
- once a session has been left, its commands are dropped as ``old_session`` forever (the
  guard remembers the sessions it left), so nothing queued by a dead master runs after the
  site has moved on, whatever its seq or expiry.

This cannot tell a restarted master from a second one once the first has lapsed: whoever
commands after a lapse takes over. A site served to several masters arbitrates first
(:mod:`teletwin.link.control`: only the granted commander's commands reach this guard),
:meth:`CommandGuard.release` s the old session at a hand-over, and
:meth:`CommandGuard.readmit` s a session the arbiter grants again after it released.

Clock note: ``t_s`` and ``expires_s`` are on the master's clock. The guard compares them with
its estimate of the master's clock, ``now_s + master_offset_s`` (site time plus the
estimated offset master − site). In-process both sides share one clock and the offset is 0;
across machines a clock-sync estimate is injected as a callable.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal, get_args

from teletwin.errors import LinkError
from teletwin.link.messages import Command

__all__ = ["DROP_REASONS", "CommandGuard", "DropReason", "GuardStats"]

DropReason = Literal[
    "old_session",
    "foreign_session",
    "duplicate",
    "out_of_order",
    "future",
    "seq_jump",
    "stale",
    "expired",
]
"""Why a command was dropped, in the order the checks run."""

DROP_REASONS: tuple[DropReason, ...] = get_args(DropReason)


@dataclass(frozen=True)
class GuardStats:
    """Counters of a :class:`CommandGuard` (a snapshot).

    Attributes:
        accepted: commands accepted (committed).
        dropped: drops by reason (every reason present, zero if none).
        watchdog_trips: times the guard went from "commands flowing" to "hold" because
            ``watchdog_s`` passed without an accepted command (counted by :meth:`should_hold`).
        sessions: master sessions followed so far (1 after the first command, +1 per
            session adopted after a lapse).
    """

    accepted: int
    dropped: dict[DropReason, int]
    watchdog_trips: int
    sessions: int = 0

    @property
    def dropped_total(self) -> int:
        return sum(self.dropped.values())


class CommandGuard:
    """Site-side filter of incoming commands with a hold watchdog.

    With ``m = now_s + master_offset_s`` the site's estimate of the master's clock and
    ``(seq₀, t₀)`` the newest accepted command of the command's session (before the first
    one, ``(0, 0.0)``: a master numbers its commands from 0 on a clock that starts at 0, as
    ``MasterStation`` on a ``SimClock`` or ``WallClock`` does), a command is dropped, in this
    order of checks, if

    - ``old_session``: its session is one the guard has left (see the module docstring);
    - ``foreign_session``: its session is not the current one, and the current one has not
      lapsed (a command of it accepted within ``watchdog_s``);
    - ``duplicate``: its seq equals seq₀ (of an accepted command);
    - ``out_of_order``: its seq is below seq₀;
    - ``future``: ``t_s > m + max_lead_s`` — issued later than the master's clock can read
      now, beyond the clock-sync error the lead allows;
    - ``seq_jump``: ``seq − seq₀ > max_command_rate_hz · max(t_s − t₀, 0) + max_seq_gap`` —
      more commands than the master could have issued (and the link lost) since seq₀;
    - ``stale``: ``t_s`` is older than t₀ (of an accepted command), or older than
      ``m − max_age_s``;
    - ``expired``: ``expires_s < m``.

    The plausibility checks (``future``, ``seq_jump``) keep one corrupt or hostile command
    from moving the guard's reference so far ahead that every later genuine command is
    dropped as out of order (a lockout that holds the arm forever).

    Args:
        watchdog_s: hold when no command has been accepted for this long, seconds > 0.
        max_age_s: optionally also drop commands issued more than this long ago (must
            exceed the link delay, or nothing is ever accepted). None = only expiry counts.
        max_lead_s: how far ``t_s`` may be ahead of the estimated master clock, seconds
            >= 0; None = ``watchdog_s`` (the lease).
        max_command_rate_hz: the fastest a master issues commands, Hz > 0 (the master's
            loop runs at 1 kHz).
        max_seq_gap: seq slack on top of that rate (bursts at one time stamp), >= 0.
        master_offset_s: estimated master clock − site clock, seconds: a number, or a
            callable returning the current estimate (a clock-sync filter).
    """

    def __init__(
        self,
        *,
        watchdog_s: float,
        max_age_s: float | None = None,
        max_lead_s: float | None = None,
        max_command_rate_hz: float = 1000.0,
        max_seq_gap: int = 100,
        master_offset_s: float | Callable[[], float] = 0.0,
    ) -> None:
        _positive("watchdog_s", watchdog_s)
        if max_age_s is not None:
            _positive("max_age_s", max_age_s)
        if max_lead_s is not None:
            _positive("max_lead_s", max_lead_s, allow_zero=True)
        _positive("max_command_rate_hz", max_command_rate_hz)
        if isinstance(max_seq_gap, bool) or not isinstance(max_seq_gap, int) or max_seq_gap < 0:
            raise LinkError(f"CommandGuard: max_seq_gap={max_seq_gap!r} must be an integer >= 0")
        if not callable(master_offset_s):
            _finite("master_offset_s", master_offset_s)
        self.watchdog_s = float(watchdog_s)
        self.max_age_s = max_age_s
        self.max_lead_s = self.watchdog_s if max_lead_s is None else float(max_lead_s)
        self.max_command_rate_hz = float(max_command_rate_hz)
        self.max_seq_gap = max_seq_gap
        self._offset = master_offset_s
        self._current: Command | None = None
        self._left_sessions: set[int] = set()
        self._sessions = 0
        self._accepted_at_s = -math.inf
        self._accepted = 0
        self._dropped: dict[DropReason, int] = dict.fromkeys(DROP_REASONS, 0)
        self._trips = 0
        self._tripped = True  # no command yet: holding, but that is not a trip

    def master_time_s(self, now_s: float) -> float:
        """The site's estimate of the master's clock at site time ``now_s``.

        Raises:
            LinkError: if an injected offset estimate is not a finite number.
        """
        offset = self._offset() if callable(self._offset) else self._offset
        return now_s + _finite("master_offset_s", offset)

    def accept(self, command: Command, now_s: float) -> DropReason | None:
        """Offer a command received at site time ``now_s``: check, then count or commit.

        Returns:
            None if accepted (it becomes :attr:`current`), else the reason it was dropped.
        """
        reason = self.check(command, now_s)
        if reason is not None:
            self.count_drop(reason)
            return reason
        self.commit(command, now_s)
        return None

    def check(self, command: Command, now_s: float) -> DropReason | None:
        """Why ``command`` would be dropped at site time ``now_s``, or None; changes nothing."""
        master_now_s = self.master_time_s(now_s)
        newest = self._current
        if command.session_id in self._left_sessions:
            return "old_session"
        if newest is not None and command.session_id != newest.session_id:
            if not self._lapsed(now_s):
                return "foreign_session"
            newest = None  # a new session: compared afresh
        ref_seq, ref_t_s = (0, 0.0) if newest is None else (newest.seq, newest.t_s)
        if newest is not None:
            if command.seq == newest.seq:
                return "duplicate"
            if command.seq < newest.seq:
                return "out_of_order"
        if command.t_s > master_now_s + self.max_lead_s:
            return "future"
        elapsed_s = max(command.t_s - ref_t_s, 0.0)
        if command.seq - ref_seq > self.max_command_rate_hz * elapsed_s + self.max_seq_gap:
            return "seq_jump"
        if newest is not None and command.t_s < newest.t_s:
            return "stale"
        if self.max_age_s is not None and command.t_s < master_now_s - self.max_age_s:
            return "stale"
        if command.expires_s < master_now_s:
            return "expired"
        return None

    def count_drop(self, reason: DropReason) -> None:
        """Count a drop that :meth:`check` reported (the command changes nothing else)."""
        self._dropped[reason] += 1

    def commit(self, command: Command, now_s: float) -> None:
        """Adopt a command :meth:`check` passed (and the site's own checks accepted).

        Raises:
            LinkError: if :meth:`check` would drop it (a caller's bug, never adopted).
        """
        reason = self.check(command, now_s)
        if reason is not None:
            raise LinkError(
                f"CommandGuard.commit: command seq={command.seq} fails the guard ({reason}); "
                "commit only what check() passed"
            )
        old = self._current
        if old is None or old.session_id != command.session_id:
            if old is not None:
                self._left_sessions.add(old.session_id)
            self._sessions += 1
        self._current = command
        self._accepted_at_s = now_s
        self._accepted += 1
        self._tripped = False

    def release(self) -> None:
        """Leave the current session now: hold, and drop its commands as ``old_session``.

        For an explicit hand-over (:mod:`teletwin.link.control`): the next commander's first
        command is adopted at once instead of after the watchdog's lapse. Not a watchdog trip.
        """
        if self._current is not None:
            self._left_sessions.add(self._current.session_id)
        self._current = None
        self._accepted_at_s = -math.inf
        self._tripped = True

    def readmit(self, session_id: int) -> None:
        """Hear a session this guard has left again (its seq and ``t_s`` compared afresh).

        For an explicit grant (:mod:`teletwin.link.control`): a commander that released, or
        went away, and asked again is granted by the arbiter, and its commands must then be
        taken, not dropped as ``old_session``. The caller drops what the session sent before
        it asked (the site server compares stamps with its request's): nothing from before
        the grant may run.
        """
        self._left_sessions.discard(session_id)

    @property
    def current(self) -> Command | None:
        """The newest accepted command (None before the first)."""
        return self._current

    def should_hold(self, now_s: float) -> bool:
        """True if the site must hold its pose at ``now_s``.

        Holds before the first accepted command, when the newest command says ``"hold"``,
        and when more than ``watchdog_s`` has passed since the last accepted one (watchdog).
        """
        if self._current is None:
            return True
        if self._lapsed(now_s):
            if not self._tripped:
                self._tripped = True
                self._trips += 1
            return True
        return self._current.mode == "hold"

    def _lapsed(self, now_s: float) -> bool:
        # The watchdog's condition: no command accepted for more than watchdog_s.
        return now_s - self._accepted_at_s > self.watchdog_s

    @property
    def session_id(self) -> int | None:
        """The current session (of the newest accepted command), or None before the first."""
        return None if self._current is None else self._current.session_id

    def target(self, now_s: float) -> Command | None:
        """The command to track at ``now_s``, or None to hold."""
        return None if self.should_hold(now_s) else self._current

    def stats(self) -> GuardStats:
        """A snapshot of the counters."""
        return GuardStats(
            accepted=self._accepted,
            dropped=dict(self._dropped),
            watchdog_trips=self._trips,
            sessions=self._sessions,
        )


def _finite(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise LinkError(f"CommandGuard: {name}={value!r} must be a finite number")
    return float(value)


def _positive(name: str, value: object, *, allow_zero: bool = False) -> None:
    v = _finite(name, value)
    if v < 0.0 or (v == 0.0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise LinkError(f"CommandGuard: {name}={value!r} must be finite and {bound}")
