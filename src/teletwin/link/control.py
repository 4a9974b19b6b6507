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
  as ``not_commander``;
- the announcement never names the commander's session id, only a digest of it keyed with
  the epoch (:func:`commander_tag`): every master hears it, and a session id is all that
  tells the commander's commands and release from another's, so a master that heard it
  could command and release in the commander's name. A master compares the digest of its
  own session (:meth:`ControlView.commands`).

Pure logic on times passed in, like :class:`~teletwin.link.guard.CommandGuard`.
"""

from __future__ import annotations

import functools
import hashlib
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
    "AnnouncedCommander",
    "Commander",
    "ControlArbiter",
    "ControlView",
    "commander_tag",
    "parse_commander",
]

CONTROL_REQUEST = "control.request"
"""Master → site: ``{session_id, name, site_epoch}`` — let this session command."""
CONTROL_RELEASE = "control.release"
"""Master → site: ``{session_id}`` — this session stops commanding."""
CONTROL_COMMANDER = "control.commander"
"""Site → masters: ``{commander_tag, name, site_epoch, clock_synced}`` — who commands
(:func:`commander_tag` of its session; ``NO_SESSION``: none), and whether the site has
estimated the commander's clock yet (before it has, it cannot tell a fresh command from an
expired one and drops them)."""
NO_SESSION = -1


@functools.lru_cache(maxsize=16)
def commander_tag(session_id: int, site_epoch: int) -> int:
    """What the site announces for the commander's session: a digest in [0, 2**63).

    BLAKE2b of the session id keyed with the site's epoch: equal for equal inputs, and it
    does not give the session id back (finding one that matches is a search of 2**63), so
    hearing it does not let another master send in the commander's name. Keyed with the
    epoch, the tag of one session differs from one site process to the next. Cached: a
    station asks whether it commands on every command of its 1 kHz loop (0.9 µs a digest).
    """
    key = (int(site_epoch) % 2**64).to_bytes(8, "big")
    msg = (int(session_id) % 2**64).to_bytes(8, "big")
    digest = hashlib.blake2b(msg, digest_size=8, key=key).digest()
    return int.from_bytes(digest, "big") >> 1


@dataclass(frozen=True)
class Commander:
    """The master that commands the site (the site's record): its session id and its name."""

    session_id: int
    name: str


@dataclass(frozen=True)
class AnnouncedCommander:
    """The commander as masters hear it: :func:`commander_tag` of its session, and its name."""

    tag: int
    name: str


@dataclass(frozen=True)
class ControlView:
    """What a master knows from the site's newest ``control.commander`` event.

    Attributes:
        commander: who commands (its tag and name), or None.
        site_epoch: the announcing site's epoch.
        t_s: the event's site time, seconds.
        clock_synced: the site has an estimate of the commander's clock.
    """

    commander: AnnouncedCommander | None
    site_epoch: int
    t_s: float
    clock_synced: bool = False

    def commands(self, session_id: int) -> bool:
        """True if ``session_id`` is the commander (its tag is the one announced)."""
        c = self.commander
        return c is not None and c.tag == commander_tag(session_id, self.site_epoch)


def parse_commander(ev: Event) -> ControlView | None:
    """The :class:`ControlView` of a ``control.commander`` event, None if malformed."""
    if ev.name != CONTROL_COMMANDER:
        return None
    tag, name, epoch = (ev.data.get(k) for k in ("commander_tag", "name", "site_epoch"))
    if not (_is_int(tag) and _is_int(epoch) and isinstance(name, str)):
        return None
    commander = None if tag == NO_SESSION else AnnouncedCommander(int(tag), name)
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
                "commander_tag": NO_SESSION
                if c is None
                else commander_tag(c.session_id, self.site_epoch),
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
