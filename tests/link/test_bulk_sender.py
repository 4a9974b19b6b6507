"""The bulk sender: chunks put from its own thread; the caller never waits; newest wins."""

from __future__ import annotations

import threading
import time

import pytest

from teletwin.clock import SimClock
from teletwin.errors import LinkError
from teletwin.link.bulk_sender import BulkSender
from teletwin.link.chunks import CHUNK_HEADER_BYTES, Chunker, Reassembler

WAIT_S = 10.0  # bound on every wait; nothing here takes more than milliseconds


class GatedPublish:
    """Records puts; blocks each one until the test opens the gate (a slow link)."""

    def __init__(self) -> None:
        self.gate = threading.Event()
        self.started = threading.Event()
        self.puts: list[tuple[str, str, bytes]] = []
        self.fail_key: str | None = None

    def __call__(self, key: str, channel: str, chunk: bytes) -> None:
        self.started.set()
        assert self.gate.wait(WAIT_S)
        if key == self.fail_key:
            raise LinkError("put refused")
        self.puts.append((key, channel, chunk))


def messages(puts: list[tuple[str, str, bytes]]) -> list[tuple[str, bytes]]:
    r = Reassembler(SimClock())
    out = []
    for key, _, chunk in puts:
        whole = r.add(key, chunk)
        if whole is not None:
            out.append((key, whole))
    return out


def test_submit_returns_at_once_while_a_put_blocks_and_a_newer_frame_supersedes_a_waiting_one():
    publish = GatedPublish()
    sender = BulkSender(publish, Chunker(max_chunk_bytes=CHUNK_HEADER_BYTES + 100), name="t")
    try:
        sender.submit("rgbd", "rgbd", b"a" * 250)  # 3 chunks; its first put blocks
        assert publish.started.wait(WAIT_S)
        sender.submit("rgbd", "rgbd", b"b" * 250)  # waits
        sender.submit("rgbd", "rgbd", b"c" * 250)  # replaces b
        sender.submit("image/left", "image", b"d" * 50)
        # Three submits returned while the sender's thread is blocked: they only queued.
        assert publish.puts == [] and sender.superseded == 1
        publish.gate.set()
        assert sender.wait_idle(WAIT_S)
        assert messages(publish.puts) == [
            ("rgbd", b"a" * 250),
            ("rgbd", b"c" * 250),
            ("image/left", b"d" * 50),
        ]
        assert (sender.sent, sender.superseded, sender.failed) == (3, 1, 0)
    finally:
        publish.gate.set()
        sender.close()


def test_a_failed_put_abandons_that_message_only():
    publish = GatedPublish()
    publish.gate.set()
    publish.fail_key = "image/left"
    sender = BulkSender(publish, Chunker(), name="t")
    try:
        sender.submit("image/left", "image", b"x" * 10)
        assert sender.wait_idle(WAIT_S)
        sender.submit("rgbd", "rgbd", b"y" * 10)
        assert sender.wait_idle(WAIT_S)
        assert messages(publish.puts) == [("rgbd", b"y" * 10)]
        assert (sender.sent, sender.failed) == (1, 1)
    finally:
        sender.close()


def test_close_drops_what_waits_and_refuses_more():
    publish = GatedPublish()
    sender = BulkSender(publish, Chunker(max_chunk_bytes=CHUNK_HEADER_BYTES + 10), name="t")
    sender.submit("rgbd", "rgbd", b"a" * 100)  # 10 chunks; the first put blocks
    assert publish.started.wait(WAIT_S)
    sender.submit("image/left", "image", b"b")
    closer = threading.Thread(target=sender.close, kwargs={"timeout_s": WAIT_S})
    closer.start()
    deadline = time.monotonic() + WAIT_S
    while time.monotonic() < deadline:  # until close has taken effect
        try:
            sender.submit("image/left", "image", b"c")
        except LinkError:
            break
        time.sleep(0.001)
    with pytest.raises(LinkError, match="closed"):
        sender.submit("rgbd", "rgbd", b"c")
    publish.gate.set()
    closer.join(WAIT_S)
    assert not closer.is_alive()
    # The chunk being put when close came, and nothing after it.
    assert [key for key, _, _ in publish.puts] == ["rgbd"]
    assert sender.sent == 0
