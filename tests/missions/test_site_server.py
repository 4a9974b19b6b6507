"""The site side never trusts the link: guard drops, watchdog hold, requests, corrupt bytes."""

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import event, given, settings
from hypothesis import strategies as st

from teletwin.errors import MissionError
from teletwin.geometry import SO3
from teletwin.link.messages import Command
from teletwin.missions import Session, SessionConfig, SiteServerConfig
from teletwin.scene import load_world
from teletwin.scene.tcp import tcp_pose


def _session() -> Session:
    return Session(load_world("smoke-lever"), seed=0, config=SessionConfig(delay_s=0.05))


def test_stale_expired_and_duplicate_commands_are_dropped_and_counted() -> None:
    s = _session()
    T = tcp_pose(s.world.scene.robot, np.array([0.45, 0.0, 0.6]), np.pi / 2)
    s.run_for(0.2)
    now = s.now_s

    def cmd(seq: int, t_s: float, expires_s: float) -> Command:
        return Command(
            seq=seq, t_s=t_s, expires_s=expires_s, T_world_ee_target=T, gripper_target_m=0.05
        )

    for c in (
        cmd(5, now, now + 1),
        cmd(5, now, now + 1),
        cmd(4, now - 0.1, now + 1),
        cmd(6, now, now + 0.01),
    ):
        s.link.master.send(c)
    s.run_for(0.2)
    g = s.server.guard.stats()
    assert g.accepted == 1
    assert g.dropped["duplicate"] == 1 and g.dropped["out_of_order"] == 1
    assert g.dropped["expired"] == 1  # it arrived 50 ms later, 40 ms after it expired


def test_watchdog_holds_when_commands_stop() -> None:
    s = _session()
    s.station.command(s.world.scene.robot.home_tcp_world(), np.pi / 2, gripper_m=0.05)
    s.run_for(0.3)
    assert s.server.state().holding is False
    s.run_for(1.0)  # no command for longer than the 0.5 s watchdog
    assert s.server.state().holding is True
    assert s.server.guard.stats().watchdog_trips == 1


def test_corrupt_bytes_and_bad_requests_are_counted_not_fatal() -> None:
    s = _session()
    s.link.master.send(b"\x93not msgpack at all")
    s.station.request("set.smoke", beta_per_m=-3.0)
    s.station.request("make.coffee")
    s.station.request("set.smoke", beta_per_m=2.0)
    s.run_for(0.2)
    assert sum(s.link.site.decoder.dropped.values()) == 1
    assert s.server.rejected["bad_smoke"] == 1 and s.server.rejected["unknown_request"] == 1
    assert s.site.smoke_beta_per_m == 2.0
    assert s.station.state is not None  # the site kept reporting


FAR_P = np.array([5.0, 0.0, 0.6])  # far outside the workspace: the site's guard rejects it


def _command(s: Session, seq: int, p_world: np.ndarray, *, ttl_s: float = 1.0) -> Command:
    now = s.now_s
    T = tcp_pose(s.world.scene.robot, p_world, np.pi / 2)
    return Command(
        seq=seq, t_s=now, expires_s=now + ttl_s, T_world_ee_target=T, gripper_target_m=0.05
    )


def _stream(s: Session, first_seq: int, n: int, p_world: np.ndarray) -> int:
    """Send ``n`` commands at 100 Hz from ``first_seq``; how many the link guard accepted."""
    before = s.server.guard.stats().accepted
    for k in range(n):
        s.link.master.send(_command(s, first_seq + k, p_world))
        s.run_for(0.01)
    s.run_for(0.1)  # let the last ones land (delay 0.05 s)
    return s.server.guard.stats().accepted - before


def test_a_command_the_site_guard_rejects_does_not_advance_the_link_guard() -> None:
    # Issue 10: the link guard adopted the command (its seq) before the site's guard rejected
    # it, so the next 100 commands were dropped as out of order and the arm held: 0 of 100.
    s = _session()
    home = s.world.scene.robot.home_tcp_world()
    assert _stream(s, 0, 5, home) == 5
    s.link.master.send(_command(s, 104, FAR_P))  # a plausible seq jump of 100
    s.run_for(0.1)
    assert sum(v for k, v in s.server.rejected.items() if "outside the workspace" in k) == 1
    assert _stream(s, 5, 100, home) == 100
    assert s.server.guard.current is not None and s.server.guard.current.seq == 104


