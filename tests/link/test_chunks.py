"""Chunked bulk transfer: cutting, reassembly with bounded memory and a timeout, progress,
and frames cut into chunks over real Zenoh sessions."""

from __future__ import annotations

import socket
import struct
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from teletwin.clock import SimClock, WallClock
from teletwin.errors import LinkError
from teletwin.geometry import SE3
from teletwin.link import RgbdFrame, encode
from teletwin.link.chunks import (
    CHUNK_DROP_REASONS,
    CHUNK_HEADER_BYTES,
    DEFAULT_CHUNK_BYTES,
    MAX_CHUNK_BYTES,
    Chunker,
    Reassembler,
    parse_chunk,
)
from teletwin.link.zenoh_config import build_zenoh_config, open_zenoh_session
from teletwin.link.zenoh_link import SiteKeys, ZenohEndpoint


def test_a_message_is_cut_into_chunks_of_at_most_the_size_and_put_back_in_any_order():
    data = bytes(range(256)) * 1000  # 256,000 bytes
    chunks = Chunker(first_transfer_id=7).split(data)
    # 256,000 / (61,440 − 28) → 5 chunks, evened out to 51,200 bytes of slice each.
    assert len(chunks) == 5
    assert all(len(c) <= DEFAULT_CHUNK_BYTES for c in chunks)
    assert [parse_chunk(c)[0].index for c in chunks] == [0, 1, 2, 3, 4]
    assert {parse_chunk(c)[0].transfer_id for c in chunks} == {7}
    assert {parse_chunk(c)[0].total_bytes for c in chunks} == {256_000}
    r = Reassembler(SimClock())
    order = [3, 0, 4, 1]
    assert [r.add("k", chunks[i]) for i in order] == [None] * 4
    assert r.add("k", chunks[2]) == data
    assert (r.completed, r.dropped, r.progress()) == (1, {}, ())


@settings(max_examples=80, deadline=None)
@given(st.binary(max_size=3000), st.integers(CHUNK_HEADER_BYTES + 1, 400), st.randoms())
def test_split_then_reassemble_in_any_order_is_the_identity(data, max_chunk_bytes, rnd):
    chunks = Chunker(max_chunk_bytes=max_chunk_bytes).split(data)
    assert all(len(c) <= max_chunk_bytes for c in chunks)
    rnd.shuffle(chunks)
    r = Reassembler(SimClock())
    out = [r.add("k", c) for c in chunks]
    assert out[-1] == data and all(o is None for o in out[:-1])


def test_transfers_are_numbered_and_never_mix_across_keys():
    chunker = Chunker(first_transfer_id=2**64 - 1, max_chunk_bytes=CHUNK_HEADER_BYTES + 10)
    a, b = chunker.split(b"a" * 25), chunker.split(b"b" * 25)
    assert parse_chunk(a[0])[0].transfer_id == 2**64 - 1
    assert parse_chunk(b[0])[0].transfer_id == 0  # wraps
    r = Reassembler(SimClock())
    # The same transfer id on two keys is two transfers.
    same_id = Chunker(first_transfer_id=5, max_chunk_bytes=CHUNK_HEADER_BYTES + 10)
    c = same_id.split(b"c" * 25)
    d = Chunker(first_transfer_id=5, max_chunk_bytes=CHUNK_HEADER_BYTES + 10).split(b"d" * 25)
    for x, y in zip(c[:-1], d[:-1], strict=True):
        assert r.add("image/left", x) is None
        assert r.add("image/right", y) is None
    assert r.add("image/right", d[-1]) == b"d" * 25
    assert r.add("image/left", c[-1]) == b"c" * 25


def test_progress_shows_bytes_received_of_the_total_and_when_the_first_chunk_came():
    clock = SimClock()
    chunks = Chunker(first_transfer_id=9).split(bytes(900_000))  # 15 chunks of 60,000 B
    r = Reassembler(clock)
    for i, c in enumerate(chunks[:6]):
        clock.set(1.0 + 0.5 * i)
        r.add("teletwin/s/rgbd", c)
    (p,) = r.progress()
    assert (p.transfer_id, p.key, p.total_bytes) == (9, "teletwin/s/rgbd", 900_000)
    assert (p.bytes_received, p.chunks_received, p.chunk_count) == (360_000, 6, 15)
    assert p.fraction == pytest.approx(0.4)
    assert (p.first_chunk_s, p.last_chunk_s) == (1.0, 3.5)
    assert p.describe("RGB-D frame") == "RGB-D frame 40 % of 900 kB"
    assert r.held_bytes == 360_000


def test_an_incomplete_transfer_is_dropped_after_the_timeout_on_the_injected_clock():
    clock = SimClock()
    r = Reassembler(clock, timeout_s=2.0)
    chunks = Chunker(max_chunk_bytes=CHUNK_HEADER_BYTES + 100).split(bytes(1000))
    r.add("k", chunks[0])
    clock.set(1.5)
    r.add("k", chunks[1])  # the timeout counts from the latest chunk
    clock.set(3.5)
    assert len(r.progress()) == 1
    clock.set(3.51)
    assert r.progress() == ()
    assert r.dropped == {"timeout": 1}
    assert r.held_bytes == 0
    # Chunks of it arriving later start again and can never complete a wrong message.
    assert r.add("k", chunks[2]) is None


