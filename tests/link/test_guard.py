import pytest

from teletwin.errors import LinkError
from teletwin.geometry import SE3
from teletwin.link.guard import CommandGuard
from teletwin.link.messages import Command


def cmd(seq, t_s, *, ttl_s=1.0, mode="move", session_id=0):
    return Command(
        seq=seq,
        t_s=t_s,
        expires_s=t_s + ttl_s,
        T_world_ee_target=SE3.from_translation([0.1 * seq, 0.0, 0.0]),
        gripper_target_m=0.01,
        mode=mode,
        session_id=session_id,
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
    assert guard.accept(cmd(8, 9.0), now_s=1.05) == "future"  # 7.95 s ahead, lead 1 s
    assert guard.accept(cmd(10**6, 1.05), now_s=1.05) == "seq_jump"
    stats = guard.stats()
    assert stats.accepted == 1
    assert stats.dropped == {
        "old_session": 0,
        "foreign_session": 0,
        "duplicate": 1,
        "out_of_order": 1,
        "future": 1,
        "seq_jump": 1,
        "stale": 1,
        "expired": 1,
    }
    assert stats.dropped_total == 6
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


def stream(guard, first_seq, t0_s, n, *, period_s=0.01):
    """Offer ``n`` valid commands at 100 Hz from seq ``first_seq`` at ``t0_s``; # accepted."""
    accepted = 0
    for k in range(n):
        t = t0_s + k * period_s
        accepted += guard.accept(cmd(first_seq + k, t), now_s=t) is None
    return accepted


@pytest.mark.parametrize(
    ("bad", "reason"),
    [
        (lambda t: cmd(2**63 - 1, t), "seq_jump"),
        (lambda t: cmd(5, t + 1e6, ttl_s=1e6), "future"),
        (lambda t: cmd(2**63 - 1, t + 1e6, ttl_s=1e6), "future"),
    ],
)
def test_one_implausible_command_does_not_lock_the_guard_out(bad, reason):
    # Issue 10: one such command made the guard drop 100 of 100 later commands.
    guard = CommandGuard(watchdog_s=0.5)
    assert stream(guard, 0, 0.0, 5) == 5
    got = guard.accept(bad(0.05), now_s=0.05)
    assert stream(guard, 5, 0.06, 100) == 100  # before the fix: 0
    assert got == reason
    assert guard.stats().dropped[reason] == 1
    assert guard.current is not None and guard.current.seq == 104


def test_an_implausible_first_command_is_not_adopted_either():
    guard = CommandGuard(watchdog_s=0.5)
    got = guard.accept(cmd(2**63 - 1, 0.0), now_s=0.0)
    assert guard.current is None and guard.should_hold(0.0)
    assert stream(guard, 0, 0.0, 100) == 100
    assert got == "seq_jump"


def test_plausibility_bounds_are_the_documented_ones():
    # Lead: t_s may be up to max_lead_s (default watchdog_s = 0.5 s) ahead of the master clock.
    guard = CommandGuard(watchdog_s=0.5)
    assert guard.check(cmd(0, 10.5), now_s=10.0) is None
    assert guard.check(cmd(0, 10.5001), now_s=10.0) == "future"
    # Seq: at most 1000 Hz * (t_s - t0) + 100 after the newest accepted command (seq0, t0).
    guard.accept(cmd(10, 10.0), now_s=10.0)
    assert guard.check(cmd(10 + 100 + 250, 10.25), now_s=10.25) is None
    assert guard.check(cmd(10 + 100 + 251, 10.25), now_s=10.25) == "seq_jump"
    # Before the first command the reference is seq 0 at master time 0.
    fresh = CommandGuard(watchdog_s=0.5, max_command_rate_hz=100.0, max_seq_gap=5)
    assert fresh.check(cmd(105, 1.0), now_s=1.0) is None
    assert fresh.check(cmd(106, 1.0), now_s=1.0) == "seq_jump"


def test_a_lossy_link_at_the_masters_rate_passes_the_seq_bound():
    # Every 2nd of 200 commands at 1 kHz lost: the jumps of 2 are what the master produced.
    guard = CommandGuard(watchdog_s=0.5)
    accepted = sum(
        guard.accept(cmd(k, k * 1e-3), now_s=k * 1e-3 + 0.05) is None for k in range(0, 200, 2)
    )
    assert accepted == 100


def test_the_master_clock_estimate_is_injected():
    # The master's clock reads 100 s more than the site's: its commands are on time.
    guard = CommandGuard(watchdog_s=0.5, master_offset_s=100.0)
    assert guard.master_time_s(1.0) == 101.0
    assert guard.accept(cmd(0, 101.0), now_s=1.0) is None
    assert CommandGuard(watchdog_s=0.5).check(cmd(0, 101.0), now_s=1.0) == "future"
    # A clock-sync filter's current estimate, read at every check.
    estimate = {"offset_s": -5.0}
    synced = CommandGuard(watchdog_s=0.5, master_offset_s=lambda: estimate["offset_s"])
    assert synced.check(cmd(0, 1.0, ttl_s=1.0), now_s=6.0) is None
    estimate["offset_s"] = 0.0
    assert synced.check(cmd(0, 1.0, ttl_s=1.0), now_s=6.0) == "expired"
    estimate["offset_s"] = float("nan")
    with pytest.raises(LinkError, match="master_offset_s"):
        synced.check(cmd(0, 1.0), now_s=6.0)


def test_check_changes_nothing_and_commit_refuses_what_check_drops():
    guard = CommandGuard(watchdog_s=0.5)
    for _ in range(3):
        assert guard.check(cmd(0, 0.0), now_s=0.0) is None
    assert guard.current is None and guard.stats().accepted == 0
    assert guard.stats().dropped_total == 0
    guard.commit(cmd(0, 0.0), now_s=0.0)
    with pytest.raises(LinkError, match="duplicate"):
        guard.commit(cmd(0, 0.0), now_s=0.1)
    assert guard.stats().accepted == 1


@pytest.mark.parametrize(
    "kwargs",
    [
        {"max_lead_s": -1.0},
        {"max_lead_s": float("nan")},
        {"max_command_rate_hz": 0.0},
        {"max_seq_gap": -1},
        {"max_seq_gap": 1.5},
        {"master_offset_s": float("inf")},
    ],
)
def test_rejects_bad_plausibility_settings(kwargs):
    with pytest.raises(LinkError, match=next(iter(kwargs))):
        CommandGuard(watchdog_s=0.5, **kwargs)


# --------------------------------------------------------------- sessions (issue 11, item 3)
OLD, NEW = 0x1234_5678_9ABC_DEF0, 0x0FED_CBA9_8765_4321


def test_a_restarted_master_is_adopted_after_the_watchdog_not_locked_out():
    # The old master reached seq 5000 at t = 5 s; restarted, it numbers from 0 again.
    guard = CommandGuard(watchdog_s=0.5)
    for k in range(10):
        assert (
            guard.accept(cmd(4990 + k, 4.99 + 0.001 * k, session_id=OLD), 5.0 + 0.001 * k) is None
        )
    last_s = 5.009
    # Within the watchdog the old session is still the current one: the newcomer waits.
    assert guard.accept(cmd(0, 5.2, session_id=NEW), now_s=last_s + 0.4) == "foreign_session"
    # Just past it (0.5 s without an accepted command): the new session is adopted from seq 0.
    assert guard.accept(cmd(1, 5.6, session_id=NEW), now_s=last_s + 0.501) is None
    assert guard.session_id == NEW and guard.current is not None and guard.current.seq == 1
    assert guard.accept(cmd(2, 5.61, session_id=NEW), now_s=last_s + 0.51) is None
    assert guard.stats().sessions == 2
    assert guard.stats().dropped["out_of_order"] == 0  # no lockout


def test_old_session_commands_still_in_flight_are_never_executed_after_the_switch():
    guard = CommandGuard(watchdog_s=0.5)
    assert guard.accept(cmd(100, 1.0, ttl_s=10.0, session_id=OLD), now_s=1.0) is None
    assert guard.accept(cmd(0, 2.0, session_id=NEW), now_s=2.0) is None  # old one lapsed
    # Old commands arrive late: higher seq, newer stamp, unexpired — dropped all the same,
    # also after the new session has itself lapsed.
    assert guard.accept(cmd(101, 2.01, ttl_s=10.0, session_id=OLD), now_s=2.02) == "old_session"
    assert guard.accept(cmd(102, 5.0, ttl_s=10.0, session_id=OLD), now_s=5.0) == "old_session"
    assert guard.session_id == NEW
    assert guard.stats().dropped["old_session"] == 2
    assert guard.should_hold(5.0)  # the watchdog holds; nothing old took over


def test_a_released_session_is_heard_again_only_when_readmitted():
    guard = CommandGuard(watchdog_s=0.5)
    assert guard.accept(cmd(10, 1.0, session_id=OLD), now_s=1.0) is None
    guard.release()  # a hand-over (the commander released)
    assert guard.accept(cmd(11, 1.1, session_id=OLD), now_s=1.1) == "old_session"
    assert guard.should_hold(1.1) and guard.stats().watchdog_trips == 0
    guard.readmit(OLD)  # granted again: compared afresh
    assert guard.accept(cmd(12, 1.2, session_id=OLD), now_s=1.2) is None
    assert guard.session_id == OLD and not guard.should_hold(1.2)
    guard.readmit(NEW)  # a session never left: nothing changes
    assert guard.accept(cmd(0, 1.3, session_id=NEW), now_s=1.3) == "foreign_session"


def test_a_second_master_cannot_hijack_a_live_session():
    guard = CommandGuard(watchdog_s=0.5)
    t = 0.0
    hijacks = 0
    for k in range(3000):  # 3 s of the live master at 1 kHz, an intruder at 100 Hz
        t = 0.001 * k
        assert guard.accept(cmd(k, t, session_id=OLD), now_s=t) is None
        if k % 10 == 5:
            hijacks += guard.accept(cmd(k, t, session_id=NEW), now_s=t) == "foreign_session"
    assert hijacks == 300 and guard.stats().dropped["foreign_session"] == 300
    assert guard.session_id == OLD and guard.stats().accepted == 3000
    assert not guard.should_hold(t)


def test_a_rejected_new_session_command_changes_nothing():
    guard = CommandGuard(watchdog_s=0.5)
    guard.accept(cmd(5, 1.0, session_id=OLD), now_s=1.0)
    # After the lapse, a new session's command that fails its own checks is not adopted:
    # the old session stays current (not left), and still may continue.
    assert guard.accept(cmd(0, 9.0, session_id=NEW), now_s=2.0) == "future"
    assert guard.session_id == OLD
    assert guard.accept(cmd(6, 2.0, session_id=OLD), now_s=2.0) is None


def test_a_version_1_command_without_a_session_is_refused_by_the_codec():
    import msgpack

    from teletwin.link.codec import Decoder, decode, encode

    c = cmd(1, 1.0)
    assert decode(encode(c)).session_id == c.session_id  # v2 (the fixed layout) carries it
    wire = {  # how a v1 command travelled, before sessions (a msgpack map)
        "kind": "command",
        "version": 1,
        "seq": 1,
        "t_s": 1.0,
        "expires_s": c.expires_s,
        "T_world_ee_target": c.T_world_ee_target.wxyz_xyz.tolist(),
        "gripper_target_m": c.gripper_target_m,
        "gripper_force_n": c.gripper_force_n,
        "mode": c.mode,
    }
    dec = Decoder()
    assert dec(msgpack.packb(wire, use_bin_type=True)) is None
    assert dec.dropped == {"bad_version": 1}
