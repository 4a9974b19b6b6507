import math
import re
from typing import Literal

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from teletwin.clock import SimClock
from teletwin.errors import LinkError
from teletwin.geometry import SE3
from teletwin.link.clock_sync import (
    SAMPLE_REJECTS,
    ClockEstimate,
    ClockSample,
    ClockSync,
    TimeResponder,
    check_sample,
    parse_time_echo,
    select_sample,
    time_echo,
    time_request,
)
from teletwin.link.codec import decode, encode
from teletwin.link.delay import InProcessLink, LinkConfig
from teletwin.link.guard import CommandGuard
from teletwin.link.messages import Command, Event

DT_S = 0.001  # both loops poll every millisecond: each way gains up to one tick


class OffsetClock:
    """One machine's clock: true time plus an offset (a test may step it, as a restart)."""

    def __init__(self, world: SimClock, offset_s: float) -> None:
        self.world = world
        self.offset_s = offset_s

    def now_s(self) -> float:
        return self.world.now_s() + self.offset_s


class Run:
    """Master and site on their own clocks, joined by delay lines on true time.

    The requester (master or site, ``role``) sends a time.request every ``period_s`` and
    takes the echoes; the other side answers with a TimeResponder on its own clock. Each
    accepted sample is recorded with the true offset (site − master) at its arrival.
    """

    def __init__(
        self,
        *,
        site_offset_s: float,
        role: Literal["master", "site"] = "master",
        up: LinkConfig | None = None,
        down: LinkConfig | None = None,
        seed: int = 0,
        **sync: int,
    ) -> None:
        self.world = SimClock()
        self.master_clock = OffsetClock(self.world, 0.0)
        self.site_clock = OffsetClock(self.world, site_offset_s)
        self.link = InProcessLink(
            self.world,
            np.random.default_rng(seed),
            uplink=up or LinkConfig(delay_s=0.1),
            downlink=down or LinkConfig(delay_s=0.1),
        )
        self.sync = ClockSync(role=role, **sync)
        if role == "master":
            self.req = (self.link.master, self.master_clock)
            self.resp = (self.link.site, TimeResponder(self.site_clock))
        else:
            self.req = (self.link.site, self.site_clock)
            self.resp = (self.link.master, TimeResponder(self.master_clock))
        self.records: list[tuple[float, ClockEstimate, ClockSample]] = []  # true θ, est, sample
        self.other: list[Event] = []  # what the responder side received besides requests
        self._seq = 0
        self._next_request_s = 0.0

    @property
    def true_offset_s(self) -> float:
        return self.site_clock.offset_s - self.master_clock.offset_s

    def run(self, duration_s, *, period_s=0.25):
        end_s = self.world.now_s() + duration_s
        endpoint, clock = self.req
        r_endpoint, responder = self.resp
        while self.world.now_s() < end_s - 1e-12:
            self.world.advance(DT_S)
            for rec in r_endpoint.receive():
                ev = rec.message
                if isinstance(ev, Event) and ev.name == "time.request":
                    echo = responder.respond(ev, received_s=responder.clock.now_s())
                    assert echo is not None
                    r_endpoint.send(echo)
                elif isinstance(ev, Event):
                    self.other.append(ev)
            for rec in endpoint.receive():
                assert isinstance(rec.message, Event)
                t3_s = clock.now_s()
                if self.sync.take_echo(rec.message, t3_s) is None:
                    assert self.sync.estimate is not None
                    sample = ClockSample(*parse_time_echo(rec.message), t3_s)
                    self.records.append((self.true_offset_s, self.sync.estimate, sample))
            if self.world.now_s() >= self._next_request_s - 1e-12:
                endpoint.send(self.sync.request(seq=self._seq, now_s=clock.now_s()))
                self._seq += 1
                self._next_request_s += period_s
        return self


def errors(records):
    return [(abs(est.offset_s - true), est.error_bound_s) for true, est, _ in records]


