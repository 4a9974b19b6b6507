import math

import numpy as np
import pytest

from teletwin.clock import SimClock
from teletwin.errors import MasterError
from teletwin.geometry import SE3, SO3
from teletwin.link.delay import InProcessLink, LinkConfig
from teletwin.link.guard import CommandGuard
from teletwin.link.messages import Command, SiteState
from teletwin.master.phantom import PhantomPredictor

DT_S = 1 / 128  # master and site step at 128 Hz: k·DT + τ is exact in binary floats


def operator(t_s):
    """A smooth operator trajectory, metres; ~30 mm/s peak speed."""
    return np.array(
        [0.4 + 0.1 * math.sin(0.3 * t_s), 0.05 * math.sin(0.6 * t_s), 0.2 + 0.03 * t_s / 20]
    )


def run(
    *,
    tau_s=3.0,
    jitter_s=0.0,
    lag_s=0.0,
    offset_m=(0.0, 0.0, 0.0),
    duration_s=20.0,
    predictor=None,
    rotation_offset=None,
):
    """Master and a simulated site over an in-process link; returns the phantom trace.

    The site tracks the newest valid command with a first-order lag ``lag_s`` (0 = perfect)
    and a constant offset, and publishes its state every step.
    """
    clock = SimClock()
    link = InProcessLink.symmetric(
        clock, np.random.default_rng(0), LinkConfig(delay_s=tau_s, jitter_s=jitter_s)
    )
    guard = CommandGuard(watchdog_s=1.0)
    phantom = predictor or PhantomPredictor()
    site_x = operator(0.0).copy()
    q_cmd = SO3.from_rpy_radians(0.0, 0.2, 0.1)
    q_site = q_cmd if rotation_offset is None else rotation_offset @ q_cmd
    out = []  # (t, phantom position, true site position at t, estimate)
    for k in range(int(duration_s / DT_S)):
        t = k * DT_S
        clock.set(t)
        # Master: command now, and read what has arrived.
        x1 = operator(t)
        phantom.record_command(t, x1, 0.05, wxyz=q_cmd.wxyz)
        link.master.send(
            Command(
                seq=k,
                t_s=t,
                expires_s=t + tau_s + 1.0,
                T_world_ee_target=SE3.from_rotation_and_translation(q_cmd, x1),
                gripper_target_m=0.05,
            )
        )
        for r in link.master.receive():
            assert isinstance(r.message, SiteState)
            phantom.record_state(r.message, r.arrival_s)
        # Site: accept commands, track, publish.
        for r in link.site.receive():
            assert isinstance(r.message, Command)
            guard.accept(r.message, t)
        target = guard.target(t)
        if target is not None and lag_s == 0.0:
            site_x = target.T_world_ee_target.translation().copy()  # ideal tracking
        measured = site_x + np.asarray(offset_m)
        link.site.send(
            SiteState(
                seq=k,
                t_s=t,
                q_rad=np.zeros(4),
                qd_rad_per_s=np.zeros(4),
                T_world_ee=SE3.from_rotation_and_translation(q_site, measured),
                gripper_opening_m=0.05,
                finger_force_n=np.zeros(2),
                wrist_wrench_n_nm=np.zeros(6),
                executed_command_seq=None if target is None else target.seq,
                executed_command_t_s=None if target is None else target.t_s,
            )
        )
        out.append((t, phantom.predict(t), measured.copy()))
        # A lagging site then tracks its target over the next step: the exact first-order
        # lag under a zero-order hold.
        if target is not None and lag_s > 0.0:
            goal = target.T_world_ee_target.translation()
            site_x = site_x + (1.0 - math.exp(-DT_S / lag_s)) * (goal - site_x)
    return out, phantom


def test_perfect_site_and_exact_delay_phantom_equals_the_command():
    trace, phantom = run()
    assert phantom.tau_s == pytest.approx(3.0, abs=1e-12)
    # From 2τ = 6 s on, the ghost is the answer to a real command; before that the site
    # held its start pose and the correction is the operator's motion since t = 0.
    for t, est, _ in trace:
        if t >= 6.0 + 2 * DT_S:
            # Exact delay, ideal tracking: x2(s) = x1(s − τ), so eq. 7 gives x1(t) to rounding.
            np.testing.assert_allclose(est.position_m, operator(t), rtol=0, atol=1e-12)
    assert trace[-1][1].ghost_position_m is not None


def test_constant_tracking_offset_is_carried_into_the_phantom():
    offset = np.array([0.005, -0.002, 0.01])
    trace, _ = run(offset_m=offset)
    t, est, _ = trace[-1]
    # Exact delay, ideal tracking plus an offset: the phantom carries it to rounding.
    np.testing.assert_allclose(est.position_m, operator(t) + offset, rtol=0, atol=1e-12)
    np.testing.assert_allclose(est.correction_m, offset, rtol=0, atol=1e-12)


