import pytest

from teletwin.errors import LinkError
from teletwin.geometry import SE3
from teletwin.link.guard import CommandGuard
from teletwin.link.messages import Command


def cmd(seq, t_s, *, ttl_s=1.0, mode="move"):
    return Command(
        seq=seq,
        t_s=t_s,
        expires_s=t_s + ttl_s,
        T_world_ee_target=SE3.from_translation([0.1 * seq, 0.0, 0.0]),
        gripper_target_m=0.01,
        mode=mode,
    )


def test_accepts_increasing_commands_and_tracks_the_newest():
    guard = CommandGuard(watchdog_s=0.5)
    assert guard.should_hold(0.0)  # nothing received yet
    assert guard.accept(cmd(0, 0.0), now_s=0.1) is None
    assert guard.accept(cmd(1, 0.01), now_s=0.11) is None
    assert guard.current is not None and guard.current.seq == 1
    assert not guard.should_hold(0.2)
    assert guard.target(0.2) is guard.current


def test_drops_by_reason_and_keeps_the_last_good_command():
    guard = CommandGuard(watchdog_s=1.0)
    guard.accept(cmd(5, 1.0), now_s=1.0)
    assert guard.accept(cmd(5, 1.0), now_s=1.01) == "duplicate"
    assert guard.accept(cmd(4, 0.99), now_s=1.02) == "out_of_order"
    assert guard.accept(cmd(6, 0.5), now_s=1.03) == "stale"  # higher seq, older stamp
    assert guard.accept(cmd(7, 1.02, ttl_s=0.01), now_s=1.04) == "expired"
    stats = guard.stats()
    assert stats.accepted == 1
    assert stats.dropped == {"duplicate": 1, "out_of_order": 1, "stale": 1, "expired": 1}
    assert stats.dropped_total == 4
    assert guard.current is not None and guard.current.seq == 5


def test_a_command_that_expires_in_flight_is_dropped_and_the_site_holds():
    # Delay 3 s, expiry 2 s after issue: arrives 1 s too late. Bad input case of issue 5.
    guard = CommandGuard(watchdog_s=0.5)
    assert guard.accept(cmd(0, 10.0, ttl_s=2.0), now_s=13.0) == "expired"
    assert guard.should_hold(13.0)
    assert guard.target(13.0) is None


def test_expiry_is_inclusive():
    guard = CommandGuard(watchdog_s=0.5)
    assert guard.accept(cmd(0, 0.0, ttl_s=1.0), now_s=1.0) is None  # expires_s == now


def test_max_age_drops_old_commands():
    guard = CommandGuard(watchdog_s=0.5, max_age_s=4.0)
    assert guard.accept(cmd(0, 0.0, ttl_s=10.0), now_s=4.5) == "stale"
    assert guard.accept(cmd(1, 1.0, ttl_s=10.0), now_s=4.5) is None


def test_watchdog_holds_when_commands_stop_and_resumes():
    guard = CommandGuard(watchdog_s=0.2)
    guard.accept(cmd(0, 0.0, ttl_s=10.0), now_s=0.0)
    assert not guard.should_hold(0.2)  # exactly watchdog_s: still fresh
    assert guard.should_hold(0.2001)
    assert guard.should_hold(0.3)  # the same outage counts once
    assert guard.stats().watchdog_trips == 1
    guard.accept(cmd(1, 0.35, ttl_s=10.0), now_s=0.35)
    assert not guard.should_hold(0.4)
    assert guard.should_hold(0.6)
    assert guard.stats().watchdog_trips == 2


def test_hold_mode_holds_without_a_watchdog_trip():
    guard = CommandGuard(watchdog_s=1.0)
    guard.accept(cmd(0, 0.0, mode="hold"), now_s=0.0)
    assert guard.should_hold(0.1)
    assert guard.stats().watchdog_trips == 0


@pytest.mark.parametrize("kwargs", [{"watchdog_s": 0.0}, {"watchdog_s": 1.0, "max_age_s": -1.0}])
def test_rejects_bad_settings(kwargs):
    with pytest.raises(LinkError):
        CommandGuard(**kwargs)


def test_bad_input_end_to_end_counted_drops_and_the_site_holds():
    """Issue 5 bad input: a corrupt message and a command after expiry over a 3 s link."""
    import numpy as np

    from teletwin.clock import SimClock
    from teletwin.link.delay import InProcessLink, LinkConfig

    clock = SimClock()
    link = InProcessLink.symmetric(clock, np.random.default_rng(0), LinkConfig(delay_s=3.0))
    guard = CommandGuard(watchdog_s=0.5)
    link.master.send(cmd(0, 0.0, ttl_s=5.0))  # arrives at 3 s, valid until 5 s
    clock.set(1.0)
    link.master.send(b"\x93\x01")  # corrupt (truncated msgpack array)
    link.master.send(cmd(1, 1.0, ttl_s=1.0))  # arrives at 4 s, expired at 2 s
    holds = {}
    for step in range(100, 600):  # site loop at 100 Hz from 1 s to 6 s
        clock.set(step * 0.01)
        for received in link.site.receive():
            assert isinstance(received.message, Command)
            guard.accept(received.message, clock.now_s())
        holds[step] = guard.should_hold(clock.now_s())
    assert link.site.decoder.dropped == {"not_msgpack": 1}
    assert guard.stats().dropped["expired"] == 1
    assert guard.stats().accepted == 1
    # Hold until the first command lands at 3.0 s, track it for watchdog_s = 0.5 s, then hold.
    assert holds[299] and not holds[300] and not holds[350] and holds[351] and holds[599]
