import numpy as np
import pytest

from teletwin.clock import SimClock
from teletwin.errors import LinkError
from teletwin.geometry import SE3
from teletwin.link.codec import encode
from teletwin.link.delay import DelayLine, InProcessLink, LinkConfig
from teletwin.link.messages import Command, Event


def line(config, seed=0):
    clock = SimClock()
    return clock, DelayLine(clock, np.random.default_rng(seed), config)


def test_fixed_delay_delivers_exactly_after_tau():
    clock, dl = line(LinkConfig(delay_s=3.0))
    dl.send(b"a")
    clock.advance(2.999)
    assert dl.receive() == []
    clock.advance(0.001)
    assert dl.receive() == [(3.0, b"a")]
    assert dl.stats().delivered == 1
    assert dl.stats().in_flight == 0


def test_bandwidth_queues_messages_behind_each_other():
    # A raw 640x480 RGB-D frame (uint8 RGB + float32 depth) is 2,150,400 bytes; at
    # 10 Mbit/s = 1.25e6 bytes/s it takes 1.72032 s on the wire, and a second one queues.
    clock, dl = line(LinkConfig(delay_s=0.1, bandwidth_bytes_per_s=1.25e6))
    frame = bytes(640 * 480 * 7)
    dl.send(frame)
    dl.send(frame)
    arrivals = []
    for _ in range(400):
        clock.advance(0.01)
        arrivals += [t for t, _ in dl.receive()]
    np.testing.assert_allclose(arrivals, [1.72032 + 0.1, 2 * 1.72032 + 0.1], atol=1e-9)


def test_bounded_queue_drops_when_the_wire_is_busy():
    clock, dl = line(LinkConfig(bandwidth_bytes_per_s=1000.0, max_queue_s=0.5))
    dl.send(bytes(400))  # wire busy until 0.4 s
    dl.send(bytes(400))  # waits 0.4 s: accepted, wire busy until 0.8 s
    dl.send(bytes(400))  # would wait 0.8 s > 0.5 s: dropped
    assert dl.stats().dropped_queue_full == 1
    clock.advance(10.0)
    assert len(dl.receive()) == 2


def test_loss_rate_matches_probability():
    clock, dl = line(LinkConfig(delay_s=0.01, loss_prob=0.2), seed=1)
    for _ in range(5000):
        dl.send(b"x")
    clock.advance(1.0)
    delivered = len(dl.receive())
    stats = dl.stats()
    assert stats.lost + delivered == 5000
    # Binomial(5000, 0.2): sd = 28 messages; 4 sd either side.
    assert abs(stats.lost - 1000) < 4 * 28


def test_jitter_never_makes_a_message_arrive_before_it_was_sent():
    clock, dl = line(LinkConfig(delay_s=0.001, jitter_s=0.05), seed=2)
    sent_at = {}
    for i in range(500):
        sent_at[i] = clock.now_s()
        dl.send(i.to_bytes(2, "little"))
        clock.advance(0.001)
    clock.advance(1.0)
    got = dl.receive()
    assert len(got) == 500
    assert all(t >= sent_at[int.from_bytes(d, "little")] for t, d in got)
    # Jitter (sd 50 ms) much larger than the 1 ms spacing reorders many messages.
    assert dl.stats().reordered > 100


def test_ordered_transport_keeps_order_despite_jitter():
    clock, dl = line(LinkConfig(delay_s=0.1, jitter_s=0.05, allow_reorder=False), seed=3)
    for i in range(300):
        dl.send(i.to_bytes(2, "little"))
        clock.advance(0.001)
    clock.advance(2.0)
    order = [int.from_bytes(d, "little") for _, d in dl.receive()]
    assert order == list(range(300))
    assert dl.stats().reordered == 0


def test_forced_reordering_without_jitter():
    clock, dl = line(LinkConfig(delay_s=0.1, reorder_prob=0.3, reorder_delay_s=0.05), seed=4)
    for i in range(1000):
        dl.send(i.to_bytes(2, "little"))
        clock.advance(0.01)  # 10 ms spacing: a 50 ms hold is overtaken by ~4 messages
    clock.advance(1.0)
    got = dl.receive()
    assert len(got) == 1000
    reordered = dl.stats().reordered
    # About 30 % of messages are held; each held one is delivered after later ones.
    assert 240 < reordered < 360


def test_same_seed_same_arrivals():
    def run(seed):
        clock, dl = line(LinkConfig(delay_s=0.2, jitter_s=0.02, loss_prob=0.1), seed=seed)
        for i in range(200):
            dl.send(bytes([i]))
            clock.advance(0.005)
        clock.advance(1.0)
        return dl.receive()

    assert run(7) == run(7)
    assert run(7) != run(8)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"delay_s": -0.1},
        {"jitter_s": float("nan")},
        {"loss_prob": 1.5},
        {"bandwidth_bytes_per_s": 0.0},
        {"max_queue_s": -1.0},
    ],
)
def test_config_rejects_bad_values(kwargs):
    name = next(iter(kwargs))
    with pytest.raises(LinkError, match=name):
        LinkConfig(**kwargs)


def make_command(seq, t_s):
    return Command(
        seq=seq,
        t_s=t_s,
        expires_s=t_s + 10.0,
        T_world_ee_target=SE3.identity(),
        gripper_target_m=0.0,
    )


def test_in_process_link_carries_messages_both_ways_and_drops_corrupt_ones():
    clock = SimClock()
    link = InProcessLink(
        clock,
        np.random.default_rng(0),
        uplink=LinkConfig(delay_s=3.0),
        downlink=LinkConfig(delay_s=2.0),
    )
    link.master.send(make_command(0, 0.0))
    link.master.send(b"\xc1garbage")
    link.site.send(Event(seq=0, t_s=0.0, name="button.beep"))
    link.site.send(encode(Event(seq=1, t_s=0.0, name="fan.on"))[:-3])  # truncated
    clock.set(2.0)
    assert [r.message.kind for r in link.master.receive()] == ["event"]
    assert link.site.receive() == []
    clock.set(3.0)
    got = link.site.receive()
    assert [(r.arrival_s, r.message.kind) for r in got] == [(3.0, "command")]
    assert link.site.decoder.dropped == {"not_msgpack": 1}
    assert link.master.decoder.dropped_total == 1
