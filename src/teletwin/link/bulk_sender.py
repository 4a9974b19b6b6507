"""A thread that publishes bulk messages (images, RGB-D frames) chunk by chunk.

Cut into chunks, a frame is many Zenoh puts. Put from the caller's loop with congestion
control DROP, any chunk that finds Zenoh's queue full for 1 ms is lost — and with it the
frame: on a CPU-starved machine often, on a truly slow link (1 Mbit/s) always. Put with
BLOCK from the caller's loop, the site's loop would stall for the frame's whole transfer.
:class:`BulkSender` puts them with BLOCK from its own thread instead: the caller's
:meth:`~BulkSender.submit` never waits, a chunk waits for the link instead of being lost, and
a frame is dropped only as a whole, when a newer one on the same key supersedes it before it
started (the newest frame is worth more than an old one).
"""

from __future__ import annotations

import logging
import threading
from collections import OrderedDict
from collections.abc import Callable
from typing import Generic, TypeVar

from teletwin.errors import LinkError
from teletwin.link.chunks import Chunker

__all__ = ["BulkSender"]

_LOG = logging.getLogger("teletwin.link")

C = TypeVar("C", bound=str)


class BulkSender(Generic[C]):
    """Publishes submitted messages in chunks on a thread of its own, oldest first.

    Args:
        publish: ``publish(key, channel, chunk)``, a put that may block; a
            :class:`~teletwin.errors.LinkError` from it abandons that message (counted).
        chunker: cuts the messages (and numbers the transfers).
        name: for the thread's name and the log.

    Attributes:
        sent: messages whose every chunk was published.
        superseded: messages replaced by a newer one on the same key before they started.
        failed: messages abandoned because a put failed.
    """

    def __init__(
        self,
        publish: Callable[[str, C, bytes], None],
        chunker: Chunker,
        *,
        name: str = "bulk",
    ) -> None:
        self._publish = publish
        self._chunker = chunker
        self._name = name
        self._cond = threading.Condition()
        self._pending: OrderedDict[str, tuple[C, bytes]] = OrderedDict()
        self._busy = False
        self._closed = False
        self.sent = self.superseded = self.failed = 0
        self._thread = threading.Thread(target=self._run, name=f"teletwin-{name}", daemon=True)
        self._thread.start()

    def submit(self, key: str, channel: C, data: bytes) -> None:
        """Queue ``data`` for ``key``; returns at once. A message still waiting on ``key`` is
        replaced (counted in :attr:`superseded`).

        Raises:
            LinkError: after :meth:`close`.
        """
        with self._cond:
            if self._closed:
                raise LinkError(f"{self._name}: sender is closed; cannot send on {key!r}")
            if self._pending.pop(key, None) is not None:
                self.superseded += 1
            self._pending[key] = (channel, data)
            self._cond.notify()

    def wait_idle(self, timeout_s: float) -> bool:
        """Block until nothing is waiting or being sent, at most ``timeout_s``; True if so."""
        with self._cond:
            return self._cond.wait_for(lambda: not self._pending and not self._busy, timeout_s)

    def close(self, timeout_s: float = 2.0) -> None:
        """Stop after the chunk being put (messages still waiting are dropped); join the
        thread for at most ``timeout_s``."""
        with self._cond:
            self._closed = True
            self._pending.clear()
            self._cond.notify_all()
        self._thread.join(timeout_s)

    def _run(self) -> None:
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._pending or self._closed)
                if self._closed:
                    return
                key, (channel, data) = self._pending.popitem(last=False)
                self._busy = True
            try:
                self._send(key, channel, data)
            finally:
                with self._cond:
                    self._busy = False
                    self._cond.notify_all()

    def _send(self, key: str, channel: C, data: bytes) -> None:
        for chunk in self._chunker.split(data):
            if self._closed:
                return
            try:
                self._publish(key, channel, chunk)
            except LinkError as exc:
                self.failed += 1
                _LOG.warning("%s: abandoned a message on %s: %s", self._name, key, exc)
                return
        self.sent += 1