def sent_after(records, t_s):
    """Estimates after the samples whose request left at or after ``t_s``."""
    return [est for _, est, sample in records if sample.t0_s >= t_s]


# ------------------------------------------------------------------ the equations
def test_one_exchange_gives_rfc5905_offset_and_round_trip():
    # True offset site − master 5 s; up 0.3 s, the site holds 0.05 s, down 0.1 s.
    # t1 = 10 + 5 + 0.3, t2 = t1 + 0.05, t3 = (t2 − 5) + 0.1 = 10.45.
    s = ClockSample(t0_s=10.0, t1_s=15.3, t2_s=15.35, t3_s=10.45)
    assert s.round_trip_s == pytest.approx(0.4, abs=1e-12)  # 0.3 + 0.1, hold removed
    # θ = 5 + (0.3 − 0.1)/2: the asymmetry shows as half its difference, within δ/2.
    assert s.offset_s == pytest.approx(5.1, abs=1e-12)
    sync = ClockSync()
    assert sync.add_sample(s) is None
    est = sync.estimate
    assert est is not None
    assert est.offset_s == pytest.approx(5.1, abs=1e-12)
    assert est.error_bound_s == pytest.approx(0.2, abs=1e-12)
    assert est.one_way_delay_s == pytest.approx(0.2, abs=1e-12)
    assert est.master_to_site_s(100.0) == pytest.approx(105.1)
    assert est.site_to_master_s(est.master_to_site_s(123.4)) == pytest.approx(123.4)
    assert est.master_minus_site_s == pytest.approx(-5.1)
    assert sync.samples == 1 and sync.offset_s == est.offset_s


def test_the_site_role_reports_the_same_site_minus_master_offset():
    # On the site the requester is the site: θ = master − site = −5, reported as +5.
    sync = ClockSync(role="site")
    sync.add_sample(ClockSample(t0_s=15.0, t1_s=10.1, t2_s=10.1, t3_s=15.2))
    assert sync.offset_s == pytest.approx(5.0, abs=1e-12)
    assert sync.master_minus_site_s() == pytest.approx(-5.0, abs=1e-12)


def test_select_sample_takes_the_minimum_round_trip():
    window = [
        ClockSample(0.0, 5.3, 5.3, 0.4),  # δ 0.4
        ClockSample(1.0, 6.05, 6.05, 1.1),  # δ 0.1, θ 5.0
        ClockSample(2.0, 7.5, 7.5, 2.8),  # δ 0.8
    ]
    assert select_sample(window) is window[1]


@given(
    t0_s=st.floats(0.0, 1e6),
    offset_s=st.floats(-1e5, 1e5),
    delay_s=st.floats(1e-3, 10.0),  # a message takes some time: t3 > t0 after rounding
    hold_s=st.floats(0.0, 1.0),
)
def test_symmetric_delays_give_the_true_offset_within_rounding(t0_s, offset_s, delay_s, hold_s):
    t1 = t0_s + offset_s + delay_s
    t2 = t1 + hold_s
    t3 = t2 - offset_s + delay_s
    scale = max(abs(t0_s), abs(t1), abs(t2), abs(t3), 1.0)
    sync = ClockSync()
    assert sync.add_sample(ClockSample(t0_s, t1, t2, t3)) is None
    assert sync.offset_s is not None and sync.one_way_delay_s is not None
    # Each time carries rounding of a few ulps of the largest one; θ combines four of them.
    assert sync.offset_s == pytest.approx(offset_s, abs=8 * math.ulp(scale))
    assert sync.one_way_delay_s == pytest.approx(delay_s, abs=8 * math.ulp(scale))


@given(
    offset_s=st.floats(-100.0, 100.0),
    up_s=st.floats(0.0, 5.0),
    down_s=st.floats(0.0, 5.0),
)
def test_any_asymmetry_stays_within_half_the_round_trip(offset_s, up_s, down_s):
    t0 = 1000.0
    t1 = t0 + offset_s + up_s
    t3 = t1 - offset_s + down_s
    s = ClockSample(t0, t1, t1, t3)
    assert abs(s.offset_s - offset_s) <= 0.5 * s.round_trip_s + 1e-9
    assert s.offset_s - offset_s == pytest.approx(0.5 * (up_s - down_s), abs=1e-9)