def test_delay_is_estimated_from_time_stamps_under_jitter():
    _, phantom = run(tau_s=2.0, jitter_s=0.05)
    # Median of 101 samples of N(2.0, 0.05) truncated: within ~3 sd of the median's sd
    # (1.25 × 0.05 / sqrt(101) = 6 ms).
    assert phantom.tau_s == pytest.approx(2.0, abs=0.02)


def test_round_trip_is_estimated_from_the_echoed_command_time():
    _, phantom = run(tau_s=2.0, duration_s=8.0)
    # The site echoes the command it executes, which landed the step its state was sampled.
    assert phantom.round_trip_s == pytest.approx(4.0, abs=1e-12)


def prediction_error_rms(trace, tau_s, t_from_s):
    """RMS of phantom(t) − site position at t + τ (where the command of t is carried out)."""
    by_time = {round(t / DT_S): x for t, _, x in trace}
    errs = []
    for t, est, _ in trace:
        later = by_time.get(round((t + tau_s) / DT_S))
        if t >= t_from_s and later is not None:
            errs.append(np.linalg.norm(est.position_m - later))
    return float(np.sqrt(np.mean(np.square(errs))))


def test_lagging_site_phantom_error_and_the_lag_model():
    lag_s = 0.3
    plain, _ = run(lag_s=lag_s, duration_s=25.0)
    modelled, _ = run(lag_s=lag_s, duration_s=25.0, predictor=PhantomPredictor(site_lag_s=lag_s))
    e_plain = prediction_error_rms(plain, 3.0, 8.0)
    e_model = prediction_error_rms(modelled, 3.0, 8.0)
    # Eq. 7 alone leaves the change of the lag error T·v over 2τ = 6 s: with 30 mm/s
    # sinusoids at 0.3 and 0.6 rad/s, RMS |Δv| ≈ 53 mm/s, so T·|Δv| ≈ 16 mm at T = 0.3 s.
    # The lag model is the site's own law (exact first-order lag under a zero-order hold),
    # so with the right T the prediction is exact to rounding.
    assert 8e-3 < e_plain < 30e-3
    assert e_model < 1e-9


def test_echo_pairing_matches_delay_pairing_on_a_clean_link():
    a, _ = run(duration_s=12.0)
    b, _ = run(duration_s=12.0, predictor=PhantomPredictor(pairing="echo"))
    # On an exact delay the echoed command time is s − τ: both pair the same command.
    np.testing.assert_allclose(a[-1][1].position_m, b[-1][1].position_m, rtol=0, atol=1e-12)


def test_orientation_offset_is_carried_into_the_phantom_pose():
    offset = SO3.from_rpy_radians(0.05, 0.0, -0.03)
    _, phantom = run(duration_s=8.0, rotation_offset=offset)
    pose, ghost = phantom.predict_pose(8.0)
    assert ghost is not None
    expected = offset @ SO3.from_rpy_radians(0.0, 0.2, 0.1)
    # Same rotation up to sign of the quaternion.
    dot = abs(float(np.dot(pose.rotation().wxyz, expected.wxyz)))
    assert dot == pytest.approx(1.0, abs=1e-12)


def test_before_any_state_the_phantom_is_the_command():
    p = PhantomPredictor()
    p.record_command(0.0, [0.0, 0.0, 0.0], 0.02)
    p.record_command(1.0, [1.0, 0.0, 0.0], 0.04)
    est = p.predict(0.5)
    np.testing.assert_allclose(est.position_m, [0.5, 0.0, 0.0])  # linear interpolation
    assert est.gripper_m == pytest.approx(0.03)
    assert est.ghost_position_m is None and est.tau_s is None


def test_old_state_updates_delay_but_not_the_ghost():
    p = PhantomPredictor()
    p.record_command(0.0, [0.0, 0.0, 0.0], 0.0)
    p.record_measurement(5.0, 6.0, [1.0, 0.0, 0.0], 0.0)
    p.record_measurement(4.0, 7.0, [2.0, 0.0, 0.0], 0.0)  # overtaken on the link
    est = p.predict(7.0)
    assert est.ghost_t_s == 5.0
    assert p.tau_s == pytest.approx(2.0)  # median of 1 s and 3 s