def test_only_accepted_commands_feed_the_watchdog() -> None:
    # Issue 10: a stream the site's guard rejects kept the watchdog from tripping (0 trips).
    s = _session()
    home = s.world.scene.robot.home_tcp_world()
    assert _stream(s, 0, 1, home) == 1
    assert _stream(s, 1, 200, FAR_P) == 0  # 2 s of rejected commands
    # All 200 rejected by the site's guard: outside the workspace, or (the few in flight when
    # the watchdog's hold was stamped) older than that hold.
    assert sum(s.server.rejected.values()) == 200
    assert s.server.guard.stats().watchdog_trips == 1
    assert s.server.state().holding is True


def test_a_message_that_overflows_numpy_is_dropped_and_the_loop_lives() -> None:
    import msgpack

    s = _session()
    s.run_for(0.1)
    # A raw camera image whose pixels' shape [2**32, 2**32] wraps to 0 elements in int64 (a
    # state's arrays have a fixed layout now, whose sizes cannot overflow).
    wire = {"kind": "camera_image", "version": 1, "seq": 1, "t_s": 0.1, "camera": "left",
            "encoding": "raw", "pixels": ["|u1", [2**32, 2**32], b""], "data": b""}  # fmt: skip
    s.link.master.send(msgpack.packb(wire, use_bin_type=True))
    s.link.site.send(msgpack.packb(wire, use_bin_type=True))
    s.run_for(0.2)
    assert s.link.site.decoder.dropped == {"bad_field": 1}
    assert s.link.master.decoder.dropped == {"bad_field": 1}
    assert s.station.state is not None and s.station.state.t_s > 0.2  # both loops lived


def test_a_message_a_handler_chokes_on_is_dropped_and_counted(monkeypatch) -> None:
    s = _session()
    home = s.world.scene.robot.home_tcp_world()
    real_apply = s.site.apply

    def choke(cmd):
        if cmd.stamp_s < 0.05:
            raise ZeroDivisionError("a handler bug")
        return real_apply(cmd)

    monkeypatch.setattr(s.site, "apply", choke)
    s.link.master.send(_command(s, 0, home))
    s.run_for(0.1)
    assert s.server.rejected["handler_error.ZeroDivisionError"] == 1
    assert s.server.guard.stats().accepted == 0  # nothing of it was adopted
    assert _stream(s, 1, 10, home) == 10  # the loop lives and takes the next commands


def test_the_master_clock_offset_shifts_expiry_into_site_time() -> None:
    # The master's clock reads 100 s less than the site's; its commands expire 1 s after issue.
    from teletwin.clock import SimClock
    from teletwin.link.delay import InProcessLink, LinkConfig
    from teletwin.missions.site_server import SiteServer
    from teletwin.sim import SimSite

    world = load_world("smoke-lever")
    clock = SimClock(start_s=100.0)
    link = InProcessLink.symmetric(clock, np.random.default_rng(0), LinkConfig(delay_s=0.02))
    server = SiteServer(SimSite(world, clock=clock), link.site, clock, master_offset_s=-100.0)
    T = tcp_pose(world.scene.robot, world.scene.robot.home_tcp_world(), np.pi / 2)
    for k in range(10):
        t_master = clock.now_s() - 100.0
        link.master.send(
            Command(seq=k, t_s=t_master, expires_s=t_master + 1.0, T_world_ee_target=T,
                    gripper_target_m=0.05)
        )  # fmt: skip
        for _ in range(10):
            clock.advance(0.001)
            server.tick()
    for _ in range(30):  # the last command lands (delay 0.02 s)
        clock.advance(0.001)
        server.tick()
    assert server.guard.stats().accepted == 10
    assert server.site.stats.accepted == 10  # not "expired": 1 s left, in site time too
    assert not server.guard.should_hold(clock.now_s())


# --------------------------------------------------------------- end to end (issue 10)
hostile = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(2**63), 2**64 - 1),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([1e308, -1e308, 5e-324, 1e-300]),
    st.text(max_size=4),
    st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=8),
)
translations = st.lists(st.floats(-2.0, 2.0) | st.sampled_from([1e308, -1e308, 1e-300]),
                        min_size=3, max_size=3)  # fmt: skip