# ------------------------------------------------------------------ over delay lines
@pytest.mark.parametrize("role", ["master", "site"])
@pytest.mark.parametrize("site_offset_s", [5.0, -5.0])
def test_a_five_second_offset_is_recovered_within_the_error_bound(site_offset_s, role):
    cfg = LinkConfig(delay_s=0.1, jitter_s=0.01)
    run = Run(site_offset_s=site_offset_s, role=role, up=cfg, down=cfg).run(5.0)
    assert len(run.records) >= 15  # 20 requests in 5 s, the last few still in flight
    for err, bound in errors(run.records):
        assert err <= bound
    est = run.sync.estimate
    assert est is not None
    # δ_min/2 of 8 samples of τ = 0.1 s ± 10 ms each way (plus up to a 1 ms tick each way).
    assert est.error_bound_s < 0.1
    assert abs(est.offset_s - site_offset_s) < 0.01  # the jitter of the best sample
    assert est.one_way_delay_s == pytest.approx(0.1, abs=0.02)
    assert est.offset_steps == 0
    assert sum(run.sync.rejected.values()) == 0


def test_a_tau_step_from_0_1_to_3_s_and_back_is_followed_within_two_samples():
    # Master clock = true time here, so request times t0 compare with the step time.
    run = Run(site_offset_s=5.0).run(10.25, period_s=0.5)
    assert run.sync.one_way_delay_s == pytest.approx(0.1, abs=2 * DT_S)
    step_up_s = run.world.now_s()
    run.link.uplink.config = run.link.downlink.config = LinkConfig(delay_s=3.0)
    run.run(20.0, period_s=0.5)
    slow = sent_after(run.records, step_up_s)
    assert len(slow) >= 25
    # The first sample on 3 s paths still has older round trips in the median of 3; from
    # the second one on, τ̂ = 3 s (each way up to one 1 ms poll tick late).
    for est in slow[1:]:
        assert est.one_way_delay_s == pytest.approx(3.0, abs=2 * DT_S)
    step_down_s = run.world.now_s()
    run.link.uplink.config = run.link.downlink.config = LinkConfig(delay_s=0.1)
    run.run(10.0, period_s=0.5)
    fast = sent_after(run.records, step_down_s)
    assert len(fast) >= 15
    for est in fast[1:]:
        assert est.one_way_delay_s == pytest.approx(0.1, abs=2 * DT_S)
    # A shorter round trip is a better sample at once: the bound is back to ~τ at the first.
    assert fast[0].error_bound_s == pytest.approx(0.1, abs=2 * DT_S)
    # Through all of it the offset stayed right: the delay changed, not the clocks.
    for err, bound in errors(run.records):
        assert err <= bound
    est = run.sync.estimate
    assert est is not None and est.offset_steps == 0
    assert abs(est.offset_s - 5.0) < DT_S


@pytest.mark.parametrize("new_offset_s", [-2.0, 12.0])
def test_an_offset_step_is_followed_after_three_samples_and_not_before(new_offset_s):
    # The site restarts on a fresh clock between two exchanges (requests at 10.0 and 10.5,
    # τ = 0.1 s: none in flight at 10.25).
    run = Run(site_offset_s=5.0).run(10.25, period_s=0.5)
    step_s = run.world.now_s()
    run.site_clock.offset_s = new_offset_s
    run.run(5.0, period_s=0.5)
    after = sent_after(run.records, step_s)
    assert len(after) >= 8
    # One or two disagreeing samples are a spike: the estimate holds (step_samples = 3) ...
    for est in after[:2]:
        assert abs(est.offset_s - 5.0) < DT_S and est.offset_steps == 0
    # ... the third makes it a step, and from then on the new offset is within the bound.
    for est in after[2:]:
        assert abs(est.offset_s - new_offset_s) <= est.error_bound_s
        assert est.error_bound_s < 0.1 + DT_S
        assert est.offset_steps == 1
        assert est.window <= 8


