"""One commander at a time: the site's arbitration between masters, and its epoch.

Several masters may watch one site; one commands it. The site keeps the *commander* (a
master's session id and name) and tells everyone who it is in a ``control.commander`` event,
when it changes and once a second. A master asks with ``control.request`` and gives up with
``control.release`` (both events on the request key). The rule, at the site:

- a request is granted when nobody commands, the requester already does, or the commander
  released or went away (its liveliness token was withdrawn: :meth:`ControlArbiter.gone`);
  a live commander is never displaced by another's request — hand-over is explicit: the
  commander releases, then the other asks;
- a request names the site's *epoch*, the random number a site process draws when it
  starts and announces with the commander; a request for another epoch (sent to a site
  before it restarted) is refused, and so are the commands of any session the new site did
  not grant: nothing queued before a site's loss runs on the site that replaced it;
- only the commander's commands reach the site's guard; the others are dropped and counted
  as ``not_commander``.

Pure logic on times passed in, like :class:`~teletwin.link.guard.CommandGuard`.
"""

from __future__ import annotations

import secrets
from collections import Counter
from dataclasses import dataclass
from typing import TypeGuard

from teletwin.link.messages import Command, Event

__all__ = [
    "CONTROL_COMMANDER",
    "CONTROL_RELEASE",
    "CONTROL_REQUEST",
    "NO_SESSION",
    "Commander",
    "ControlArbiter",
    "ControlView",
    "parse_commander",
]

CONTROL_REQUEST = "control.request"
"""Master → site: ``{session_id, name, site_epoch}`` — let this session command."""
CONTROL_RELEASE = "control.release"
"""Master → site: ``{session_id}`` — this session stops commanding."""
CONTROL_COMMANDER = "control.commander"
"""Site → masters: ``{session_id, name, site_epoch, clock_synced}`` — who commands
(``NO_SESSION``: none), and whether the site has estimated the commander's clock yet (before
it has, it cannot tell a fresh command from an expired one and drops them)."""
NO_SESSION = -1


@dataclass(frozen=True)
class Commander:
    """The master that commands the site: its session id and its name (its user)."""

    session_id: int
    name: str


@dataclass(frozen=True)
class ControlView:
    """What a master knows from the site's newest ``control.commander`` event.

    Attributes:
        commander: who commands, or None.
        site_epoch: the announcing site's epoch.
        t_s: the event's site time, seconds.
        clock_synced: the site has an estimate of the commander's clock.
    """

    commander: Commander | None
    site_epoch: int
    t_s: float
    clock_synced: bool = False

    def commands(self, session_id: int) -> bool:
        """True if ``session_id`` is the commander."""
        return self.commander is not None and self.commander.session_id == session_id


def parse_commander(ev: Event) -> ControlView | None:
    """The :class:`ControlView` of a ``control.commander`` event, None if malformed."""
    if ev.name != CONTROL_COMMANDER:
        return None
    sid, name, epoch = (ev.data.get(k) for k in ("session_id", "name", "site_epoch"))
    if not (_is_int(sid) and _is_int(epoch) and isinstance(name, str)):
        return None
    commander = None if sid == NO_SESSION else Commander(int(sid), name)
    return ControlView(commander, int(epoch), ev.t_s, ev.data.get("clock_synced") is True)


class ControlArbiter:
    """The site's record of who commands (see the module docstring).

    Args:
        site_epoch: this site process's epoch; None draws one from the operating system.

    Attributes:
        refused: requests and commands refused, by reason (``wrong_epoch``, ``busy``,
            ``bad_request``, ``not_commander``, ``not_commander_release``).
        changes: how many times the commander changed.
    """

    def __init__(self, *, site_epoch: int | None = None) -> None:
        self.site_epoch = secrets.randbits(62) if site_epoch is None else int(site_epoch)
        self.commander: Commander | None = None
        self.refused: Counter[str] = Counter()
        self.changes = 0

    def allows(self, cmd: Command) -> bool:
        """True if ``cmd`` comes from the commander; else counted as ``not_commander``."""
        if self.commander is not None and cmd.session_id == self.commander.session_id:
            return True
        self.refused["not_commander"] += 1
        return False

    def handle(self, ev: Event) -> bool:
        """Take a ``control.request`` or ``control.release``; True if the commander changed.

        Anything malformed is refused and counted, never raised.
        """
        d = ev.data
        sid = d.get("session_id")
        if not _is_int(sid) or not 0 <= int(sid) < 2**63:
            self.refused["bad_request"] += 1
            return False
        sid = int(sid)
        if ev.name == CONTROL_RELEASE:
            if self.commander is None or self.commander.session_id != sid:
                self.refused["not_commander_release"] += 1
                return False
            return self._set(None)
        name, epoch = d.get("name"), d.get("site_epoch")
        if not (isinstance(name, str) and name and _is_int(epoch)):
            self.refused["bad_request"] += 1
            return False
        if int(epoch) != self.site_epoch:
            self.refused["wrong_epoch"] += 1
            return False
        if self.commander is not None and self.commander.session_id != sid:
            self.refused["busy"] += 1
            return False
        return self._set(Commander(sid, name))

    def gone(self, name: str) -> bool:
        """The master called ``name`` went away; True if it was the commander (now none)."""
        if self.commander is not None and self.commander.name == name:
            return self._set(None)
        return False

    def announcement(self, *, seq: int, t_s: float, clock_synced: bool = False) -> Event:
        """The ``control.commander`` event to broadcast now."""
        c = self.commander
        return Event(
            seq=seq,
            t_s=t_s,
            name=CONTROL_COMMANDER,
            data={
                "session_id": NO_SESSION if c is None else c.session_id,
                "name": "" if c is None else c.name,
                "site_epoch": self.site_epoch,
                "clock_synced": clock_synced,
            },
        )

    def _set(self, commander: Commander | None) -> bool:
        if commander == self.commander:
            return False
        self.commander = commander
        self.changes += 1
        return True


def _is_int(v: object) -> TypeGuard[int]:
    return isinstance(v, int) and not isinstance(v, bool)
