"""The master station: compliant pads, and a loop that no message can stop."""

import numpy as np
import pytest

from teletwin.errors import MasterError
from teletwin.master.station import compliant_pads


def test_compliant_pads_give_the_series_stiffness_force() -> None:
    o, r, K, kf = np.array([0.5, 0.0, 0.4]), 0.035, 3000.0, 2000.0
    # Pads commanded 3 mm into the ball on each side.
    d = np.array([0.0, r - 0.003, 0.0])
    p1, p2 = o + d, o - d
    q1, q2 = compliant_pads(p1, p2, o, r, K, kf)
    dl = r - np.linalg.norm(q1 - o)
    # F = K Δl = k_s δ with k_s = K k_f / (K + k_f) = 1200 N/m.
    assert K * dl == pytest.approx(1200.0 * 0.003)
    assert np.linalg.norm(q2 - o) == pytest.approx(r - dl)


def test_pads_outside_the_ball_are_left_alone() -> None:
    o = np.zeros(3)
    p1, p2 = np.array([0.0, 0.05, 0.0]), np.array([0.0, -0.05, 0.0])
    q1, q2 = compliant_pads(p1, p2, o, 0.035, 3000.0, 2000.0)
    np.testing.assert_array_equal(q1, p1)
    np.testing.assert_array_equal(q2, p2)


def test_twin_penalty_shapes_carry_each_objects_stiffness() -> None:
    from teletwin.master.contact import penalty_force_n
    from teletwin.master.twin import Twin
    from teletwin.scene import load_scene

    twin = Twin(load_scene("smoke-lever"))
    shapes = twin.penalty_shapes()
    box_k = twin.scene.objects["box"].stiffness_n_per_m
    assert any(k == box_k for _, k in shapes)
    # A probe 2 mm inside the box's -x face is pushed back along -x with K · 2 mm.
    face = twin.scene.feature("box.corner_mxpypz").p_world
    p = face + np.array([0.002, -0.05, -0.05])
    f = sum(penalty_force_n(p, 0.0, (s,), stiffness_n_per_m=k) for s, k in shapes)
    np.testing.assert_allclose(f, [-box_k * 0.002, 0.0, 0.0], atol=1e-6)


# --------------------------------------------------------------- the loop lives (issue 10)
def _station():
    from teletwin.clock import SimClock
    from teletwin.link.delay import InProcessLink, LinkConfig
    from teletwin.master.haptics import SimulatedHandController
    from teletwin.master.station import MasterStation
    from teletwin.master.twin import Twin
    from teletwin.scene import load_scene

    clock = SimClock()
    link = InProcessLink.symmetric(clock, np.random.default_rng(0), LinkConfig(delay_s=0.01))
    twin = Twin(load_scene("smoke-lever"))
    device = SimulatedHandController(clock, max_force_n=5.0, max_records=1)
    station = MasterStation(twin, link.master, clock, device)
    station.command(twin.scene.robot.home_tcp_world(), np.pi / 2, gripper_m=0.05)
    return clock, link, station


def _state(seq, t_s):
    from teletwin.geometry import SE3
    from teletwin.link.messages import SiteState

    return SiteState(
        seq=seq, t_s=t_s, q_rad=np.zeros(4), qd_rad_per_s=np.zeros(4),
        T_world_ee=SE3.from_translation([0.45, 0.0, 0.65]), gripper_opening_m=0.05,
        finger_force_n=np.zeros(2), wrist_wrench_n_nm=np.zeros(6),
    )  # fmt: skip


def _event(name):
    from teletwin.link.messages import Event

    return Event(seq=0, t_s=0.0, name=name)