def test_a_step_too_small_to_prove_is_followed_once_the_window_has_turned_over():
    # 50 ms, within δ/2 = 0.1 s of every sample: no sample proves it (each interval still
    # holds the old estimate), so it is no "step"; the count-based window lets the old
    # samples out, and after 8 new ones the estimate is the new offset within its bound.
    run = Run(site_offset_s=5.0).run(10.25, period_s=0.5)
    step_s = run.world.now_s()
    run.site_clock.offset_s = 5.05
    run.run(6.0, period_s=0.5)
    after = sent_after(run.records, step_s)
    assert len(after) >= 10
    for est in after[7:]:
        assert abs(est.offset_s - 5.05) <= est.error_bound_s
        assert est.offset_steps == 0


def test_asymmetric_delays_bias_the_offset_by_half_their_difference_within_the_bound():
    run = Run(site_offset_s=5.0, up=LinkConfig(delay_s=0.3), down=LinkConfig(delay_s=0.1)).run(5.0)
    est = run.sync.estimate
    assert est is not None
    # θ̂ − θ = (d↑ − d↓)/2 = 0.1 s, invisible to timestamps; the bound δ/2 = 0.2 s covers it.
    assert est.offset_s - 5.0 == pytest.approx(0.1, abs=DT_S)
    assert est.error_bound_s == pytest.approx(0.2, abs=DT_S)
    # The one-way delay reported is the mean of the two ways, 0.2 s, not either of them.
    assert est.one_way_delay_s == pytest.approx(0.2, abs=DT_S)
    for err, bound in errors(run.records):
        assert err <= bound


def test_jitter_the_minimum_delay_sample_is_chosen_and_the_bound_holds():
    cfg = LinkConfig(delay_s=0.2, jitter_s=0.05)
    run = Run(site_offset_s=-5.0, up=cfg, down=cfg, seed=3).run(60.0)
    assert len(run.records) >= 200
    for err, bound in errors(run.records):
        assert err <= bound
    # The filter takes the smallest δ of the last 8 samples (no step happened, so the
    # window is just the last 8), and its bound beats that of single samples (δ/2 each).
    ests = [est for _, est, _ in run.records]
    samples = [sample for _, _, sample in run.records]
    for k in range(8, len(ests)):
        assert ests[k].min_round_trip_s == min(s.round_trip_s for s in samples[k - 7 : k + 1])
    single_bound_s = np.median([0.5 * s.round_trip_s for s in samples])
    assert single_bound_s == pytest.approx(0.2, abs=0.01)  # τ = 0.2 s each way
    assert np.median([e.error_bound_s for e in ests]) < single_bound_s - 0.03
    # And the chosen offsets scatter less than the jitter of one way (σ 50 ms).
    offsets = np.array([e.offset_s for e in ests[8:]])
    assert np.std(offsets + 5.0) < 0.05
    assert run.sync.estimate is not None and run.sync.estimate.offset_steps == 0


# ------------------------------------------------------------------ garbage in
def test_garbage_samples_are_rejected_counted_and_change_nothing():
    sync = ClockSync()
    assert sync.add_sample(ClockSample(0.0, 5.1, 5.1, 0.2)) is None
    before = sync.estimate
    garbage = {
        "non_finite": [
            ClockSample(math.nan, 5.1, 5.1, 0.2),
            ClockSample(0.0, math.inf, 5.1, 0.2),
            ClockSample(0.0, 5.1, 5.1, -math.inf),
        ],
        "receive_before_send": [
            ClockSample(1.0, 6.1, 6.1, 0.9),  # t3 < t0
            ClockSample(1.0, 6.1, 6.0, 1.2),  # t2 < t1
        ],
        "negative_round_trip": [ClockSample(1.0, 6.0, 7.0, 1.5)],  # held 1 s, back in 0.5
    }
    for reason, samples in garbage.items():
        for s in samples:
            assert check_sample(s) == reason
            assert sync.add_sample(s) == reason
    assert sync.rejected == {
        "malformed": 0,
        "unmatched": 0,
        "non_finite": 3,
        "receive_before_send": 2,
        "negative_round_trip": 1,
    }
    assert set(sync.rejected) == set(SAMPLE_REJECTS)
    assert sync.samples == 1
    assert sync.estimate is before  # untouched: no new snapshot


