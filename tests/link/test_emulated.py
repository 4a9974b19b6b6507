"""The emulated link: delay, loss and bandwidth in front of a real endpoint."""

from __future__ import annotations

import socket
import time

import numpy as np

from teletwin.clock import SimClock, WallClock
from teletwin.geometry import SE3
from teletwin.link import Command, Decoder, LinkConfig, RgbdFrame, SiteState, encode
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


def frame(seq: int, side_px: int = 100) -> RgbdFrame:
    return RgbdFrame(
        seq=seq,
        t_s=0.0,
        sensor="kinect",
        rgb=np.zeros((side_px, side_px, 3), np.uint8),
        depth=np.ones((side_px, side_px), np.float32),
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

    def put(self, key: str, channel: Channel, data: bytes) -> None:
        self.puts.append((self.clock.now_s(), key, channel, data))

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
    # 1 Mbit/s = 125,000 bytes/s; a 100×100 frame (30,000 B RGB + 40,000 B depth + header)
    # occupies the wire for about 0.56 s. The command sent right after it leaves at once.
    slow = LinkConfig(bandwidth_bytes_per_s=125_000.0)
    clock, inner, ep = emulated(slow, LinkConfig())
    ep.send(frame(0))
    ep.send(command(0))
    clock.advance(0.01)
    ep.pump()
    assert [ch for _, _, ch, _ in inner.puts] == ["cmd"]
    n_bytes = len(encode(frame(0))) + len("rgbd\0teletwin/fake/rgbd\0")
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