@st.composite
def wire_commands(draw, now_s, seq):
    """A command's wire map: mostly plausible values, any field possibly hostile."""
    t_s = now_s - draw(st.just(0.0) | st.floats(0.0, 0.3))
    q = SO3.from_rpy_radians(*draw(st.lists(st.floats(-3.2, 3.2), min_size=3, max_size=3)))
    fields = {
        "seq": seq + draw(st.integers(0, 3)),
        "t_s": t_s,
        "expires_s": t_s + draw(st.floats(0.0, 2.0)),
        "T_world_ee_target": [*q.wxyz.tolist(), *draw(translations)],
        "gripper_target_m": draw(st.floats(0.0, 0.2)),
        "gripper_force_n": draw(st.floats(0.0, 30.0)),
        "mode": draw(st.sampled_from(["move", "hold"])),
    }
    for name in draw(st.just([]) | st.lists(st.sampled_from(sorted(fields)), max_size=2)):
        fields[name] = draw(hostile)
    return {"kind": "command", "version": 2, "session_id": 0, **fields}


def command_bytes(wire):
    """``wire`` in the command's fixed layout (``teletwin.link.fixed_wire``) when its values
    fit it (any numbers do); else as a msgpack map, which the codec refuses as it is."""
    import struct

    import msgpack

    try:
        mode = {"move": 0, "hold": 1}.get(wire["mode"], 2) if isinstance(wire["mode"], str) else 3
        return struct.pack("<BBBQQ11d", 0x43, 2, mode, wire["seq"], wire["session_id"],
                           wire["t_s"], wire["expires_s"], *wire["T_world_ee_target"],
                           wire["gripper_target_m"], wire["gripper_force_n"])  # fmt: skip
    except (struct.error, TypeError):
        return msgpack.packb(wire, use_bin_type=True)


@pytest.fixture(scope="module")
def e2e():
    s = Session(load_world("smoke-lever"), seed=0, config=SessionConfig(delay_s=0.0))
    applied = []
    real_apply = s.site.apply

    def spy(cmd):
        verdict = real_apply(cmd)
        applied.append((cmd, verdict))
        return verdict

    s.site.apply = spy  # type: ignore[method-assign]
    return s, applied


@settings(max_examples=150, deadline=None)
@given(st.data())
def test_no_decoded_command_puts_a_non_finite_value_into_the_site(e2e, data) -> None:
    s, applied = e2e
    seq = s.server.guard.current.seq + 1 if s.server.guard.current is not None else 0
    wire = data.draw(wire_commands(s.now_s, seq))
    del applied[:]
    s.link.master.send(command_bytes(wire))
    s.run_for(0.003)  # the site loop must survive whatever arrived
    for cmd, verdict in applied:
        event("site accepted" if verdict.accepted else "site rejected")
        if not verdict.accepted:
            continue
        assert math.isfinite(cmd.stamp_s) and not math.isnan(cmd.expires_s)
        if cmd.hold:
            continue
        assert verdict.p_goal_world is not None and np.all(np.isfinite(verdict.p_goal_world))
        assert math.isfinite(cmd.pitch_rad)
        assert cmd.gripper is not None
        assert math.isfinite(cmd.gripper.opening_m) and math.isfinite(cmd.gripper.force_n)
    obs = s.site.observe()
    assert np.all(np.isfinite(obs.T_world_tcp.wxyz_xyz)) and np.all(np.isfinite(obs.q_rad))


# --------------------------------------------------------------- master restart (issue 11, item 3)
def _command_for(s, station, p, duration_s):
    """``station`` commands ``p`` at 100 Hz while the session steps (1 ms each)."""
    for k in range(round(duration_s * 1000)):
        if k % 10 == 0:
            station.command(p, np.pi / 2, gripper_m=0.05)
        s.step()


def _restarted_master(s, session_id):
    from teletwin.master import MasterStation

    # A new master process: a fresh station (seq from 0) on the same link and clock.
    return MasterStation(
        s.twin, s.link.master, s.clock, s.device, session_id=session_id,
        command_lifetime_s=s.config.delay_s + 2.0, clock_sync_rate_hz=0.0,
    )  # fmt: skip