def test_bad_echoes_are_counted_never_raised():
    sync = ClockSync()
    req = sync.request(seq=0, now_s=1.0)
    echo = time_echo(req, seq=0, t1_s=6.1, t2_s=6.1)
    bad = [
        Event(seq=1, t_s=6.1, name="time.echo", data={"t0_s": 1.0, "t1_s": 6.1}),  # no t2
        Event(seq=2, t_s=6.1, name="time.echo", data={"t0_s": 1.0, "t1_s": "6.1", "t2_s": 6.1}),
        Event(seq=3, t_s=6.1, name="time.echo", data={"t0_s": 1.0, "t1_s": True, "t2_s": 6.1}),
        Event(seq=4, t_s=6.1, name="lever.down", data={}),
    ]
    for ev in bad:
        assert sync.take_echo(ev, received_s=1.2) == "malformed"
    assert sync.take_echo(command(0, 1.0), received_s=1.2) == "malformed"  # type: ignore[arg-type]
    never_sent = time_echo(time_request(seq=9, t0_s=0.5), seq=5, t1_s=5.6, t2_s=5.6)
    assert sync.take_echo(never_sent, received_s=1.2) == "unmatched"
    assert sync.take_echo(echo, received_s=math.nan) == "non_finite"  # consumes the request
    assert sync.take_echo(echo, received_s=1.2) == "unmatched"  # a replay of an answered one
    req2 = sync.request(seq=1, now_s=2.0)
    assert sync.take_echo(time_echo(req2, seq=6, t1_s=7.1, t2_s=7.1), received_s=2.2) is None
    assert sync.rejected["malformed"] == 5 and sync.rejected["unmatched"] == 2
    assert sync.rejected["non_finite"] == 1
    assert sync.samples == 1 and sync.offset_s == pytest.approx(5.0)


def test_only_max_outstanding_requests_are_remembered():
    sync = ClockSync(max_outstanding=2)
    reqs = [sync.request(seq=i, now_s=float(i)) for i in range(3)]
    oldest = time_echo(reqs[0], seq=0, t1_s=5.1, t2_s=5.1)
    assert sync.take_echo(oldest, received_s=3.0) == "unmatched"  # forgotten
    newest = time_echo(reqs[2], seq=1, t1_s=7.1, t2_s=7.1)
    assert sync.take_echo(newest, received_s=2.2) is None


def test_one_corrupt_echo_with_a_tiny_round_trip_does_not_move_the_estimate():
    sync = ClockSync()
    for k in range(8):
        t0 = float(k)
        assert sync.add_sample(ClockSample(t0, t0 + 5.1, t0 + 5.1, t0 + 0.2)) is None
    # A forged sample claiming +100 s with δ = 0 would win a plain minimum-delay filter.
    assert sync.add_sample(ClockSample(8.0, 108.0, 108.0, 8.0)) is None
    # Bound: δ/2 = 0.1 s of the best sample plus 15 ppm drift over the <= 8 s since it.
    assert sync.offset_s == pytest.approx(5.0)
    assert sync.error_bound_s is not None
    assert 0.1 <= sync.error_bound_s <= 0.1 + 15e-6 * 8.0 + 1e-12
    assert sync.add_sample(ClockSample(9.0, 14.1, 14.1, 9.2)) is None  # back to normal
    est = sync.estimate
    assert est is not None and est.offset_s == pytest.approx(5.0) and est.offset_steps == 0