def test_history_is_trimmed_but_still_covers_history_s():
    p = PhantomPredictor(history_s=5.0)
    for k in range(5000):
        p.record_command(k * 0.01, [k * 0.01, 0.0, 0.0], 0.0)
    assert len(p._t) < 5000  # trimmed
    assert p._t[0] <= 49.99 - 5.0  # yet still 5 s back
    np.testing.assert_allclose(p.predict(46.0).position_m[0], 46.0)


@pytest.mark.parametrize(
    "call",
    [
        lambda p: p.predict(0.0),
        lambda p: (p.record_command(1.0, [0, 0, 0], 0.0), p.record_command(0.5, [0, 0, 0], 0.0)),
        lambda p: p.record_command(0.0, [math.nan, 0, 0], 0.0),
        lambda p: p.record_measurement(2.0, 1.0, [0, 0, 0], 0.0),
        lambda p: p.record_command(0.0, [0, 0, 0], 0.0, wxyz=[0.0, 0.0, 0.0, 0.0]),
        lambda p: p.record_command(0.0, [0, 0, 0], 0.0, wxyz=[math.inf, 0.0, 0.0, 0.0]),
        lambda p: p.record_command(0.0, [0, 0, 0], 0.0, wxyz=[1.0, 0.0, 0.0]),
        lambda p: p.record_command(0.0, [0, 0, 0], 0.0, wxyz=np.eye(4)),
        lambda p: p.record_command(0.0, [0, 0, 0], 0.0, wxyz="up"),
    ],
)
def test_bad_input_raises_master_error(call):
    with pytest.raises(MasterError):
        call(PhantomPredictor())


def test_orientation_between_commands_is_interpolated_on_the_shorter_arc():
    p = PhantomPredictor()
    p.record_command(0.0, [0.0, 0.0, 0.0], 0.0, wxyz=SO3.identity().wxyz)
    # The same 0.4 rad about z, given as the negated quaternion: the arc is 0.4, not 2π − 0.4.
    p.record_command(1.0, [0.0, 0.0, 0.0], 0.0, wxyz=-SO3.from_z_radians(0.4).wxyz)
    pose, ghost = p.predict_pose(0.5)
    assert ghost is None
    # Normalised linear interpolation at the midpoint is exact: half the angle.
    np.testing.assert_allclose(pose.rotation().log(), [0.0, 0.0, 0.2], atol=1e-12)


def _state_at(t_s, p):
    return SiteState(
        seq=0, t_s=t_s, q_rad=np.zeros(4), qd_rad_per_s=np.zeros(4),
        T_world_ee=SE3.from_translation(p), gripper_opening_m=0.05,
        finger_force_n=np.zeros(2), wrist_wrench_n_nm=np.zeros(6),
    )  # fmt: skip


@pytest.mark.parametrize("site_minus_master_s", [5.0, -5.0])
def test_a_site_stamp_shifted_by_the_clock_offset_gives_the_same_phantom(site_minus_master_s):
    # Issue 11 item 4: the same measurement stamped on a site clock 5 s off, with the offset
    # given, yields the phantom and τ̂ of equal clocks.
    def phantom_after(stamp_s, offset_s):
        ph = PhantomPredictor()
        for k in range(300):
            ph.record_command(0.01 * k, operator(0.01 * k), 0.05)
        ph.record_state(_state_at(stamp_s, operator(1.0)), 2.1, site_minus_master_s=offset_s)
        return ph, ph.predict(3.0)

    ref_ph, ref = phantom_after(2.0, 0.0)
    ph, est = phantom_after(2.0 + site_minus_master_s, site_minus_master_s)
    assert ref_ph.tau_s == pytest.approx(0.1) and ph.tau_s == pytest.approx(0.1)
    np.testing.assert_allclose(est.position_m, ref.position_m, rtol=0, atol=1e-12)
    assert est.ghost_t_s == pytest.approx(2.0)  # the ghost's stamp on the master's clock
    # Without the offset the +5 s stamp is after its arrival: refused, not a wrong τ̂.
    if site_minus_master_s > 0:
        with pytest.raises(MasterError, match="before site_t_s"):
            PhantomPredictor().record_state(_state_at(7.0, operator(1.0)), 2.1)


def test_a_stamp_shifted_onto_its_own_arrival_is_a_zero_delay_not_an_error() -> None:
    # An observer takes an early-looking state as arriving at once: offset = t − arrival,
    # and t − offset can land one ulp after the arrival (issue 11, seen at the console).
    from teletwin.master.phantom import PhantomPredictor

    p = PhantomPredictor()
    t_site, arrival = 5.123456789012345, 0.3687219276663275
    offset = t_site - arrival
    assert t_site - offset > arrival  # the rounding this test is about
    p.record_measurement(t_site - offset, arrival, (0.0, 0.0, 0.5), 0.05)
    assert p.tau_s == 0.0