def test_a_restarted_master_is_adopted_after_the_watchdog_and_the_old_session_never_runs() -> None:
    s = Session(load_world("smoke-lever"), seed=0, config=SessionConfig(delay_s=0.1))
    home = s.world.scene.robot.home_tcp_world()
    p_old, p_new = home + np.array([0.0, 0.06, 0.0]), home + np.array([0.0, -0.06, 0.0])
    old = s.station
    _command_for(s, old, p_old, 2.0)
    assert old.last_command is not None and old.last_command.seq == 199
    old_last_sent_s = s.now_s - 0.01
    # The master dies and restarts 0.1 s later with a new session, numbering from 0.
    s.run_for(0.1)
    new = s.station = _restarted_master(s, session_id=old.session_id ^ 0x5A5A)
    adopted_at = None
    for _ in range(150):  # 1.5 s of the new master at 100 Hz
        _command_for(s, new, p_new, 0.01)
        if adopted_at is None and s.server.guard.session_id == new.session_id:
            adopted_at = s.now_s
    g = s.server.guard.stats()
    # The old session's last command arrived at +0.1 s; the watchdog (0.5 s) lapsed and the
    # site held at +0.6 s; the site then takes only commands issued after its hold (the sim
    # site's own order check), which arrive one delay later: adopted at +0.7 s, plus at most
    # one command period (10 ms), the 10 ms this loop looks, and two 1 ms polls.
    assert adopted_at is not None
    assert 0.7 < adopted_at - old_last_sent_s <= 0.7 + 0.01 + 0.01 + 0.002
    assert g.sessions == 2 and g.dropped["out_of_order"] == 0  # no lockout
    assert g.dropped["foreign_session"] > 0  # the newcomer waited for the lapse
    # Commands of the old session still queued somewhere arrive now: never executed.
    dropped_before = g.dropped_total
    for _ in range(20):
        old.command(p_old, np.pi / 2, gripper_m=0.05)  # seq 200…, fresh stamps, unexpired
        s.step()
    _command_for(s, new, p_new, 1.0)
    g = s.server.guard.stats()
    assert g.dropped["old_session"] == 20 == g.dropped_total - dropped_before
    assert s.server.guard.session_id == new.session_id
    assert not s.server.guard.should_hold(s.now_s)  # the new master's commands flow on
    tcp = s.site.observe().T_world_tcp.translation()
    assert np.linalg.norm(tcp - p_new) < 0.005  # the arm went where the new master said


def test_a_second_master_cannot_take_over_a_live_session() -> None:
    s = Session(load_world("smoke-lever"), seed=0, config=SessionConfig(delay_s=0.1))
    home = s.world.scene.robot.home_tcp_world()
    p_live, p_intruder = home + np.array([0.0, 0.06, 0.0]), home + np.array([0.0, -0.06, 0.0])
    live = s.station
    intruder = _restarted_master(s, session_id=live.session_id + 1)
    for k in range(2000):  # 2 s: both at 100 Hz, interleaved
        if k % 10 == 0:
            live.command(p_live, np.pi / 2, gripper_m=0.05)
        if k % 10 == 5:
            intruder.command(p_intruder, np.pi / 2, gripper_m=0.05)
        s.step()
    g = s.server.guard.stats()
    # Every intruder command that arrived (sent before 1.9 s) was dropped.
    assert g.dropped["foreign_session"] == 190 == g.dropped_total
    assert g.accepted == 190 and s.server.guard.session_id == live.session_id
    tcp = s.site.observe().T_world_tcp.translation()
    assert np.linalg.norm(tcp - p_live) < 0.005


def _explicit_session(delay_s: float = 0.05) -> Session:
    from teletwin.missions import SiteServerConfig

    return Session(
        load_world("smoke-lever"),
        seed=0,
        config=SessionConfig(delay_s=delay_s),
        server=SiteServerConfig(watchdog_s=0.5, explicit_control=True),
    )