def test_a_forged_first_sample_is_replaced_after_three_genuine_ones():
    sync = ClockSync()
    assert sync.add_sample(ClockSample(0.0, 100.0, 100.0, 0.0)) is None  # +100 s, δ = 0
    for k in range(1, 4):
        t0 = float(k)
        assert sync.add_sample(ClockSample(t0, t0 + 5.1, t0 + 5.1, t0 + 0.2)) is None
        est = sync.estimate
        assert est is not None
        assert est.offset_s == pytest.approx(100.0 if k < 3 else 5.0)
    final = sync.estimate
    assert final is not None and final.offset_steps == 1 and final.window == 3


# ------------------------------------------------------------------ messages, responder
def test_request_and_echo_are_events_that_cross_the_codec_exactly():
    req = time_request(seq=3, t0_s=1234.000001)
    got = decode(encode(req))
    assert isinstance(got, Event) and got.name == "time.request"
    assert got.data["t0_s"] == 1234.000001
    echo = time_echo(got, seq=4, t1_s=1239.1, t2_s=1239.125)
    back = decode(encode(echo))
    assert isinstance(back, Event)
    assert parse_time_echo(back) == (1234.000001, 1239.1, 1239.125)
    assert back.t_s == 1239.125  # an echo is stamped when it leaves


def test_time_echo_refuses_what_is_not_a_request():
    with pytest.raises(LinkError, match=re.escape("is not a 'time.request'")):
        time_echo(Event(seq=0, t_s=0.0, name="request.rgbd"), seq=0, t1_s=1.0, t2_s=1.0)
    with pytest.raises(LinkError, match=r"data\['t0_s'\]=None must be a finite number"):
        time_echo(Event(seq=0, t_s=0.0, name="time.request"), seq=0, t1_s=1.0, t2_s=1.0)
    with pytest.raises(LinkError, match="t2_s >= t1_s"):
        time_echo(time_request(seq=0, t0_s=0.0), seq=0, t1_s=2.0, t2_s=1.0)


def test_the_responder_stamps_receive_and_send_on_its_clock_and_never_raises():
    clock = SimClock(100.0)
    responder = TimeResponder(clock)
    req = time_request(seq=0, t0_s=3.0)
    clock.advance(0.004)  # the site handled it 4 ms after it arrived at 100.0
    echo = responder.respond(req, received_s=100.0)
    assert echo is not None
    assert parse_time_echo(echo) == (3.0, 100.0, 100.004)
    assert responder.respond(Event(seq=1, t_s=3.0, name="time.request"), 100.0) is None
    assert responder.respond(req, received_s=200.0) is None  # another clock's time
    assert responder.respond(req, received_s=math.nan) is None
    assert (responder.echoed, responder.rejected) == (1, 3)


def test_a_masters_echo_names_its_session_and_crosses_the_codec():
    # The site takes only its commander's echoes (missions.site_server); a site's echo has
    # no session.
    responder = TimeResponder(SimClock(10.0))
    req = time_request(seq=0, t0_s=3.0)
    echo = responder.respond(req, received_s=10.0, session_id=2**63 - 1)
    assert echo is not None
    back = decode(encode(echo))
    assert isinstance(back, Event) and back.data["session_id"] == 2**63 - 1
    assert parse_time_echo(back) == (3.0, 10.0, 10.0)
    plain = responder.respond(req, received_s=10.0)
    assert plain is not None and "session_id" not in plain.data


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"role": "operator"}, "role='operator'; valid: master, site"),
        ({"window": 0}, "window=0 must be an integer >= 1"),
        ({"step_samples": 1.5}, "step_samples=1.5 must be an integer >= 1"),
        ({"drift_ppm": -1.0}, "drift_ppm=-1.0 must be a finite number >= 0"),
    ],
)
def test_bad_settings_are_refused_with_the_name_and_what_is_valid(kwargs, message):
    with pytest.raises(LinkError, match=re.escape(message)):
        ClockSync(**kwargs)


