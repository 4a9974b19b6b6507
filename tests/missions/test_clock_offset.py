"""Master and site on clocks that differ by ±5 s, over the in-process link (issue 11, item 4).

The site's clock reads ``site_clock_offset_s`` more than the master's (two machines never set
alike); both run clock sync at 2 Hz. All times are simulated: nothing here depends on the
speed of the machine.
"""

from dataclasses import replace

import numpy as np
import pytest

from teletwin.link.messages import Command
from teletwin.missions import Session, SessionConfig
from teletwin.scene import load_world

DT_S = 0.001


def _session(offset_s: float, *, delay_s: float = 0.1, sync_hz: float = 2.0) -> Session:
    cfg = SessionConfig(delay_s=delay_s, site_clock_offset_s=offset_s, clock_sync_rate_hz=sync_hz)
    return Session(load_world("smoke-lever"), seed=0, config=cfg)


def _target(s: Session, t_s: float) -> np.ndarray:
    # A 50 mm sway along y at 0.5 Hz around the home pose: free motion the phantom predicts.
    home = s.world.scene.robot.home_tcp_world()
    return home + np.array([0.0, 0.05 * np.sin(np.pi * t_s), 0.0])


def _drive(s: Session, duration_s: float, *, on_step=None) -> None:
    """The operator's hand at 100 Hz, the loops at 1 kHz, for ``duration_s`` of master time."""
    for k in range(round(duration_s / DT_S)):
        if on_step is not None:
            on_step(s)
        if k % 10 == 0:
            s.station.command(_target(s, s.now_s), np.pi / 2, gripper_m=0.05)
        s.step()


def _phantom_rms_mm(s: Session, t_from_s: float, t_to_s: float) -> float:
    """RMS of the phantom against the site's real TCP at t + τ̂ (where the command of master
    time t is carried out), over master times [t_from_s, t_to_s]; truth on the master clock."""
    lg, tr = s.station.log.arrays(), s.truth.arrays()
    sel = (lg["t_s"] >= t_from_s) & (lg["t_s"] <= t_to_s)
    t_at = lg["t_s"][sel] + lg["tau_s"][sel]
    assert t_at.max() <= tr["t_s"][-1]  # no truth extrapolated
    site_at = np.column_stack([np.interp(t_at, tr["t_s"], tr["tcp_m"][:, k]) for k in range(3)])
    err = np.linalg.norm(lg["phantom_m"][sel] - site_at, axis=1)
    return 1000.0 * float(np.sqrt(np.mean(err**2)))


@pytest.fixture(scope="module")
def equal_clocks() -> Session:
    s = _session(0.0, sync_hz=0.0)  # the embedded default: one clock, no clock sync
    _drive(s, 3.0)
    return s


@pytest.mark.parametrize("offset_s", [5.0, -5.0])
def test_without_clock_sync_every_command_is_dropped(offset_s: float) -> None:
    # The control: with the site's clock 5 s ahead every command has expired on arrival
    # (the site reads the master's clock as 5 s later); 5 s behind, every one is "future".
    s = _session(offset_s, sync_hz=0.0)
    _drive(s, 2.0)
    g = s.server.guard.stats()
    assert g.accepted == 0
    # 200 sent, the last 10 still on the 0.1 s way: all 190 that arrived were dropped.
    assert g.dropped["expired" if offset_s > 0 else "future"] == 190 == g.dropped_total
    assert s.server.guard.should_hold(s.site_clock.now_s())


@pytest.mark.parametrize("offset_s", [5.0, -5.0])
def test_after_clock_sync_commands_flow_and_the_phantom_is_as_with_equal_clocks(
    offset_s: float, equal_clocks: Session
) -> None:
    s = _session(offset_s)
    _drive(s, 3.0)
    # Both sides found the offset to within their bound (δ/2 = 0.1 s; here ~1e-6 s).
    for est in (s.station.sync.estimate, s.server.sync.estimate):
        assert est is not None and abs(est.offset_s - offset_s) <= est.error_bound_s
        assert est.offset_s == pytest.approx(offset_s, abs=1e-3)
    g = s.server.guard.stats()
    # Only what left before the site's first echo (0.2 s round trip) is dropped: the 11
    # commands of the first 0.11 s. Of 300 sent, 10 are still on the way; 279 accepted.
    assert g.dropped["expired" if offset_s > 0 else "future"] == 11
    assert g.accepted == 279 and g.dropped_total == 11
    assert not s.server.guard.should_hold(s.site_clock.now_s())
    # The phantom against the truth from 1.5 s to 2.85 s: 0.8605 mm with equal clocks and no
    # clock sync, 0.8596 mm (+5 s) and 0.8600 mm (−5 s) with it: the same to 2 µm. (The µm
    # left is the shown τ, δ/2 = 0.1005 s: each way gains up to one 1 ms poll.)
    ref = _phantom_rms_mm(equal_clocks, 1.5, 2.85)
    got = _phantom_rms_mm(s, 1.5, 2.85)
    assert ref == pytest.approx(0.8605, abs=0.001)
    assert got == pytest.approx(ref, abs=0.002)
    # The shown τ is the true 0.1 s (the offset taken out of the stamps).
    assert s.station.tau_s == pytest.approx(0.1, abs=0.002)
    assert s.station.dropped.get("site_clock_ahead", 0) <= 10  # only before the first echo