def test_an_explicit_site_obeys_only_the_commander_it_granted_and_hands_over_on_release() -> None:
    from teletwin.link import CONTROL_RELEASE, CONTROL_REQUEST, Event

    s = _explicit_session()
    home = s.world.scene.robot.home_tcp_world()
    p_a, p_b = home + np.array([0.0, 0.06, 0.0]), home + np.array([0.0, -0.06, 0.0])
    st = s.station
    s.run_for(0.2)  # the site's first announcement: nobody commands
    assert st.control is not None and st.control.commander is None
    assert not st.commanding and st.command(p_a, np.pi / 2, gripper_m=0.05) is None
    assert st.withheld["observer"] == 1
    epoch = st.control.site_epoch
    assert st.request_control("ann")
    s.run_for(0.2)
    assert st.control.commands(st.session_id) and st.commanding
    _command_for(s, st, p_a, 1.5)
    tcp = s.site.observe().T_world_tcp.translation()
    assert np.linalg.norm(tcp - p_a) < 0.005
    # A second master (session 77) asks while ann commands: refused, its commands dropped.
    other = 77
    s.link.master.send(
        Event(seq=0, t_s=s.now_s, name=CONTROL_REQUEST,
              data={"session_id": other, "name": "bo", "site_epoch": epoch})
    )  # fmt: skip
    for k in range(10):
        s.link.master.send(replace(_command(s, 1000 + k, p_b), session_id=other))
        _command_for(s, st, p_a, 0.01)
    s.run_for(0.1)
    assert s.server.arbiter is not None and s.server.arbiter.refused["busy"] == 1
    assert s.server.rejected["not_commander"] == 10
    assert st.control.commands(st.session_id)
    # ann releases: the site holds at once, bo is granted and moves the arm.
    st.release_control()
    s.run_for(0.2)
    assert s.server.state().holding and st.control.commander is None
    s.link.master.send(
        Event(seq=1, t_s=s.now_s, name=CONTROL_RELEASE, data={"session_id": st.session_id})
    )  # a second release by the one who no longer commands: refused, harmless
    s.link.master.send(
        Event(seq=2, t_s=s.now_s, name=CONTROL_REQUEST,
              data={"session_id": other, "name": "bo", "site_epoch": epoch})
    )  # fmt: skip
    s.run_for(0.2)
    assert st.control.commander is not None and st.control.commander.name == "bo"
    assert not st.commanding and st.command(p_a, np.pi / 2, gripper_m=0.05) is None
    before = s.server.guard.stats().accepted
    for k in range(150):
        s.link.master.send(replace(_command(s, k, p_b), session_id=other))
        s.run_for(0.01)
    assert s.server.guard.stats().accepted - before >= 140
    tcp = s.site.observe().T_world_tcp.translation()
    assert np.linalg.norm(tcp - p_b) < 0.005


def test_an_explicit_site_changes_its_smoke_only_for_the_commander() -> None:
    from teletwin.link import Event

    s = _explicit_session()
    st = s.station
    s.run_for(0.2)
    st.request("set.smoke", beta_per_m=3.0)  # nobody commands yet: not even this station
    s.link.master.send(
        Event(seq=90, t_s=s.now_s, name="set.smoke", data={"beta_per_m": 4.0})
    )  # no session at all
    s.run_for(0.2)
    assert s.site.smoke_beta_per_m == 0.0 and s.server.rejected["not_commander"] == 2
    assert st.request_control("ann")
    s.run_for(0.2)
    s.link.master.send(
        Event(seq=91, t_s=s.now_s, name="set.smoke", data={"beta_per_m": 5.0, "session_id": 77})
    )  # another master's session, while ann commands
    s.run_for(0.2)
    assert s.site.smoke_beta_per_m == 0.0 and s.server.rejected["not_commander"] == 3
    st.request("set.smoke", beta_per_m=2.0)
    s.run_for(0.2)
    assert s.site.smoke_beta_per_m == 2.0


def test_a_request_for_an_old_epoch_is_refused_and_a_departed_commander_frees_the_site() -> None:
    s = _explicit_session()
    st = s.station
    s.run_for(0.2)
    assert st.control is not None
    st.control = replace(st.control, site_epoch=st.control.site_epoch + 1)
    st.request_control("ann")  # names an epoch this site never had (a site before a restart)
    s.run_for(0.2)
    assert s.server.arbiter is not None and s.server.arbiter.refused["wrong_epoch"] == 1
    assert st.control.commander is None
    st.request_control("ann")
    s.run_for(0.2)
    assert st.commanding
    home = s.world.scene.robot.home_tcp_world()
    _command_for(s, st, home, 0.5)
    assert not s.server.state().holding
    s.server.master_gone("ann")  # its liveliness token went away
    assert s.server.state().holding  # at once, not after the watchdog
    s.run_for(0.2)
    assert st.control.commander is None and not st.commanding