def test_the_bound_grows_with_the_age_of_the_chosen_sample():
    sync = ClockSync(drift_ppm=15.0)
    sync.add_sample(ClockSample(0.0, 5.05, 5.05, 0.1))  # δ 0.1
    sync.add_sample(ClockSample(1000.0, 1005.5, 1005.5, 1001.0))  # δ 1.0, 1000 s later
    # Still the old sample (smaller δ), plus 15 ppm of the 1000.9 s since it was taken.
    assert sync.error_bound_s == pytest.approx(0.05 + 15e-6 * 1000.9)


# ------------------------------------------------------------------ the site's guard
def command(seq, t_s, lifetime_s=1.0):
    return Command(
        seq=seq,
        t_s=t_s,
        expires_s=t_s + lifetime_s,
        T_world_ee_target=SE3.from_translation([0.3, 0.0, 0.2]),
        gripper_target_m=0.02,
    )


@pytest.mark.parametrize(("site_offset_s", "unsynced_drop"), [(5.0, "expired"), (-5.0, "future")])
def test_the_guard_fed_by_the_site_estimate_accepts_commands_across_a_clock_offset(
    site_offset_s, unsynced_drop
):
    # The site estimates the master's clock itself (it is the requester, the master echoes),
    # and its guard reads master − site from it. A guard that assumes equal clocks drops
    # everything: commands look 5.1 s old (expired) or 4.9 s ahead (future, lead 0.5 s).
    world = SimClock()
    master, site = OffsetClock(world, 0.0), OffsetClock(world, site_offset_s)
    link = InProcessLink.symmetric(
        world,
        np.random.default_rng(1),
        LinkConfig(delay_s=0.1, jitter_s=0.005, allow_reorder=False),
    )
    sync = ClockSync(role="site")
    responder = TimeResponder(master)
    guard = CommandGuard(watchdog_s=0.5, master_offset_s=sync.master_minus_site_s)
    unsynced = CommandGuard(watchdog_s=0.5)
    synced_verdicts, unsynced_verdicts = [], []
    cmd_seq = req_seq = 0
    for k in range(int(10.0 / DT_S)):
        world.advance(DT_S)
        for rec in link.master.receive():  # master: echo time requests
            assert isinstance(rec.message, Event)
            echo = responder.respond(rec.message, received_s=master.now_s())
            assert echo is not None
            link.master.send(echo)
        if k % 10 == 0:  # master: a command every 10 ms, valid for 1 s, on its clock
            link.master.send(command(cmd_seq, master.now_s()))
            cmd_seq += 1
        for rec in link.site.receive():  # site: echoes to the estimate, commands guarded
            msg = rec.message
            if isinstance(msg, Event):
                assert sync.take_echo(msg, received_s=site.now_s()) is None
            elif isinstance(msg, Command) and sync.estimate is not None:
                synced_verdicts.append(guard.accept(msg, site.now_s()))
                unsynced_verdicts.append(unsynced.accept(msg, site.now_s()))
        if k % 250 == 0:
            link.site.send(sync.request(seq=req_seq, now_s=site.now_s()))
            req_seq += 1
    est = sync.estimate
    assert est is not None and abs(est.offset_s - site_offset_s) <= est.error_bound_s
    assert len(synced_verdicts) >= 950  # 1000 commands; the first ~0.2 s come before sync
    assert set(synced_verdicts) == {None}
    assert set(unsynced_verdicts) == {unsynced_drop}
    # The estimate opens no door: a command stamped 10 s ahead of the master is still
    # "future", and one that expired on the way (lifetime 50 ms < τ 100 ms) "expired".
    now_s = site.now_s()
    assert guard.accept(command(cmd_seq, master.now_s() + 10.0), now_s) == "future"
    assert guard.accept(command(cmd_seq + 1, master.now_s() - 0.1, 0.05), now_s) == "expired"
    assert guard.accept(command(cmd_seq + 2, master.now_s() - 0.1), now_s) is None