@pytest.mark.parametrize("offset_s", [5.0, -5.0])
def test_a_command_stamped_far_in_the_future_is_still_rejected(offset_s: float) -> None:
    s = _session(offset_s)
    _drive(s, 1.0)
    before = s.server.guard.stats()
    last = s.station.last_command
    assert last is not None
    # The master's own session and the next seq, stamped 2 s ahead of the master's clock
    # (the guard allows 0.5 s of lead): dropped, and the flow goes on.
    t_s = s.now_s + 2.0
    forged = Command(
        seq=last.seq + 1, t_s=t_s, expires_s=t_s + 5.0, T_world_ee_target=last.T_world_ee_target,
        gripper_target_m=0.05, session_id=s.station.session_id,
    )  # fmt: skip
    s.link.master.send(forged)
    _drive(s, 0.5)
    after = s.server.guard.stats()
    assert after.dropped["future"] - before.dropped["future"] == 1
    assert after.dropped_total - before.dropped_total == 1
    # The genuine commands still flow: 50 arrived in the 0.5 s, give or take the one whose
    # arrival falls on the window's edge.
    assert after.accepted - before.accepted >= 49


@pytest.mark.slow
def test_tau_rising_from_0_1_to_3_s_is_followed_and_the_phantom_stays_consistent() -> None:
    change_s, end_s = 3.0, 20.0
    s = _session(5.0, delay_s=0.1)
    ref = _session(0.0, delay_s=3.0)  # τ = 3 s from the start, equal clocks
    shown: list[tuple[float, float | None]] = []

    def switch(sess: Session) -> None:
        if abs(sess.now_s - change_s) < 0.5 * DT_S:
            for line in (sess.link.uplink, sess.link.downlink):
                line.config = replace(line.config, delay_s=3.0)
        if round(sess.now_s / DT_S) % 100 == 0:
            shown.append((sess.now_s, sess.station.tau_s))

    _drive(s, end_s, on_step=switch)
    _drive(ref, end_s)
    after = [(t, tau) for t, tau in shown if t > change_s]
    # The shown τ follows within τ_new + 1 s = 4 s of the change (states show the new delay
    # one way after it, the median of 101 states flips 0.5 s later; observed 3.6 s) ...
    followed_s = next(t for t, tau in after if tau is not None and tau >= 2.9)
    assert followed_s - change_s <= 4.0
    # ... and stays there.
    assert all(tau == pytest.approx(3.0, abs=0.01) for t, tau in after if t >= followed_s)
    # Commands issued before the master knew (lifetime delay + 2 = 2.1 s < 3 s) expire on
    # the way; once it knows, their lifetime covers 3 s + 2·bound + 0.5 s and they flow again.
    assert s.station.lifetime_s() >= 3.5
    assert not s.server.guard.should_hold(s.site_clock.now_s())
    # The phantom against the truth once the site tracks again (from ~10 s, seen at the
    # master 3 s later): 0.0241 mm at +5 s, as with τ = 3 s from the start and equal clocks
    # (0.0241 mm; 0.054 mm before the site stamped clock-sync samples with their arrival
    # instead of the tick that handled them).
    got, want = _phantom_rms_mm(s, 14.0, 16.5), _phantom_rms_mm(ref, 14.0, 16.5)
    assert want == pytest.approx(0.0241, abs=0.001)
    assert got == pytest.approx(want, abs=0.001)


def _rms_at_mm(s: Session, t_from_s: float, t_to_s: float, shift_s: float) -> float:
    """RMS of the phantom against the site's real TCP at t + ``shift_s``, mm."""
    lg, tr = s.station.log.arrays(), s.truth.arrays()
    sel = (lg["t_s"] >= t_from_s) & (lg["t_s"] <= t_to_s)
    t_at = lg["t_s"][sel] + shift_s
    site_at = np.column_stack([np.interp(t_at, tr["t_s"], tr["tcp_m"][:, k]) for k in range(3)])
    err = np.linalg.norm(lg["phantom_m"][sel] - site_at, axis=1)
    return 1000.0 * float(np.sqrt(np.mean(err**2)))


@pytest.mark.slow  # a whole session run
def test_with_unequal_ways_the_synced_phantom_pairs_each_state_with_its_command() -> None:
    # Commands take 0.1 s up, states 0.5 s down. The NTP offset is off by (0.1 − 0.5)/2 =
    # −0.2 s (no timestamp can see the split), and the stamps shifted by it give τ̂ = 0.3 s:
    # s − τ̂ is then exactly the issue time of the command the state answered, which eq. 7
    # needs. Unsynced (equal clocks, τ̂ = 0.5 s from stamps) it pairs 0.4 s too early.
    def run(offset_s: float, sync_hz: float) -> Session:
        s = _session(offset_s, delay_s=0.5, sync_hz=sync_hz)
        s.link.uplink.config = replace(s.link.uplink.config, delay_s=0.1)
        _drive(s, 4.0)
        return s

    unsynced = run(0.0, 0.0)
    for offset_s in (0.0, 5.0, -5.0):
        s = run(offset_s, 2.0)
        assert s.station.sync.offset_s == pytest.approx(offset_s - 0.2, abs=1e-3)
        assert s.station.phantom.tau_s == pytest.approx(0.3, abs=0.002)
        # Where the command of master time t is carried out: the site at t + 0.1 s.
        # Observed 1.85 mm for all three offsets, against 36.9 mm unsynced.
        assert _rms_at_mm(s, 2.0, 3.4, 0.1) < 2.0
    assert _rms_at_mm(unsynced, 2.0, 3.4, 0.1) > 30.0