def _heard_integers(s: Session) -> list[int]:
    """Every integer in the site's ``control.commander`` announcement, as any master hears it."""
    assert s.server.arbiter is not None
    ann = s.server.arbiter.announcement(seq=0, t_s=s.now_s)
    return sorted(
        v for v in ann.data.values() if isinstance(v, int) and not isinstance(v, bool) and v >= 0
    )


def _ann_commanding_toward_a() -> tuple[Session, np.ndarray, np.ndarray]:
    """An explicit site whose commander "ann" has driven 1 s toward p_a; p_a and p_b, 6 cm
    either side of home."""
    s = _explicit_session()
    st = s.station
    home = s.world.scene.robot.home_tcp_world()
    p_a, p_b = home + np.array([0.0, 0.06, 0.0]), home + np.array([0.0, -0.06, 0.0])
    s.run_for(0.2)
    assert st.request_control("ann")
    s.run_for(0.2)
    _command_for(s, st, p_a, 1.0)
    return s, p_a, p_b


def test_a_second_master_cannot_command_or_release_with_what_the_site_announces() -> None:
    # Every master hears who commands; a second authenticated master (allowed to put on the
    # command keys, not granted control) must learn nothing from it that makes the site take
    # its commands or its release as the commander's.
    from teletwin.link import CONTROL_RELEASE, Event

    s, p_a, p_b = _ann_commanding_toward_a()
    st = s.station
    heard = _heard_integers(s)
    assert len(heard) >= 2  # the commander's identity and the epoch
    arbiter = s.server.arbiter
    assert arbiter is not None
    changes = arbiter.changes
    for k, sid in enumerate(heard):
        s.link.master.send(
            Event(seq=500 + k, t_s=s.now_s, name=CONTROL_RELEASE, data={"session_id": sid})
        )
    s.run_for(0.1)
    assert arbiter.changes == changes and st.control is not None
    assert st.control.commands(st.session_id)
    assert arbiter.refused["not_commander_release"] == len(heard)
    not_commander = s.server.rejected["not_commander"]
    for _ in range(50):
        ex = s.server.state().executed_command_seq  # in every state the site publishes
        assert ex is not None
        for sid in heard:
            s.link.master.send(replace(_command(s, ex + 20, p_b), session_id=sid))
        _command_for(s, st, p_a, 0.01)
    s.run_for(0.2)
    assert s.server.rejected["not_commander"] - not_commander == 50 * len(heard)
    tcp = s.site.observe().T_world_tcp.translation()
    assert np.linalg.norm(tcp - p_a) < 0.005


def test_only_the_commanders_echoes_set_the_sites_estimate_of_its_clock() -> None:
    # The site's time.request goes to every master. A second master (allowed to put, not
    # granted) that answers it must not move the site's estimate of the master's clock, which
    # decides expiry: claiming the master reads 10 s less made every command of the real
    # commander "future" (the arm held); a claim under the 0.5 s lead would have let commands
    # run up to that long after they expired.
    from teletwin.link import TIME_REQUEST
    from teletwin.link.clock_sync import time_echo
    from teletwin.missions import SiteServerConfig

    s = Session(
        load_world("smoke-lever"),
        seed=0,
        config=SessionConfig(delay_s=0.05, site_clock_offset_s=5.0, clock_sync_rate_hz=2.0),
        server=SiteServerConfig(watchdog_s=0.5, explicit_control=True),
    )
    st = s.station
    home = s.world.scene.robot.home_tcp_world()
    s.run_for(0.2)
    assert st.request_control("ann")
    s.run_for(0.2)
    _command_for(s, st, home, 1.5)  # the site has compared clocks with ann's (2 Hz)
    est = s.server.sync.estimate
    assert est is not None and abs(est.offset_s - 5.0) < 1e-6  # site − master
    site_now = s.server.clock.now_s
    refused = s.server.rejected["echo_not_from_commander"]
    before = s.server.guard.stats()
    for k in range(6):
        req = s.server.sync.request(seq=900 + k, now_s=site_now())  # what every master hears
        assert req.name == TIME_REQUEST
        t_forged = float(req.data["t0_s"]) - 5.0 - 10.0
        s.link.master.send(time_echo(req, seq=k, t1_s=t_forged, t2_s=t_forged))
        _command_for(s, st, home, 0.2)  # ann commands at 100 Hz meanwhile
    assert abs(s.server.guard.master_time_s(site_now()) - s.now_s) < 1e-6
    assert s.server.rejected["echo_not_from_commander"] - refused == 6
    est = s.server.sync.estimate
    assert est is not None and est.samples >= 3  # ann's own echoes kept coming
    after = s.server.guard.stats()
    assert after.dropped == before.dropped  # nothing of ann's became future or expired
    assert after.accepted - before.accepted >= 115  # of 120 sent, the last in flight
    assert not s.server.state().holding


