"""Chunked bulk transfer: an encoded frame or image crosses the link in chunks of ≤ 64 KiB.

A chunk is a fixed 28-byte header followed by a slice of the message::

    b"tc" | version u8 | pad u8 | transfer_id u64 | index u32 | count u32 | total_bytes u64

little-endian. A message of ``total_bytes`` is cut into ``count`` slices of
``ceil(total_bytes / count)`` bytes (the last one shorter), so every chunk's length follows
from its header and the receiver can check it. Chunks let a slow link show how far a frame
has come (:meth:`Reassembler.progress`: "RGB-D frame 43 % of 900 kB"), and at 60 KiB
(:data:`DEFAULT_CHUNK_BYTES`) each Zenoh put fits in one of Zenoh's batches.

:class:`Reassembler` holds bounded memory: at most ``max_transfers`` incomplete transfers
(a new one evicts the one that started first), each of at most ``max_message_bytes``, and a
transfer that received nothing for ``timeout_s`` on the injected clock is dropped. Every
dropped chunk or transfer is counted in :attr:`Reassembler.dropped` by reason.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field
from typing import Literal, get_args

from teletwin.clock import Clock
from teletwin.errors import LinkError
from teletwin.link.codec import DEFAULT_MAX_MESSAGE_BYTES

__all__ = [
    "CHUNK_DROP_REASONS",
    "CHUNK_HEADER_BYTES",
    "DEFAULT_CHUNK_BYTES",
    "MAX_CHUNK_BYTES",
    "ChunkDropReason",
    "ChunkHeader",
    "Chunker",
    "Reassembler",
    "TransferProgress",
    "parse_chunk",
]

_HEADER = struct.Struct("<2sBxQIIQ")
_MAGIC = b"tc"
_VERSION = 1
CHUNK_HEADER_BYTES = _HEADER.size
"""28 bytes."""
MAX_CHUNK_BYTES = 64 * 1024
"""Largest chunk a :class:`Chunker` cuts, header included."""
DEFAULT_CHUNK_BYTES = 60 * 1024
"""The chunks' size by default: a chunk and Zenoh's own framing fit in one of its
65,535-byte batches, so Zenoh never fragments a chunk again."""

ChunkDropReason = Literal["bad_chunk", "too_large", "inconsistent", "timeout", "evicted"]
"""Why chunks were dropped: ``bad_chunk`` (not a chunk, or its length does not match its
header), ``too_large`` (total beyond ``max_message_bytes``), ``inconsistent`` (its count or
total differs from the transfer's, or a duplicate index), and whole transfers: ``timeout``
(nothing received for ``timeout_s``), ``evicted`` (``max_transfers`` newer ones started)."""
CHUNK_DROP_REASONS: tuple[ChunkDropReason, ...] = get_args(ChunkDropReason)


@dataclass(frozen=True)
class ChunkHeader:
    """What a chunk says about itself.

    Attributes:
        transfer_id: the sender's number for the message, in [0, 2**64).
        index: this chunk's place, in [0, count).
        count: chunks in the message, >= 1.
        total_bytes: the whole message's length, bytes.
    """

    transfer_id: int
    index: int
    count: int
    total_bytes: int

    @property
    def slice_bytes(self) -> int:
        """Length of every chunk's slice but the last one's."""
        return -(-self.total_bytes // self.count)

    def payload_bytes(self) -> int:
        """The length this chunk's slice must have."""
        start = self.index * self.slice_bytes
        return min(self.slice_bytes, self.total_bytes - start)


class Chunker:
    """Cuts encoded messages into chunks, numbering the transfers.

    Args:
        first_transfer_id: the first message's id; the next ones count up (mod 2**64). A
            sender that restarts should not reuse the ids of its previous life while a
            receiver may still hold an incomplete transfer of it (see ZenohEndpoint).
        max_chunk_bytes: the largest chunk, header included, in
            ``(CHUNK_HEADER_BYTES, MAX_CHUNK_BYTES]``.

    Raises:
        LinkError: if ``max_chunk_bytes`` is out of that range.
    """

    def __init__(
        self, *, first_transfer_id: int = 0, max_chunk_bytes: int = DEFAULT_CHUNK_BYTES
    ) -> None:
        if not CHUNK_HEADER_BYTES < max_chunk_bytes <= MAX_CHUNK_BYTES:
            raise LinkError(
                f"max_chunk_bytes={max_chunk_bytes!r} must be in "
                f"({CHUNK_HEADER_BYTES}, {MAX_CHUNK_BYTES}]"
            )
        self._next_id = first_transfer_id % 2**64
        self._max_slice = max_chunk_bytes - CHUNK_HEADER_BYTES

    def split(self, data: bytes) -> list[bytes]:
        """The chunks of ``data``, in order, of at most ``max_chunk_bytes`` each (one chunk for
        an empty or small message)."""
        transfer_id = self._next_id
        self._next_id = (self._next_id + 1) % 2**64
        total = len(data)
        count = max(1, math.ceil(total / self._max_slice))
        size = -(-total // count) if total else 0
        view = memoryview(data)
        return [
            _HEADER.pack(_MAGIC, _VERSION, transfer_id, i, count, total)
            + view[i * size : (i + 1) * size]
            for i in range(count)
        ]


def parse_chunk(chunk: bytes) -> tuple[ChunkHeader, bytes]:
    """The header and slice of one chunk.

    Raises:
        LinkError: if ``chunk`` is not a chunk of this version, its header is impossible, or
            its slice does not have the length its header implies.
    """
    if len(chunk) < CHUNK_HEADER_BYTES:
        raise LinkError(
            f"chunk: {len(chunk)} bytes is shorter than the {CHUNK_HEADER_BYTES}-byte header"
        )
    magic, version, transfer_id, index, count, total = _HEADER.unpack_from(chunk)
    if magic != _MAGIC or version != _VERSION:
        raise LinkError(
            f"chunk: magic {magic!r} version {version}; valid: {_MAGIC!r} version {_VERSION}"
        )
    header = ChunkHeader(transfer_id, index, count, total)
    # count slices of ceil(total/count) bytes must end in a non-empty last slice; an empty
    # message is one empty chunk.
    if (
        count == 0
        or index >= count
        or (total == 0 and count != 1)
        or (total > 0 and (count - 1) * header.slice_bytes >= total)
    ):
        raise LinkError(f"chunk: index {index} of {count} cannot cut a {total}-byte message")
    payload = chunk[CHUNK_HEADER_BYTES:]
    if len(payload) != header.payload_bytes():
        raise LinkError(
            f"chunk: {len(payload)} bytes of slice; chunk {index} of {count} of a {total}-byte "
            f"message has {header.payload_bytes()}"
        )
    return header, payload


@dataclass(frozen=True)
class TransferProgress:
    """How far one incomplete transfer has come.

    Attributes:
        transfer_id: the sender's number for it.
        key: the key (or channel name) it arrives on.
        bytes_received: bytes of the message received so far.
        total_bytes: the message's length.
        chunks_received, chunk_count: chunks so far, of how many.
        first_chunk_s: when its first chunk arrived (receiver's clock), seconds.
        last_chunk_s: when its latest chunk arrived, seconds.
    """

    transfer_id: int
    key: str
    bytes_received: int
    total_bytes: int
    chunks_received: int
    chunk_count: int
    first_chunk_s: float
    last_chunk_s: float

    @property
    def fraction(self) -> float:
        """Share received, in [0, 1]."""
        return self.bytes_received / self.total_bytes if self.total_bytes else 1.0

    def describe(self, what: str) -> str:
        """A line for a console: ``describe("RGB-D frame")`` → ``"RGB-D frame 43 % of 900 kB"``."""
        return f"{what} {100.0 * self.fraction:.0f} % of {self.total_bytes / 1000.0:.0f} kB"


@dataclass
class _Transfer:
    header: ChunkHeader
    first_s: float
    last_s: float
    slices: dict[int, bytes] = field(default_factory=dict)
    received_bytes: int = 0


class Reassembler:
    """Puts chunks back together, with bounded memory and a timeout.

    Args:
        clock: the receiver's clock (arrivals and timeouts); inject a SimClock in tests.
        max_transfers: incomplete transfers held at once, >= 1.
        timeout_s: an incomplete transfer that received no chunk for this long is dropped.
        max_message_bytes: a transfer declaring more is refused at its first chunk.

    Attributes:
        completed: messages reassembled.
        dropped: chunks or transfers dropped, by :data:`ChunkDropReason` (only reasons that
            occurred appear).
    """

    def __init__(
        self,
        clock: Clock,
        *,
        max_transfers: int = 4,
        timeout_s: float = 10.0,
        max_message_bytes: int = DEFAULT_MAX_MESSAGE_BYTES,
    ) -> None:
        if max_transfers < 1 or not timeout_s > 0.0 or max_message_bytes < 1:
            raise LinkError(
                f"Reassembler: need max_transfers >= 1, timeout_s > 0, max_message_bytes >= 1; "
                f"got {max_transfers}, {timeout_s}, {max_message_bytes}"
            )
        self._clock = clock
        self._max_transfers = max_transfers
        self._timeout_s = float(timeout_s)
        self._max_message_bytes = max_message_bytes
        self._transfers: dict[tuple[str, int], _Transfer] = {}
        self.completed = 0
        self.dropped: dict[str, int] = {}

    def add(self, key: str, chunk: bytes, arrival_s: float | None = None) -> bytes | None:
        """Take one chunk arrived on ``key``; the whole message when this chunk completes it.

        Args:
            key: where it arrived; transfers on different keys never mix.
            chunk: the chunk's bytes.
            arrival_s: when it arrived (default: the clock now).
        """
        now = self._clock.now_s() if arrival_s is None else arrival_s
        self.expire()
        try:
            header, payload = parse_chunk(chunk)
        except LinkError:
            self._drop("bad_chunk")
            return None
        if header.total_bytes > self._max_message_bytes:
            self._drop("too_large")
            return None
        if header.count == 1:
            self.completed += 1
            return payload
        tid = (key, header.transfer_id)
        transfer = self._transfers.get(tid)
        if transfer is None:
            if len(self._transfers) >= self._max_transfers:
                oldest = min(self._transfers, key=lambda t: self._transfers[t].first_s)
                del self._transfers[oldest]
                self._drop("evicted")
            transfer = self._transfers[tid] = _Transfer(header, now, now)
        elif (transfer.header.count, transfer.header.total_bytes) != (
            header.count,
            header.total_bytes,
        ) or header.index in transfer.slices:
            self._drop("inconsistent")
            return None
        transfer.slices[header.index] = payload
        transfer.received_bytes += len(payload)
        transfer.last_s = max(transfer.last_s, now)
        if len(transfer.slices) < header.count:
            return None
        del self._transfers[tid]
        self.completed += 1
        return b"".join(transfer.slices[i] for i in range(header.count))

    def expire(self) -> None:
        """Drop every transfer that received nothing for ``timeout_s`` (counted ``timeout``)."""
        now = self._clock.now_s()
        for tid in [t for t, x in self._transfers.items() if now - x.last_s > self._timeout_s]:
            del self._transfers[tid]
            self._drop("timeout")

    def progress(self) -> tuple[TransferProgress, ...]:
        """Every incomplete transfer, oldest first (after dropping the timed-out ones)."""
        self.expire()
        return tuple(
            TransferProgress(
                transfer_id=tid,
                key=key,
                bytes_received=x.received_bytes,
                total_bytes=x.header.total_bytes,
                chunks_received=len(x.slices),
                chunk_count=x.header.count,
                first_chunk_s=x.first_s,
                last_chunk_s=x.last_s,
            )
            for (key, tid), x in sorted(self._transfers.items(), key=lambda kv: kv[1].first_s)
        )

    @property
    def held_bytes(self) -> int:
        """Bytes of incomplete transfers held now."""
        return sum(x.received_bytes for x in self._transfers.values())

    def _drop(self, reason: ChunkDropReason) -> None:
        self.dropped[reason] = self.dropped.get(reason, 0) + 1
