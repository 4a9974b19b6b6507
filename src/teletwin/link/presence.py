"""Presence over Zenoh: each side declares a liveliness token and watches the other's.

A token lives as long as its session: Zenoh withdraws it when the session closes, and when
the peer's connection dies — at once if the peer's kernel closes the socket (the process was
killed), else after the lease (≤ 1 s, :data:`~teletwin.link.zenoh_config.DEFAULT_LEASE_S`)
without keep-alives (the machine or the network went away). :class:`Presence` turns those
appearances and withdrawals into a small state — how many peers are present, when the last
one left — that a master's loop reads to show "site lost" and stop sending, and a site's to
note that its commander went away (its watchdog holds the arm in any case).
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

import zenoh

from teletwin.clock import Clock
from teletwin.errors import LinkError
from teletwin.link.zenoh_config import Role
from teletwin.link.zenoh_link import SiteKeys

__all__ = ["Presence", "PresenceState"]


@dataclass(frozen=True)
class PresenceState:
    """What a :class:`Presence` has seen of the other side (a snapshot).

    Attributes:
        present: key expressions of the peers' tokens alive now, sorted.
        appeared: tokens that appeared since the start (a site restarted counts again).
        lost: tokens withdrawn since the start.
        last_change_s: the clock's time of the last appearance or withdrawal, None if none.
    """

    present: tuple[str, ...]
    appeared: int
    lost: int
    last_change_s: float | None

    @property
    def alive(self) -> bool:
        """At least one peer present."""
        return bool(self.present)


class Presence:
    """Declare this side's liveliness token and watch the other side's.

    A site declares ``teletwin/<site>/alive/site`` and watches every master's token; a
    master declares ``teletwin/<site>/alive/master/<name>`` and watches the site's.

    Args:
        session: an open Zenoh session (not closed by :meth:`close`).
        keys: the site's keys.
        role: this side.
        clock: stamps changes.
        name: a master's name in its token (its user name; unique among the masters).
    """

    def __init__(
        self,
        session: zenoh.Session,
        keys: SiteKeys,
        *,
        role: Role,
        clock: Clock,
        name: str = "master",
    ) -> None:
        if role not in ("site", "master"):
            raise LinkError(f"role {role!r} is not valid; valid: 'site', 'master'")
        self.role: Role = role
        self._clock = clock
        self._lock = threading.Lock()
        self._present: set[str] = set()
        self._appeared = self._lost = 0
        self._last_change_s: float | None = None
        own, other = (
            (keys.alive_site, keys.alive_masters)
            if role == "site"
            else (keys.alive_master(name), keys.alive_site)
        )
        liveliness = session.liveliness()
        self._token = liveliness.declare_token(own)
        # history: tokens already present when this side starts are reported too.
        self._subscriber = liveliness.declare_subscriber(other, self._on_sample, history=True)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        now = self._clock.now_s()
        with self._lock:
            if sample.kind == zenoh.SampleKind.PUT and key not in self._present:
                self._present.add(key)
                self._appeared += 1
                self._last_change_s = now
            elif sample.kind == zenoh.SampleKind.DELETE and key in self._present:
                self._present.discard(key)
                self._lost += 1
                self._last_change_s = now

    def state(self) -> PresenceState:
        """A snapshot of what has been seen."""
        with self._lock:
            return PresenceState(
                present=tuple(sorted(self._present)),
                appeared=self._appeared,
                lost=self._lost,
                last_change_s=self._last_change_s,
            )

    def wait(self, *, alive: bool, timeout_s: float) -> PresenceState:
        """Block until the other side is (``alive``) or is not present, at most ``timeout_s``.

        Raises:
            LinkError: naming what did not happen in time.
        """
        deadline = time.monotonic() + timeout_s
        while (st := self.state()).alive != alive:
            if time.monotonic() >= deadline:
                other = "the site" if self.role == "master" else "a master"
                raise LinkError(
                    f"{other} still {'absent' if alive else 'present'} after {timeout_s:g} s"
                )
            time.sleep(0.01)
        return st

    def close(self) -> None:
        """Withdraw this side's token and stop watching."""
        self._subscriber.undeclare()
        self._token.undeclare()
