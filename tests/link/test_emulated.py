"""The emulated link: delay, loss and bandwidth in front of a real endpoint."""

from __future__ import annotations

import socket
import time

import numpy as np
import pytest

from teletwin.clock import SimClock, WallClock
from teletwin.geometry import SE3
from teletwin.link import Command, Decoder, LinkConfig, RgbdFrame, SiteState, encode
from teletwin.link.chunks import CHUNK_HEADER_BYTES, DEFAULT_CHUNK_BYTES, Chunker, Reassembler
from teletwin.link.emulated import EmulatedEndpoint
from teletwin.link.zenoh_config import build_zenoh_config, open_zenoh_session
from teletwin.link.zenoh_link import Channel, SiteKeys, ZenohEndpoint


def command(seq: int) -> Command:
    return Command(
        seq=seq,
        t_s=float(seq),
        expires_s=float(seq) + 10.0,
        T_world_ee_target=SE3.identity(),
        gripper_target_m=0.04,
    )


def state(seq: int) -> SiteState:
    return SiteState(
        seq=seq,
        t_s=0.0,
        q_rad=np.zeros(7),
        qd_rad_per_s=np.zeros(7),
        T_world_ee=SE3.identity(),
        gripper_opening_m=0.04,
        finger_force_n=np.zeros(2),
        wrist_wrench_n_nm=np.zeros(6),
    )


def frame(seq: int, side_px: int = 100, *, width_px: int | None = None) -> RgbdFrame:
    """A frame of colour noise: its PNG is as large as the raw colour (3 bytes a pixel)."""
    w = width_px or side_px
    rng = np.random.default_rng(seq)
    return RgbdFrame(
        seq=seq,
        t_s=0.0,
        sensor="kinect",
        rgb=rng.integers(0, 256, (side_px, w, 3)).astype(np.uint8),
        depth=np.ones((side_px, w), np.float32),
        K=np.array([[50.0, 0, 50], [0, 50.0, 50], [0, 0, 1]]),
        T_world_sensor=SE3.identity(),
    )


class FakeInner:
    """A master's endpoint that records puts and hands out queued raw arrivals."""

    def __init__(self, clock: SimClock) -> None:
        self.clock = clock
        self.decoder = Decoder(name="fake")
        self.puts: list[tuple[float, str, Channel, bytes]] = []
        self.arrivals: list[tuple[float, str, bytes]] = []
        self.keys = SiteKeys("fake")

    def route(self, msg):
        if isinstance(msg, RgbdFrame):
            return self.keys.rgbd, "rgbd"
        return self.keys.cmd, "cmd"

    def put_chunk(self, key: str, channel: Channel, data: bytes) -> None:
        self.puts.append((self.clock.now_s(), key, channel, data))

    def is_bulk(self, key: str) -> bool:
        return key == self.keys.rgbd

    def receive_raw(self):
        out, self.arrivals = self.arrivals, []
        return out


def emulated(outgoing: LinkConfig, incoming: LinkConfig):
    clock = SimClock()
    inner = FakeInner(clock)
    ep = EmulatedEndpoint(
        inner, clock, np.random.default_rng(0), outgoing=outgoing, incoming=incoming
    )
    return clock, inner, ep


def test_outgoing_messages_leave_after_the_delay_on_their_own_key() -> None:
    clock, inner, ep = emulated(LinkConfig(delay_s=3.0), LinkConfig())
    ep.send(command(0))
    clock.advance(2.999)
    ep.pump()
    assert inner.puts == []
    clock.advance(0.001)
    ep.receive()  # receive pumps too
    assert [(t, key, ch) for t, key, ch, _ in inner.puts] == [(3.0, "teletwin/fake/cmd", "cmd")]
    assert inner.puts[0][3] == encode(command(0))


def test_incoming_messages_are_returned_after_the_delay_and_garbage_is_counted() -> None:
    clock, inner, ep = emulated(LinkConfig(), LinkConfig(delay_s=0.5))
    inner.arrivals = [(0.0, "teletwin/fake/state", encode(state(7))), (0.0, "k", b"\xc1")]
    assert ep.receive() == []
    clock.advance(0.5)
    got = ep.receive()
    assert [(r.arrival_s, r.message.seq) for r in got] == [(0.5, 7)]
    assert ep.decoder.dropped == {"not_msgpack": 1}
    assert inner.decoder is ep.decoder


def test_a_command_does_not_queue_behind_a_frame_on_a_slow_link() -> None:
    # 1 Mbit/s = 125,000 bytes/s; a 100×100 frame, one chunk, occupies the wire for its
    # length / 125,000 s. The command sent right after it leaves at once.
    slow = LinkConfig(bandwidth_bytes_per_s=125_000.0)
    clock, inner, ep = emulated(slow, LinkConfig())
    ep.send(frame(0))
    ep.send(command(0))
    clock.advance(0.01)
    ep.pump()
    assert [ch for _, _, ch, _ in inner.puts] == ["cmd"]
    n_bytes = len(encode(frame(0))) + CHUNK_HEADER_BYTES + len("rgbd\0teletwin/fake/rgbd\0")
    clock.set(n_bytes / 125_000.0)
    ep.pump()
    assert [ch for _, _, ch, _ in inner.puts] == ["cmd", "rgbd"]
    assert ep.stats()["out_bulk"].bytes_sent == n_bytes