def test_a_site_that_compares_clocks_takes_no_command_before_it_has_compared_them() -> None:
    # The master's clock reads 0.4 s more than the site's. Until the site has an estimate of
    # its commander's clock it reads the command stamps as site times, so a command that
    # expired 50 ms before it arrived looks alive for 0.35 s more (and its stamp, under the
    # 0.5 s lead, is not "future"): the announcement says the site drops commands until
    # then, and it must.
    from teletwin.missions import SiteServerConfig

    s = Session(
        load_world("smoke-lever"),
        seed=0,
        config=SessionConfig(delay_s=0.05, site_clock_offset_s=-0.4, clock_sync_rate_hz=2.0),
        server=SiteServerConfig(watchdog_s=0.5, explicit_control=True),
    )
    st = s.station
    home = s.world.scene.robot.home_tcp_world()
    T = tcp_pose(s.world.scene.robot, home + np.array([0.0, 0.06, 0.0]), np.pi / 2)
    s.run_for(0.2)
    arbiter = s.server.arbiter
    asked_s = s.now_s  # the request's stamp
    assert arbiter is not None and st.request_control("ann")
    for _ in range(200):  # until the site grants (the request takes 0.05 s)
        if arbiter.commander is not None:
            break
        s.step()
    assert arbiter.commander is not None and s.server.sync.estimate is None

    def expired(seq: int, t_s: float) -> Command:  # 1 ms to live, master clock
        return Command(
            seq=seq, t_s=t_s, expires_s=t_s + 0.001, T_world_ee_target=T,
            gripper_target_m=0.05, session_id=st.session_id,
        )  # fmt: skip

    s.link.master.send(expired(5, asked_s + 0.001))
    s.run_for(0.06)  # it has landed; the site's first time request is not answered yet
    assert s.server.guard.stats().accepted == 0 and s.site.stats.accepted == 1  # the hold
    assert s.server.rejected["clock_not_compared"] == 1
    s.run_for(1.0)  # the clocks are compared now
    est = s.server.sync.estimate
    assert est is not None and abs(est.offset_s + 0.4) < 1e-6
    s.link.master.send(expired(6, s.now_s - 0.05))
    s.run_for(0.1)
    assert s.server.guard.stats().dropped["expired"] == 1
    _command_for(s, st, home, 1.0)  # and the commander's own commands flow
    assert s.server.guard.stats().accepted >= 95 and not s.server.state().holding


@pytest.mark.parametrize("how", ["released", "declared_gone"])
def test_a_commander_that_released_and_asks_again_commands_but_nothing_from_before(how) -> None:
    # A console releases control (or the site declared it gone: its token went), then takes
    # it again with the same session: the site grants it and says so, so its commands must
    # move the arm (they were all dropped as old_session: "you command" and the arm never
    # moved). A command it stamped before it asked again (one still in flight) must not run
    # after the grant, nor any it sends before it asks.
    s, p_a, p_b = _ann_commanding_toward_a()
    st = s.station
    if how == "released":
        st.release_control()
    else:
        s.server.master_gone("ann")
    s.run_for(0.2)
    assert st.control is not None and st.control.commander is None
    early = replace(_command(s, 100_000, p_b, ttl_s=5.0), session_id=st.session_id)
    refused = s.server.rejected["not_commander"]
    s.link.master.send(replace(early, seq=99_999))  # before it asks: not the commander
    s.run_for(0.1)
    assert s.server.state().holding and s.server.rejected["not_commander"] == refused + 1
    assert st.request_control("ann")
    s.run_for(0.2)
    assert st.commanding
    s.link.master.send(early)  # stamped before the request: it arrives after the grant
    s.run_for(0.2)
    tcp = s.site.observe().T_world_tcp.translation()
    assert np.linalg.norm(tcp - p_a) < 0.005 and s.server.state().holding
    assert s.server.rejected["before_request"] == 1
    _command_for(s, st, p_b, 1.5)
    tcp = s.site.observe().T_world_tcp.translation()
    assert np.linalg.norm(tcp - p_b) < 0.005 and not s.server.state().holding