def _run(clock, link, station, *, first_seq, duration_s, ahead_s=0.0):
    """The site reports at 100 Hz, stamped ``ahead_s`` ahead; the master ticks at 1 kHz."""
    for k in range(round(duration_s * 1000)):
        if k % 10 == 0:
            link.site.send(_state(first_seq + k // 10, clock.now_s() + ahead_s))
        clock.advance(0.001)
        station.tick()


def test_a_state_from_a_site_clock_ahead_is_dropped_and_counted() -> None:
    for rate_hz, reason in ((2.0, "before_clock_sync"), (0.0, "site_clock_ahead")):
        _clock_ahead_case(rate_hz, reason)


def _clock_ahead_case(rate_hz: float, reason: str) -> None:
    # Issue 10: PhantomPredictor.record_measurement raised (arrival before the site stamp)
    # out of MasterStation.tick, and the master loop died.
    clock, link, station = _station()
    station.clock_sync_rate_hz = rate_hz
    _run(clock, link, station, first_seq=0, duration_s=0.1)
    _run(clock, link, station, first_seq=10, duration_s=0.1, ahead_s=1.0)  # 10 such states
    _run(clock, link, station, first_seq=20, duration_s=0.1)
    # With clock sync on and nobody answering, the clocks were never compared: the drops
    # are counted apart (and not warned about). With one shared clock, the clock is ahead.
    assert station.dropped == {reason: 10}
    assert station.state is not None and station.state.seq == 29  # the loop lived
    assert station.phantom.tau_s == pytest.approx(0.01)  # the odd states did not enter τ̂
    assert len(station.log.t_s) == 300


@pytest.mark.parametrize(
    ("error", "reason"),
    [(MasterError("odd state"), "bad_state"), (ValueError("a bug"), "handler_error.ValueError")],
)
def test_a_state_the_phantom_chokes_on_is_dropped_and_counted(monkeypatch, error, reason):
    clock, link, station = _station()
    real = station.phantom.record_state

    def choke(state, arrival_s, **kw):
        if state.seq == 3:
            raise error
        real(state, arrival_s, **kw)

    monkeypatch.setattr(station.phantom, "record_state", choke)
    _run(clock, link, station, first_seq=0, duration_s=0.1)
    assert station.dropped == {reason: 1}
    assert station.state is not None and station.state.seq == 9


# --------------------------------------------------------------- clock sync (issue 11, item 4)
def test_the_station_answers_time_requests_and_keeps_them_out_of_its_events() -> None:
    from teletwin.link.clock_sync import ClockSync

    clock, link, station = _station()
    site_sync = ClockSync(role="site")
    link.site.send(site_sync.request(seq=0, now_s=clock.now_s() + 5.0))  # site clock +5 s
    link.site.send(_event("button.beep"))
    got = []
    for _ in range(30):
        clock.advance(0.001)
        station.tick()
        for rec in link.site.receive():
            if getattr(rec.message, "name", "") == "time.echo":
                got.append(site_sync.take_echo(rec.message, clock.now_s() + 5.0))
    assert got == [None]  # one echo, matched and used
    assert site_sync.offset_s == pytest.approx(5.0, abs=0.011)  # site − master, seen from the site
    assert [e.name for e in station.events] == ["button.beep"]


def test_once_synced_a_state_from_a_site_clock_5_s_ahead_is_taken_in_master_time() -> None:
    clock, link, station = _station()
    # The site's echoes: answer the station's requests with a clock 5 s ahead.
    from teletwin.link.clock_sync import TimeResponder

    class Ahead:
        def now_s(self):
            return clock.now_s() + 5.0

    responder = TimeResponder(Ahead())
    for k in range(1000):
        if k % 10 == 0:
            link.site.send(_state(k // 10, clock.now_s() + 5.0))
        for rec in link.site.receive():
            msg = rec.message
            if getattr(msg, "name", "") == "time.request":
                link.site.send(responder.respond(msg, received_s=clock.now_s() + 5.0))
        clock.advance(0.001)
        station.tick()
    est = station.sync.estimate
    assert est is not None and est.offset_s == pytest.approx(5.0, abs=0.002)
    # Only the states that arrived before the first echo (0.02 s round trip) were refused.
    assert station.dropped["site_clock_ahead"] <= 2
    assert station.tau_s == pytest.approx(0.01, abs=0.002)  # not 5.01, not -4.99
    assert station.state_master_t_s == pytest.approx(clock.now_s() - 0.01, abs=0.011)
    # A command's lifetime covers τ + 2·bound + 0.5 s, and never less than configured (5 s).
    assert station.lifetime_s() == 5.0
    station.command_lifetime_s = 0.1
    assert station.lifetime_s() == pytest.approx(station.tau_s + 2 * est.error_bound_s + 0.5)
    cmd = station.command(station.twin.scene.robot.home_tcp_world(), np.pi / 2, gripper_m=0.05)
    assert cmd.expires_s - cmd.t_s == pytest.approx(station.lifetime_s())
    assert cmd.session_id == station.session_id


def test_the_session_id_is_checked() -> None:
    from teletwin.clock import SimClock
    from teletwin.link.delay import InProcessLink, LinkConfig
    from teletwin.master.haptics import SimulatedHandController
    from teletwin.master.station import MasterStation
    from teletwin.master.twin import Twin
    from teletwin.scene import load_scene

    clock = SimClock()
    link = InProcessLink.symmetric(clock, np.random.default_rng(0), LinkConfig())
    twin, device = Twin(load_scene("smoke-lever")), SimulatedHandController(clock, max_force_n=5.0)
    for bad in (-1, 2**63, 1.5, True):
        with pytest.raises(MasterError, match="session_id"):
            MasterStation(twin, link.master, clock, device, session_id=bad)
    a = MasterStation(twin, link.master, clock, device)
    b = MasterStation(twin, link.master, clock, device)
    assert a.session_id != b.session_id  # drawn at start: a restart gets a new one