def test_loss_drops_what_the_config_says() -> None:
    clock, inner, ep = emulated(LinkConfig(loss_prob=1.0), LinkConfig())
    for seq in range(5):
        ep.send(command(seq))
    clock.advance(1.0)
    ep.pump()
    assert inner.puts == []
    assert ep.stats()["out_control"].lost == 5


def test_over_zenoh_the_emulated_delay_adds_to_the_real_one() -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    keys = SiteKeys("emu")
    clock = WallClock()
    with (
        open_zenoh_session(build_zenoh_config(listen=[f"tcp/127.0.0.1:{port}"])) as s_site,
        open_zenoh_session(build_zenoh_config(connect=[f"tcp/127.0.0.1:{port}"])) as s_master,
    ):
        site = ZenohEndpoint(s_site, keys, role="site", clock=clock)
        master = EmulatedEndpoint(
            ZenohEndpoint(s_master, keys, role="master", clock=clock),
            clock,
            np.random.default_rng(1),
            outgoing=LinkConfig(delay_s=0.3),
            incoming=LinkConfig(delay_s=0.2),
        )
        site.wait_for_peer(20.0, what="a master")
        time.sleep(0.2)  # subscriptions propagate
        t_sent = clock.now_s()
        master.send(command(0))
        got = []
        deadline = time.monotonic() + 10.0
        while not got and time.monotonic() < deadline:
            master.pump()
            got = site.receive()
            time.sleep(0.005)
        assert got and got[0].arrival_s - t_sent >= 0.3
        t_reply = clock.now_s()
        site.send(state(0))
        back = []
        deadline = time.monotonic() + 10.0
        while not back and time.monotonic() < deadline:
            back = master.receive()
            time.sleep(0.005)
        assert back and back[0].arrival_s - t_reply >= 0.2
        assert isinstance(back[0].message, SiteState)


# --------------------------------------------------------------- chunks on a slow link
ONE_MBIT_S = 125_000.0  # bytes/s


def framed_bytes(channel: str, key: str, data: bytes) -> int:
    """What the emulated line counts for one held message: its channel and key, then it."""
    return len(f"{channel}\0{key}\0".encode()) + len(data)