def test_at_most_max_transfers_are_held_and_the_oldest_is_evicted():
    clock = SimClock()
    r = Reassembler(clock, max_transfers=2)
    chunker = Chunker(max_chunk_bytes=CHUNK_HEADER_BYTES + 100)
    transfers = [chunker.split(bytes([i]) * 300) for i in range(3)]
    for i, chunks in enumerate(transfers):
        clock.set(float(i))
        r.add("k", chunks[0])
    assert [p.transfer_id for p in r.progress()] == [1, 2]
    assert r.dropped == {"evicted": 1}
    assert r.add("k", transfers[1][1]) is None
    assert r.add("k", transfers[1][2]) == bytes([1]) * 300


def header(transfer_id, index, count, total):
    return struct.pack("<2sBxQIIQ", b"tc", 1, transfer_id, index, count, total)


@pytest.mark.parametrize(
    ("chunk", "reason"),
    [
        (b"", "bad_chunk"),
        (b"xx" + bytes(40), "bad_chunk"),
        (header(0, 0, 1, 5) + b"abcd", "bad_chunk"),  # 4 bytes where its header says 5
        (header(0, 2, 2, 10) + bytes(5), "bad_chunk"),  # index past count
        (header(0, 0, 0, 10), "bad_chunk"),  # no chunks
        (header(0, 0, 2, 0), "bad_chunk"),  # an empty message is one chunk
        (header(0, 0, 9, 10) + bytes(2), "bad_chunk"),  # 9 slices of 2 cannot end at 10
        # 2 slices of 512 kB + 1: a well-formed chunk of a message past max_message_bytes
        (header(0, 0, 2, 2**20 + 2) + bytes(2**19 + 1), "too_large"),
    ],
)
def test_bad_chunks_are_dropped_and_counted_by_reason(chunk, reason):
    r = Reassembler(SimClock(), max_message_bytes=1 << 20)
    assert r.add("k", chunk) is None
    assert r.dropped == {reason: 1}
    assert r.held_bytes == 0
    assert reason in CHUNK_DROP_REASONS


def test_a_duplicate_or_disagreeing_chunk_is_inconsistent_and_changes_nothing():
    r = Reassembler(SimClock())
    chunks = Chunker(max_chunk_bytes=CHUNK_HEADER_BYTES + 10).split(b"x" * 30)
    r.add("k", chunks[0])
    assert r.add("k", chunks[0]) is None
    assert r.add("k", header(0, 1, 4, 40) + bytes(10)) is None  # same id, another message
    assert r.dropped == {"inconsistent": 2}
    assert r.add("k", chunks[1]) is None
    assert r.add("k", chunks[2]) == b"x" * 30


def test_chunk_sizes_out_of_range_are_refused():
    for bad in (CHUNK_HEADER_BYTES, MAX_CHUNK_BYTES + 1):
        with pytest.raises(LinkError, match="max_chunk_bytes"):
            Chunker(max_chunk_bytes=bad)
    with pytest.raises(LinkError, match="max_transfers"):
        Reassembler(SimClock(), max_transfers=0)


# --------------------------------------------------------------------------- over Zenoh
def test_a_large_frame_crosses_zenoh_in_chunks_and_is_put_back_together() -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    rng = np.random.default_rng(0)
    frame = RgbdFrame(
        seq=0,
        t_s=0.0,
        sensor="kinect",
        rgb=rng.integers(0, 256, (240, 320, 3)).astype(np.uint8),  # noise: ~230 kB of PNG
        depth=rng.uniform(0.5, 4.0, (240, 320)).astype(np.float32),
        K=np.array([[260.0, 0, 160], [0, 260.0, 120], [0, 0, 1]]),
        T_world_sensor=SE3.identity(),
    )
    n_bytes = len(encode(frame))
    n_chunks = -(-n_bytes // (DEFAULT_CHUNK_BYTES - CHUNK_HEADER_BYTES))
    assert n_chunks >= 4
    keys = SiteKeys("chunks")
    clock = WallClock()
    with (
        open_zenoh_session(build_zenoh_config(listen=[f"tcp/127.0.0.1:{port}"])) as s_site,
        open_zenoh_session(build_zenoh_config(connect=[f"tcp/127.0.0.1:{port}"])) as s_master,
    ):
        site = ZenohEndpoint(s_site, keys, role="site", clock=clock)
        master = ZenohEndpoint(s_master, keys, role="master", clock=clock)
        master.wait_for_peer(10.0)
        sizes: list[int] = []
        spy = s_master.declare_subscriber(keys.rgbd, lambda s: sizes.append(len(s.payload)))
        time.sleep(0.2)  # subscriptions propagate
        got = []
        # Frames are droppable (DATA_LOW, congestion control DROP): a CPU-starved machine
        # may lose a chunk, and with it the frame; send again, at most 5 times.
        for _ in range(5):
            site.send(frame)
            deadline = time.monotonic() + 5.0
            while not got and time.monotonic() < deadline:
                got = [r.message for r in master.receive()]
                time.sleep(0.01)
            if got:
                break
        assert got and isinstance(got[0], RgbdFrame)
        np.testing.assert_array_equal(got[0].rgb, frame.rgb)
        assert len(sizes) >= n_chunks and max(sizes) <= DEFAULT_CHUNK_BYTES
        assert master.reassembler.completed >= 1
        assert master.progress() == ()
        spy.undeclare()
        master.close()
        site.close()