def test_a_flood_of_valid_commands_moves_the_arm_no_faster_than_the_speed_limit() -> None:
    # Ten commands a millisecond (10 kHz, ten times the master's rate), each valid and in
    # order, for a target 0.2 m away: every one is taken (the newest wins), and the arm's
    # anchor still moves at the site's speed limit (0.3 m/s), so the TCP cannot jump.
    s = _session()
    s.run_for(0.2)
    home = s.world.scene.robot.home_tcp_world()
    target = home + np.array([0.0, 0.2, 0.0])
    from teletwin.sim import GuardLimits

    limit_m_s = GuardLimits().max_speed_m_s  # the site's (Session builds it with the defaults)
    assert limit_m_s == 0.3
    seq = 0
    start = s.site.observe().T_world_tcp.translation()
    for k in range(2000):
        if k < 1000:
            for _ in range(10):
                s.link.master.send(_command(s, seq, target))
                seq += 1
        s.step()
        if k == 349:  # 0.3 s after the first ones landed (delay 0.05 s)
            moved = np.linalg.norm(s.site.observe().T_world_tcp.translation() - start)
            assert moved <= limit_m_s * 0.3 + 0.005
    g = s.server.guard.stats()
    assert g.accepted == 10_000 and g.dropped_total == 0
    tcp = s.site.observe().T_world_tcp.translation()
    assert np.linalg.norm(tcp - target) < 0.005  # got there, at the limit's pace


def test_an_rgbd_request_to_a_site_without_the_sensor_is_refused_not_fatal() -> None:
    # smoke-lever's site has stereo cameras only; rendering the frame raised out of the
    # server's tick, which ended a served site's loop.
    s = _session()
    s.station.request("request.rgbd")
    s.run_for(0.2)
    assert s.server.rejected["rgbd_unavailable"] == 1
    before = s.station.state.seq  # type: ignore[union-attr]
    s.run_for(0.1)
    assert s.station.state.seq > before  # type: ignore[union-attr]  # still reporting


def test_requests_every_tick_get_frames_at_the_request_rate_not_every_tick() -> None:
    # A master (any with the right to put) asking for an RGB-D frame and a camera image every
    # 1 ms tick must not make the site render 1,000 frames a second; every request is still
    # answered, by the next frame at ≤ 30 per second.
    s = Session(load_world("space-ball"), seed=0, config=SessionConfig(delay_s=0.05))
    s.run_for(0.1)
    sent: list[str] = []
    real_send = s.server.endpoint.send

    def spy(msg):
        sent.append(type(msg).__name__)
        return real_send(msg)

    s.server.endpoint.send = spy  # type: ignore[method-assign]
    t0 = s.now_s
    while s.now_s < t0 + 0.5:
        s.station.request("request.rgbd")
        s.station.request("request.image", camera="left")
        s.run_for(0.001)
    s.station.request("request.rgbd")
    s.run_for(0.2)  # the last request is answered at its slot
    n_rgbd, n_img = sent.count("RgbdFrame"), sent.count("CameraImage")
    # 0.5 s of requests + the 50 ms link at 30 per second: 15–17 of each, not 500.
    assert 14 <= n_rgbd <= 18 and 14 <= n_img <= 18, (n_rgbd, n_img)
    assert s.server.state().holding is not None  # the loop kept publishing its state
    with pytest.raises(MissionError, match="request_render_hz"):
        SiteServerConfig(request_render_hz=0.0)