def test_a_command_sent_while_a_1_mb_frame_leaves_at_1_mbit_s_goes_after_the_delay_only():
    slow = LinkConfig(delay_s=0.1, bandwidth_bytes_per_s=ONE_MBIT_S)
    clock, inner, ep = emulated(slow, LinkConfig())
    big = frame(0, 480, width_px=700)  # 1,008,000 bytes of colour noise
    data = encode(big)
    assert len(data) > 1_000_000
    ep.send(big)
    n_chunks = ep.stats()["out_bulk"].sent
    assert n_chunks == -(-len(data) // (DEFAULT_CHUNK_BYTES - CHUNK_HEADER_BYTES)) == 17
    clock.set(0.5)
    ep.send(command(0))
    # The command's own 1 Mbit/s serialisation, then the 0.1 s delay; nothing of the frame.
    due_s = 0.5 + framed_bytes("cmd", "teletwin/fake/cmd", encode(command(0))) / ONE_MBIT_S + 0.1
    clock.set(due_s - 1e-6)
    ep.pump()
    assert [ch for _, _, ch, _ in inner.puts] == ["rgbd"]  # the first chunk left at 0.59 s
    clock.set(due_s)
    ep.pump()
    assert [(t, ch) for t, _, ch, _ in inner.puts if ch == "cmd"] == [(due_s, "cmd")]
    # The chunks leave one by one; a receiver's progress grows until the frame is whole.
    receiver = Reassembler(clock)
    fed, fractions, whole = 0, [], None
    for t in np.arange(1.0, 9.0, 1.0):
        clock.set(float(t))
        ep.pump()
        for t_put, key, ch, chunk in inner.puts[fed:]:
            if ch == "rgbd":
                whole = receiver.add(key, chunk, t_put) or whole
        fed = len(inner.puts)
        fractions.append(receiver.progress()[0].fraction if receiver.progress() else 1.0)
    wire_s = sum(framed_bytes("rgbd", "teletwin/fake/rgbd", c) for c in Chunker().split(data))
    assert wire_s / ONE_MBIT_S + 0.1 == pytest.approx(8.2, abs=0.05)  # whole at ≈ 8.2 s
    assert fractions[:7] == sorted(fractions[:7]) and 0.0 < fractions[0] < 0.15
    # A 61,440-byte chunk takes 0.49 s: 14 of the 17 have arrived by t = 7 s.
    assert fractions[6] == pytest.approx(14 / 17, abs=0.01) and whole is None
    clock.set(wire_s / ONE_MBIT_S + 0.1)
    ep.pump()
    for t_put, key, _ch, chunk in inner.puts[fed:]:
        whole = receiver.add(key, chunk, t_put) or whole
    assert whole == data


def test_incoming_chunks_cross_the_bulk_line_one_by_one_and_a_state_overtakes_them():
    slow = LinkConfig(delay_s=0.1, bandwidth_bytes_per_s=ONE_MBIT_S)
    clock, inner, ep = emulated(slow, slow)
    big = frame(1, 480, width_px=700)
    data = encode(big)
    # Over a fast real link all chunks arrive at once; the emulated line spreads them out.
    inner.arrivals = [(0.0, "teletwin/fake/rgbd", c) for c in Chunker().split(data)]
    assert ep.receive() == []
    clock.set(0.5)
    inner.arrivals = [(0.5, "teletwin/fake/state", encode(state(3)))]
    assert ep.receive() == []
    ep.send(command(5))  # master → site while the frame comes in
    # Each goes after its own serialisation and the 0.1 s delay, as if the frame were not.
    cmd_due_s = 0.5 + framed_bytes("cmd", "teletwin/fake/cmd", encode(command(5))) / ONE_MBIT_S
    cmd_due_s += 0.1
    clock.set(cmd_due_s - 1e-6)
    ep.pump()
    assert [ch for _, _, ch, _ in inner.puts] == []
    clock.set(cmd_due_s)
    ep.pump()
    assert [(t, ch) for t, _, ch, _ in inner.puts] == [(cmd_due_s, "cmd")]
    due_s = 0.5 + len(encode(state(3))) / ONE_MBIT_S + 0.1
    clock.set(due_s)
    got = ep.receive()
    assert [(r.arrival_s, type(r.message).__name__) for r in got] == [(due_s, "SiteState")]
    (p,) = ep.progress()
    assert (p.key, p.total_bytes, p.chunks_received) == ("teletwin/fake/rgbd", len(data), 1)
    seen = []
    for t in (2.0, 4.0, 6.0):
        clock.set(t)
        assert ep.receive() == []
        seen.append(ep.progress()[0].bytes_received)
    assert seen == sorted(seen) and seen[0] < seen[-1] < len(data)
    clock.set(8.3)
    (r,) = ep.receive()
    assert isinstance(r.message, RgbdFrame) and r.arrival_s == pytest.approx(8.2, abs=0.05)
    np.testing.assert_array_equal(r.message.rgb, big.rgb)
    assert ep.progress() == ()


def test_over_zenoh_a_state_overtakes_a_1_mb_frame_on_an_emulated_1_mbit_s_link() -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    keys = SiteKeys("emu-bulk")
    clock = WallClock()
    big = frame(2, 480, width_px=700)
    with (
        open_zenoh_session(build_zenoh_config(listen=[f"tcp/127.0.0.1:{port}"])) as s_site,
        open_zenoh_session(build_zenoh_config(connect=[f"tcp/127.0.0.1:{port}"])) as s_master,
    ):
        site = ZenohEndpoint(s_site, keys, role="site", clock=clock)
        slow = LinkConfig(delay_s=0.05, bandwidth_bytes_per_s=ONE_MBIT_S)
        master = EmulatedEndpoint(
            ZenohEndpoint(s_master, keys, role="master", clock=clock),
            clock,
            np.random.default_rng(2),
            outgoing=slow,
            incoming=slow,
        )
        site.wait_for_peer(20.0, what="a master")
        warm: list = []
        deadline = time.monotonic() + 10.0
        while not warm and time.monotonic() < deadline:  # until the subscriptions are live
            site.send(state(0))
            time.sleep(0.1)
            warm = master.receive()
        assert warm
        got: list = []
        # The frame (about 8 s at 1 Mbit/s) goes first, the state right after it. Frames
        # are droppable on a starved machine: send again until the line holds one (≤ 5).
        for _ in range(5):
            site.send(big)
            site.send(state(1))
            got = []
            deadline = time.monotonic() + 5.0
            while not got and time.monotonic() < deadline:
                got = [r for r in master.receive() if r.message.seq == 1]
                time.sleep(0.005)
            if got:
                break
        assert [type(r.message).__name__ for r in got] == ["SiteState"]
        # The frame is still on its way (8 s in all): its first chunk shows after 0.5 s.
        deadline = time.monotonic() + 5.0
        while not master.progress() and time.monotonic() < deadline:
            master.receive()
            time.sleep(0.02)
        first = master.progress()[0]
        assert first.bytes_received < first.total_bytes
        time.sleep(1.5)  # ≥ 2 more chunks of 61 kB at 125 kB/s
        master.receive()
        assert master.progress()[0].bytes_received > first.bytes_received
        master.inner.close()  # type: ignore[attr-defined]
        site.close()
