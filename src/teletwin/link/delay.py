"""The in-process link: a delay line per direction with delay, jitter, loss, reordering and
bandwidth, on an injected clock and random generator.

:class:`DelayLine` carries bytes one way. :class:`InProcessLink` pairs two of them
(master → site commands, site → master observations) and hands out one :class:`Endpoint`
per side; an endpoint implements the :class:`Link` protocol (encode on send, decode on
receive, bad messages dropped and counted), which a Zenoh transport will implement too.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from teletwin.clock import Clock
from teletwin.errors import LinkError
from teletwin.link.codec import Decoder, encode
from teletwin.link.messages import Message

__all__ = [
    "DelayLine",
    "DelayLineStats",
    "Endpoint",
    "InProcessLink",
    "Link",
    "LinkConfig",
    "Received",
]


@dataclass(frozen=True)
class LinkConfig:
    """One direction of the link.

    Attributes:
        delay_s: nominal one-way delay τ, seconds, >= 0.
        jitter_s: standard deviation of a Gaussian added to the delay, seconds, >= 0; the
            total delay is truncated at 0 (a message never arrives before it was sent).
        loss_prob: probability a message is lost, in [0, 1].
        reorder_prob: probability a message is held back by ``reorder_delay_s`` extra, so
            that later messages overtake it, in [0, 1].
        reorder_delay_s: the extra hold of a forced reorder, seconds, >= 0.
        allow_reorder: if False, messages arrive in send order whatever the jitter (an
            ordered transport); if True, jitter may reorder them.
        bandwidth_bytes_per_s: serialisation rate; messages queue behind each other.
            None = unlimited.
        max_queue_s: a message that would wait longer than this for the wire is dropped
            (a bounded send queue). None = unbounded.
    """

    delay_s: float = 0.0
    jitter_s: float = 0.0
    loss_prob: float = 0.0
    reorder_prob: float = 0.0
    reorder_delay_s: float = 0.05
    allow_reorder: bool = True
    bandwidth_bytes_per_s: float | None = None
    max_queue_s: float | None = None

    def __post_init__(self) -> None:
        for name in ("delay_s", "jitter_s", "reorder_delay_s"):
            _check(name, getattr(self, name), 0.0, math.inf)
        for name in ("loss_prob", "reorder_prob"):
            _check(name, getattr(self, name), 0.0, 1.0)
        if self.bandwidth_bytes_per_s is not None:
            _check(
                "bandwidth_bytes_per_s", self.bandwidth_bytes_per_s, 0.0, math.inf, open_low=True
            )
        if self.max_queue_s is not None:
            _check("max_queue_s", self.max_queue_s, 0.0, math.inf)


@dataclass(frozen=True)
class DelayLineStats:
    """Counters of one delay line (a snapshot).

    Attributes:
        sent: messages handed to :meth:`DelayLine.send`.
        delivered: messages returned by :meth:`DelayLine.receive`.
        lost: messages lost on the wire (``loss_prob``).
        dropped_queue_full: messages dropped because the send queue was longer than
            ``max_queue_s``.
        reordered: deliveries that arrived after a message sent later than them.
        in_flight: sent, not lost, not yet delivered.
        bytes_sent: bytes handed to send.
        bytes_delivered: bytes delivered.
    """

    sent: int
    delivered: int
    lost: int
    dropped_queue_full: int
    reordered: int
    in_flight: int
    bytes_sent: int
    bytes_delivered: int


@dataclass(frozen=True)
class Received:
    """A message as received: when it arrived (receiver's clock) and what it was."""

    arrival_s: float
    message: Message


class DelayLine:
    """One direction of the in-process link, carrying bytes.

    With bandwidth B, a message of n bytes occupies the wire for n / B seconds after the
    previous one has left; it then travels ``delay_s`` + jitter (+ ``reorder_delay_s`` if
    chosen for reordering). :meth:`receive` returns what has arrived by ``clock.now_s()``
    in arrival order.

    Args:
        clock: the clock both ends read.
        rng: random generator for jitter, loss and reordering.
        config: the direction's impairments.
    """

    def __init__(self, clock: Clock, rng: np.random.Generator, config: LinkConfig) -> None:
        self._clock = clock
        self._rng = rng
        self.config = config
        self._heap: list[tuple[float, int, bytes]] = []
        self._wire_free_s = -math.inf
        self._last_arrival_s = -math.inf
        self._next_index = 0
        self._max_delivered_index = -1
        self._sent = self._lost = self._dropped_queue = self._reordered = 0
        self._delivered = self._bytes_sent = self._bytes_delivered = 0

    def send(self, data: bytes) -> None:
        """Put ``data`` on the wire now."""
        cfg = self.config
        now = self._clock.now_s()
        self._sent += 1
        self._bytes_sent += len(data)
        start = max(now, self._wire_free_s)
        if cfg.max_queue_s is not None and start - now > cfg.max_queue_s:
            self._dropped_queue += 1
            return
        if cfg.bandwidth_bytes_per_s is not None:
            self._wire_free_s = start + len(data) / cfg.bandwidth_bytes_per_s
        else:
            self._wire_free_s = start
        # A lost message still used the wire; draw every random number each time so that
        # the sequence of draws does not depend on earlier outcomes.
        jitter = self._rng.normal(0.0, cfg.jitter_s) if cfg.jitter_s > 0.0 else 0.0
        lost = self._rng.random() < cfg.loss_prob
        held = self._rng.random() < cfg.reorder_prob
        if lost:
            self._lost += 1
            return
        arrival = self._wire_free_s + max(0.0, cfg.delay_s + jitter)
        if held:
            arrival += cfg.reorder_delay_s  # forced: later messages overtake this one
        else:
            if not cfg.allow_reorder:
                arrival = max(arrival, self._last_arrival_s)
            self._last_arrival_s = max(self._last_arrival_s, arrival)
        heapq.heappush(self._heap, (arrival, self._next_index, data))
        self._next_index += 1

    def receive(self) -> list[tuple[float, bytes]]:
        """``(arrival_s, data)`` of every message arrived by now, in arrival order."""
        now = self._clock.now_s()
        out: list[tuple[float, bytes]] = []
        while self._heap and self._heap[0][0] <= now:
            arrival, index, data = heapq.heappop(self._heap)
            if index < self._max_delivered_index:
                self._reordered += 1
            self._max_delivered_index = max(self._max_delivered_index, index)
            self._delivered += 1
            self._bytes_delivered += len(data)
            out.append((arrival, data))
        return out

    def stats(self) -> DelayLineStats:
        """A snapshot of the counters."""
        return DelayLineStats(
            sent=self._sent,
            delivered=self._delivered,
            lost=self._lost,
            dropped_queue_full=self._dropped_queue,
            reordered=self._reordered,
            in_flight=len(self._heap),
            bytes_sent=self._bytes_sent,
            bytes_delivered=self._bytes_delivered,
        )


class Link(Protocol):
    """One side of a master–site link (in-process now, Zenoh later)."""

    def send(self, msg: Message | bytes) -> None:
        """Send a message (encoded here) or bytes already encoded."""
        ...

    def receive(self) -> list[Received]:
        """Every valid message arrived since the last call, in arrival order."""
        ...


class Endpoint:
    """One side of an :class:`InProcessLink`: sends on one line, receives from the other.

    Attributes:
        decoder: counts accepted and dropped (malformed) incoming messages by reason.
    """

    def __init__(self, outgoing: DelayLine, incoming: DelayLine, *, name: str) -> None:
        self.outgoing = outgoing
        self.incoming = incoming
        self.decoder = Decoder(name=name)

    def send(self, msg: Message | bytes) -> None:
        """Encode (unless already bytes) and put on the outgoing line."""
        self.outgoing.send(msg if isinstance(msg, bytes) else encode(msg))

    def receive(self) -> list[Received]:
        """Decoded messages arrived by now; malformed ones are dropped and counted."""
        out: list[Received] = []
        for arrival_s, data in self.incoming.receive():
            msg = self.decoder(data)
            if msg is not None:
                out.append(Received(arrival_s, msg))
        return out


class InProcessLink:
    """The embedded default link: two delay lines on one clock.

    Args:
        clock: shared by both sides (the embedded default runs on a SimClock).
        rng: random generator; each direction gets its own child stream.
        uplink: master → site (commands).
        downlink: site → master (states, images, events).

    Attributes:
        master: the master's endpoint (sends commands, receives observations).
        site: the site's endpoint (sends observations, receives commands).
    """

    def __init__(
        self,
        clock: Clock,
        rng: np.random.Generator,
        *,
        uplink: LinkConfig,
        downlink: LinkConfig,
    ) -> None:
        up_rng, down_rng = rng.spawn(2)
        self.uplink = DelayLine(clock, up_rng, uplink)
        self.downlink = DelayLine(clock, down_rng, downlink)
        self.master = Endpoint(self.uplink, self.downlink, name="master")
        self.site = Endpoint(self.downlink, self.uplink, name="site")

    @staticmethod
    def symmetric(clock: Clock, rng: np.random.Generator, config: LinkConfig) -> InProcessLink:
        """Both directions with the same impairments."""
        return InProcessLink(clock, rng, uplink=config, downlink=config)


def _check(name: str, value: float, lo: float, hi: float, *, open_low: bool = False) -> None:
    ok = (
        isinstance(value, int | float)
        and not isinstance(value, bool)
        and math.isfinite(value)
        and (lo < value if open_low else lo <= value)
        and value <= hi
    )
    if not ok:
        low = "(" if open_low else "["
        raise LinkError(f"LinkConfig.{name}={value!r} must be a finite number in {low}{lo}, {hi}]")
