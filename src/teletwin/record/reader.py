"""Reading a recording back, complete or cut short (killed, disk full).

The ``mcap`` library's linear stream reader goes through the file record by record, so a file
without its summary and footer (the writer was killed) reads up to its last whole chunk; where
the bytes stop making sense, reading stops and :attr:`Recording.problem` says where and why.
JSON channels (teletwin's own topics) are decoded; the others are counted.
"""

from __future__ import annotations

import json
import struct
from collections.abc import Collection
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.exceptions import McapError
from mcap.records import Channel, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from teletwin.errors import RecordError

__all__ = ["Recording", "read_recording"]


@dataclass(frozen=True)
class Recording:
    """What a recording holds, as far as it could be read.

    Attributes:
        path: the file.
        schemas: topic → schema name (``foxglove.FrameTransforms``, ``teletwin.Force`` …).
        counts: topic → messages read.
        messages: JSON topic → [(log time s, decoded message)] in file order (the topics
            asked for, or all JSON topics).
        raw: topic → [(log time s, message bytes)] of the non-JSON topics asked for by
            prefix (camera images for a replay).
        metadata: metadata record name → its key/value strings.
        complete: the footer was read (the writer closed the file).
        end_s: log time of the last message read, s (None: no message).
        problem: why reading stopped before the footer, else None.
    """

    path: str
    schemas: dict[str, str] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)
    messages: dict[str, list[tuple[float, Any]]] = field(default_factory=dict)
    raw: dict[str, list[tuple[float, bytes]]] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    complete: bool = False
    end_s: float | None = None
    problem: str | None = None

    def json(self, topic: str) -> list[tuple[float, Any]]:
        """The decoded messages of ``topic`` (empty if none were recorded)."""
        return self.messages.get(topic, [])

    def last(self, topic: str) -> Any | None:
        """The last decoded message of ``topic``, or None."""
        got = self.messages.get(topic)
        return got[-1][1] if got else None


def read_recording(
    path: str | Path,
    *,
    topics: Collection[str] | None = None,
    raw_prefixes: tuple[str, ...] = (),
) -> Recording:
    """Read ``path`` linearly; JSON messages of ``topics`` (None: all JSON topics) decoded;
    the bytes of other messages whose topic starts with one of ``raw_prefixes`` kept.

    Raises:
        RecordError: the file cannot be opened or is not an MCAP file at all.
    """
    path = Path(path)
    rec = Recording(str(path))
    channels: dict[int, Channel] = {}
    schemas: dict[int, Schema] = {}
    end_ns: int | None = None
    try:
        f = open(path, "rb")  # noqa: SIM115 - closed below, after the generator is done
    except OSError as exc:
        raise RecordError(f"cannot open the recording {path}: {exc}") from exc
    problem: str | None = None
    complete = False
    with f:
        reader = StreamReader(f, skip_magic=False)
        it = iter(reader.records)
        n = 0
        while True:
            try:
                r = next(it)
            except StopIteration:
                break
            except (McapError, struct.error, ValueError, EOFError, OSError) as exc:
                if n == 0:
                    raise RecordError(f"{path} is not an MCAP recording: {exc}") from exc
                problem = f"the file ends or breaks after {f.tell()} bytes ({type(exc).__name__})"
                break
            n += 1
            if isinstance(r, Schema):
                schemas[r.id] = r
            elif isinstance(r, Channel):
                channels[r.id] = r
                schema = schemas.get(r.schema_id)
                rec.schemas[r.topic] = schema.name if schema is not None else ""
            elif isinstance(r, Message):
                ch = channels.get(r.channel_id)
                if ch is None:
                    continue
                rec.counts[ch.topic] = rec.counts.get(ch.topic, 0) + 1
                end_ns = r.log_time if end_ns is None else max(end_ns, r.log_time)
                if ch.message_encoding == "json" and (topics is None or ch.topic in topics):
                    rec.messages.setdefault(ch.topic, []).append(
                        (r.log_time * 1e-9, json.loads(r.data))
                    )
                elif raw_prefixes and ch.topic.startswith(raw_prefixes):
                    rec.raw.setdefault(ch.topic, []).append((r.log_time * 1e-9, bytes(r.data)))
            elif isinstance(r, Metadata):
                rec.metadata[r.name] = dict(r.metadata)
            elif isinstance(r, Footer):
                complete = True
    if not complete and problem is None:
        problem = f"the file ends after {path.stat().st_size} bytes without its footer"
    object.__setattr__(rec, "complete", complete)
    object.__setattr__(rec, "problem", problem)
    object.__setattr__(rec, "end_s", None if end_ns is None else end_ns * 1e-9)
    return rec
