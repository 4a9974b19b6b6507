"""Emulated delay, jitter, loss and bandwidth over a real transport (``--emulate-…``).

:class:`EmulatedEndpoint` wraps a :class:`~teletwin.link.zenoh_link.ZenohEndpoint` and puts
the in-process :class:`~teletwin.link.delay.DelayLine` in front of it: what this side sends
waits in an outgoing line before it is published, what arrives waits in an incoming line
before :meth:`EmulatedEndpoint.receive` returns it. One side can so emulate both
directions of a space link (τ = 3 s each way, 1 Mbit/s) across two processes.

Each direction has two lines with the same impairments: one for control traffic (commands,
states, events) and one for bulk (camera images, RGB-D frames). That stands for Zenoh's
priorities: a command never queues behind a frame for the emulated bandwidth either (the
bulk line's bandwidth is not reduced by the control traffic, which is small).

Bulk messages cross the bulk lines chunk by chunk (:mod:`teletwin.link.chunks`), as they
cross Zenoh: on a 1 Mbit/s line a 900 kB frame arrives in 15 chunks over 7.2 s, and
:meth:`EmulatedEndpoint.progress` shows it coming. A lost chunk loses its frame (dropped
after the reassembler's timeout), as a lost packet would without retransmission.

A message held in the outgoing line leaves when this side next calls :meth:`send`,
:meth:`receive` or :meth:`pump`: a loop calling :meth:`receive` every cycle releases it
within a cycle of its due time.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from teletwin.clock import Clock
from teletwin.errors import LinkError
from teletwin.link.chunks import Chunker, Reassembler, TransferProgress
from teletwin.link.codec import Decoder, encode
from teletwin.link.delay import DelayLine, DelayLineStats, LinkConfig, Received
from teletwin.link.messages import Message
from teletwin.link.zenoh_link import Channel

__all__ = ["EmulatedEndpoint", "RawEndpoint"]

_BULK: frozenset[Channel] = frozenset({"image", "rgbd"})
_CHANNELS: tuple[Channel, ...] = ("cmd", "req", "state", "event", "image", "rgbd", "eval")


class RawEndpoint(Protocol):
    """What :class:`EmulatedEndpoint` needs of the real endpoint (a ``ZenohEndpoint``)."""

    decoder: Decoder

    def route(self, msg: Message | bytes) -> tuple[str, Channel]:
        """The key and channel ``msg`` goes on."""
        ...

    def put_chunk(self, key: str, channel: Channel, data: bytes) -> None:
        """Publish bytes (a whole control message or one chunk of a bulk one) as they are."""
        ...

    def receive_raw(self) -> list[tuple[float, str, bytes]]:
        """``(arrival_s, key, bytes)`` arrived since the last call; chunks on bulk keys."""
        ...

    def is_bulk(self, key: str) -> bool:
        """Whether ``key`` carries chunks (images, RGB-D frames)."""
        ...


class EmulatedEndpoint:
    """A :class:`~teletwin.link.delay.Link` over ``inner`` with emulated impairments.

    Args:
        inner: the real endpoint.
        clock: the clock the lines run on (a :class:`~teletwin.clock.WallClock`).
        rng: random generator for jitter and loss; each line gets its own child stream.
        outgoing: impairments of what this side sends.
        incoming: impairments of what this side receives.

    Attributes:
        decoder: the inner endpoint's decoder (drops are counted there).
        reassembler: puts incoming chunks back together after the incoming bulk line.
    """

    def __init__(
        self,
        inner: RawEndpoint,
        clock: Clock,
        rng: np.random.Generator,
        *,
        outgoing: LinkConfig,
        incoming: LinkConfig,
    ) -> None:
        self.inner = inner
        self.decoder: Decoder = inner.decoder
        streams = rng.spawn(4)
        self._lines = {
            "out_control": DelayLine(clock, streams[0], outgoing),
            "out_bulk": DelayLine(clock, streams[1], outgoing),
            "in_control": DelayLine(clock, streams[2], incoming),
            "in_bulk": DelayLine(clock, streams[3], incoming),
        }
        self._chunker = Chunker(first_transfer_id=int(rng.integers(2**63)))
        self.reassembler = Reassembler(clock)

    def send(self, msg: Message | bytes) -> None:
        """Encode (unless bytes) and hold in the outgoing line; publish what is due.

        Raises:
            LinkError: if this side does not send that kind of message.
        """
        key, channel = self.inner.route(msg)
        data = msg if isinstance(msg, bytes) else encode(msg)
        if channel in _BULK:
            for chunk in self._chunker.split(data):
                self._lines["out_bulk"].send(_frame(channel, key, chunk))
        else:
            self._lines["out_control"].send(_frame(channel, key, data))
        self.pump()

    def pump(self) -> None:
        """Publish every outgoing message whose emulated delay has passed."""
        for line in ("out_control", "out_bulk"):
            for _, framed in self._lines[line].receive():
                channel, key, data = _unframe(framed)
                self.inner.put_chunk(key, channel, data)

    def receive(self) -> list[Received]:
        """Messages whose emulated arrival time has passed, in arrival order, decoded.

        ``arrival_s`` is the emulated arrival (real arrival + emulated delay).
        """
        self.pump()
        for _, key, data in self.inner.receive_raw():
            if self.inner.is_bulk(key):
                self._lines["in_bulk"].send(key.encode() + b"\0" + data)
            else:
                self._lines["in_control"].send(data)
        due = self._lines["in_control"].receive()
        for arrival_s, framed in self._lines["in_bulk"].receive():
            key, chunk = framed.split(b"\0", 1)
            whole = self.reassembler.add(key.decode(), chunk, arrival_s)
            if whole is not None:
                due.append((arrival_s, whole))
        due.sort(key=lambda item: item[0])
        out: list[Received] = []
        for arrival_s, data in due:
            msg = self.decoder(data)
            if msg is not None:
                out.append(Received(arrival_s, msg))
        return out

    def progress(self) -> tuple[TransferProgress, ...]:
        """Images and frames partly through the incoming bulk line, oldest first, as of the
        last :meth:`receive` (what a console shows as "RGB-D frame 43 % of 900 kB")."""
        return self.reassembler.progress()

    def stats(self) -> dict[str, DelayLineStats]:
        """Counters of the four lines: ``out_control``, ``out_bulk``, ``in_control``,
        ``in_bulk``."""
        return {name: line.stats() for name, line in self._lines.items()}


def _frame(channel: Channel, key: str, data: bytes) -> bytes:
    return f"{channel}\0{key}\0".encode() + data


def _unframe(framed: bytes) -> tuple[Channel, str, bytes]:
    channel, key, data = framed.split(b"\0", 2)
    name = channel.decode()
    for c in _CHANNELS:
        if c == name:
            return c, key.decode(), data
    # Only this module frames what the lines hold: this is a bug, not a peer's input.
    raise LinkError(f"emulated link: unknown channel {name!r} in a held message")
