"""Clock sync over the link: NTP-style request/echo, the offset and the one-way delay.

Master and site run on different machines whose clocks are not synchronised. The side that
estimates (the *requester*) sends a ``time.request`` stamped ``t0`` on its clock; the other
side (the *responder*) echoes it with ``t1`` (its clock when the request arrived) and ``t2``
(its clock when the echo leaves); the requester receives the echo at ``t3`` on its clock.
Then (RFC 5905 §8)

    θ = ((t1 − t0) + (t2 − t3)) / 2          responder clock − requester clock
    δ = (t3 − t0) − (t2 − t1)                 round trip, the responder's hold taken out

With up and down delays d↑, d↓ ≥ 0 this θ is the true offset plus (d↑ − d↓) / 2, so the true
offset always lies within ``θ ± δ/2`` whatever the asymmetry: the sample with the smallest
δ in a window of recent ones gives the estimate and its error bound (NTP's clock filter,
RFC 5905 §10). The one-way delay is reported as δ/2 of the recent samples — an assumption of
symmetric paths that timestamps alone cannot avoid: the split of δ between the two ways is
exactly the part of the offset they cannot see.

Changes are followed. The round trip is independent of the offset, so the delay is the
median over the last few samples (a step of τ from 0.1 s to 3 s shows after two samples).
An offset step (a site restarted on a fresh clock) makes new samples disagree with the
estimate: the interval ``θ ± δ/2`` of a genuine sample always holds the true offset, so a
sample whose interval misses the estimate's ``offset ± error_bound`` proves that something
changed. Once ``step_samples`` such samples in a row agree with each other, they replace the
window; fewer is treated as a spike and ignored, so one corrupt echo cannot move the
estimate. A step smaller than the new samples' δ/2 cannot be proven that way; it is followed
once the old samples have left the window (``window`` samples at most).

The estimate is always reported as **site − master** (``offset_s``), whichever side runs the
estimator (``role``): on the master, the responder is the site; on the site, it is the
master. Messages reuse :class:`~teletwin.link.messages.Event` (``time.request``,
``time.echo``, float fields in ``data``), so no codec change and no new message version were
needed, and a peer that does not know clock sync counts the request as an unknown one.

Pure functions do the maths; :class:`ClockSync` and :class:`TimeResponder` are thin
lifecycles over them. Times are passed in: no clock is read here except the responder's
injected one. Nothing on the receive path raises: a bad sample is rejected and counted.
"""

from __future__ import annotations

import math
import statistics
from collections import deque
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType
from typing import Literal

from teletwin.clock import Clock
from teletwin.errors import LinkError
from teletwin.link.messages import Event

__all__ = [
    "SAMPLE_REJECTS",
    "TIME_ECHO",
    "TIME_REQUEST",
    "ClockEstimate",
    "ClockSample",
    "ClockSync",
    "SampleReject",
    "TimeResponder",
    "check_sample",
    "newest_sent",
    "parse_time_echo",
    "select_sample",
    "time_echo",
    "time_request",
]

TIME_REQUEST = "time.request"
"""Event name of a request; ``data = {"t0_s": t0}``, requester clock."""
TIME_ECHO = "time.echo"
"""Event name of an echo; ``data = {"t0_s": t0, "t1_s": t1, "t2_s": t2}``, and a master's
``"session_id"`` (the site takes only its commander's)."""

SampleReject = Literal[
    "malformed", "unmatched", "non_finite", "receive_before_send", "negative_round_trip"
]
"""Why a sample was rejected: an echo without its fields (``malformed``), an echo of no
outstanding request (``unmatched``: never sent, answered before, or too old), a time that is
not finite, ``t3 < t0`` or ``t2 < t1`` (``receive_before_send``), or δ < 0."""

SAMPLE_REJECTS: tuple[SampleReject, ...] = (
    "malformed",
    "unmatched",
    "non_finite",
    "receive_before_send",
    "negative_round_trip",
)

_DRIFT_PPM = 15.0  # NTP's PHI: the frequency tolerance it assumes of a clock (RFC 5905 §7.2)
_TOLERANCE_S = 1e-9  # float rounding allowance in the consistency test


# --------------------------------------------------------------------------- samples
@dataclass(frozen=True)
class ClockSample:
    """One request/echo exchange, its four times.

    Attributes:
        t0_s: request sent, requester clock, seconds.
        t1_s: request received, responder clock.
        t2_s: echo sent, responder clock.
        t3_s: echo received, requester clock.
    """

    t0_s: float
    t1_s: float
    t2_s: float
    t3_s: float

    @property
    def offset_s(self) -> float:
        """θ = ((t1 − t0) + (t2 − t3)) / 2, responder − requester, seconds (RFC 5905 §8)."""
        return 0.5 * ((self.t1_s - self.t0_s) + (self.t2_s - self.t3_s))

    @property
    def round_trip_s(self) -> float:
        """δ = (t3 − t0) − (t2 − t1), seconds (RFC 5905 §8)."""
        return (self.t3_s - self.t0_s) - (self.t2_s - self.t1_s)


def check_sample(sample: ClockSample) -> SampleReject | None:
    """Why ``sample`` cannot be used, or None if it can."""
    times = (sample.t0_s, sample.t1_s, sample.t2_s, sample.t3_s)
    if not all(isinstance(t, int | float) and math.isfinite(t) for t in times):
        return "non_finite"
    if sample.t3_s < sample.t0_s or sample.t2_s < sample.t1_s:
        return "receive_before_send"
    if sample.round_trip_s < 0.0:
        return "negative_round_trip"
    return None


def select_sample(window: Iterable[ClockSample]) -> ClockSample:
    """The minimum-delay sample of a non-empty window, the newest among equals (NTP filter).

    Raises:
        LinkError: if the window is empty.
    """
    best: ClockSample | None = None
    for s in window:
        if best is None or s.round_trip_s <= best.round_trip_s:
            best = s
    if best is None:
        raise LinkError("select_sample: the window is empty; give at least one sample")
    return best


def newest_sent(kept: Sequence[ClockSample], sample: ClockSample, n: int) -> list[ClockSample]:
    """The ``n`` samples with the largest send time t0 among ``kept`` and ``sample``.

    The requester's clock is monotonic, so t0 orders the exchanges as they were sent.
    """
    return sorted([*kept, sample], key=lambda s: s.t0_s)[-n:]


def _bound_s(selected: ClockSample, newest_t3_s: float, drift_ppm: float) -> float:
    # Error of the selected sample's θ: δ/2 from the unknown split of δ, plus what the clocks
    # may have drifted apart since it was taken (RFC 5905 §10, dispersion grows by PHI·age).
    return 0.5 * selected.round_trip_s + drift_ppm * 1e-6 * (newest_t3_s - selected.t3_s)


def _agrees(sample: ClockSample, offset_s: float, bound_s: float) -> bool:
    tol = _TOLERANCE_S * (1.0 + abs(offset_s))
    return abs(sample.offset_s - offset_s) <= 0.5 * sample.round_trip_s + bound_s + tol


def _mutually_consistent(samples: Sequence[ClockSample]) -> bool:
    # The intervals θ ± δ/2 all contain the true offset (delays >= 0), so they must meet.
    lo = max(s.offset_s - 0.5 * s.round_trip_s for s in samples)
    hi = min(s.offset_s + 0.5 * s.round_trip_s for s in samples)
    return lo <= hi + _TOLERANCE_S * (1.0 + abs(lo))


# --------------------------------------------------------------------------- messages
def time_request(*, seq: int, t0_s: float) -> Event:
    """The request event sent at ``t0_s`` (requester clock)."""
    return Event(seq=seq, t_s=t0_s, name=TIME_REQUEST, data={"t0_s": float(t0_s)})


def time_echo(
    request: Event, *, seq: int, t1_s: float, t2_s: float, session_id: int | None = None
) -> Event:
    """The echo of ``request``, received at ``t1_s`` and sent at ``t2_s`` (responder clock).

    ``session_id``: the answering master's session, so that the site takes the echoes of
    the master it obeys only (``data["session_id"]``; omitted when None, as a site answers).

    Raises:
        LinkError: if ``request`` is not a ``time.request`` with a finite ``data["t0_s"]``,
            or ``t2_s < t1_s``.
    """
    if request.name != TIME_REQUEST:
        raise LinkError(f"time_echo: event {request.name!r} is not a {TIME_REQUEST!r}")
    t0 = _field(request, "t0_s")
    if not (math.isfinite(t1_s) and math.isfinite(t2_s) and t2_s >= t1_s):
        raise LinkError(f"time_echo: t1_s={t1_s!r}, t2_s={t2_s!r} must be finite, t2_s >= t1_s")
    data: dict[str, float | int] = {"t0_s": t0, "t1_s": float(t1_s), "t2_s": float(t2_s)}
    if session_id is not None:
        data["session_id"] = int(session_id)
    return Event(seq=seq, t_s=float(t2_s), name=TIME_ECHO, data=data)


def parse_time_echo(echo: Event) -> tuple[float, float, float]:
    """``(t0_s, t1_s, t2_s)`` of a ``time.echo`` event.

    Raises:
        LinkError: if it is not a ``time.echo`` or a field is missing or not a finite number.
    """
    if echo.name != TIME_ECHO:
        raise LinkError(f"parse_time_echo: event {echo.name!r} is not a {TIME_ECHO!r}")
    return _field(echo, "t0_s"), _field(echo, "t1_s"), _field(echo, "t2_s")


def _field(event: Event, name: str) -> float:
    v = event.data.get(name)
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise LinkError(f"{event.name} data[{name!r}]={v!r} must be a finite number of seconds")
    return float(v)


# --------------------------------------------------------------------------- estimate
@dataclass(frozen=True)
class ClockEstimate:
    """The clock-sync estimate after the newest sample (a snapshot).

    Attributes:
        offset_s: site clock − master clock, seconds (θ of the minimum-delay sample).
        error_bound_s: |offset_s − true offset| <= this, seconds: δ_min/2 plus the drift
            allowance since that sample; holds for any asymmetry of the two ways.
        round_trip_s: median δ of the last few samples, seconds.
        min_round_trip_s: δ of the sample the offset comes from, seconds.
        samples: samples accepted since construction.
        window: samples the offset was chosen from now.
        offset_steps: times the window was replaced because the offset stepped.
        rejected: rejected samples by reason (every reason present).
        updated_s: requester-clock time ``t3`` of the newest sample, seconds.
    """

    offset_s: float
    error_bound_s: float
    round_trip_s: float
    min_round_trip_s: float
    samples: int
    window: int
    offset_steps: int
    rejected: Mapping[SampleReject, int]
    updated_s: float

    @property
    def one_way_delay_s(self) -> float:
        """τ = δ/2 of the recent samples, seconds, assuming equal delays both ways."""
        return 0.5 * self.round_trip_s

    @property
    def master_minus_site_s(self) -> float:
        """Master clock − site clock (what :class:`~teletwin.link.guard.CommandGuard` takes)."""
        return -self.offset_s

    def master_to_site_s(self, t_s: float) -> float:
        """A master-clock time as the site's clock reads it at the same instant."""
        return t_s + self.offset_s

    def site_to_master_s(self, t_s: float) -> float:
        """A site-clock time as the master's clock reads it at the same instant."""
        return t_s - self.offset_s


class ClockSync:
    """The requester's side: sends ``time.request``, filters echoes into a :class:`ClockEstimate`.

    Args:
        role: the side this estimator runs on; the estimate is site − master either way.
        window: samples the minimum-delay filter chooses from (NTP keeps 8), >= 1.
        step_samples: consecutive samples disagreeing with the estimate (and agreeing with
            each other) that make an offset step, >= 1.
        delay_samples: the most recently *sent* samples (largest t0) whose median δ is the
            round trip, >= 1; by send time, so that an echo that spent long on the old
            path and arrives late does not mask the new one.
        max_outstanding: requests remembered for matching echoes (older ones are forgotten,
            their echoes counted ``unmatched``), >= 1.
        drift_ppm: frequency tolerance of the clocks, ppm >= 0, for the error bound.

    Raises:
        LinkError: if an argument is out of range.
    """

    def __init__(
        self,
        *,
        role: Literal["master", "site"] = "master",
        window: int = 8,
        step_samples: int = 3,
        delay_samples: int = 3,
        max_outstanding: int = 16,
        drift_ppm: float = _DRIFT_PPM,
    ) -> None:
        if role not in ("master", "site"):
            raise LinkError(f"ClockSync: role={role!r}; valid: master, site")
        for name, v in (
            ("window", window),
            ("step_samples", step_samples),
            ("delay_samples", delay_samples),
            ("max_outstanding", max_outstanding),
        ):
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise LinkError(f"ClockSync: {name}={v!r} must be an integer >= 1")
        if not (isinstance(drift_ppm, int | float) and math.isfinite(drift_ppm) and drift_ppm >= 0):
            raise LinkError(f"ClockSync: drift_ppm={drift_ppm!r} must be a finite number >= 0")
        self.role = role
        self.step_samples = step_samples
        self.drift_ppm = float(drift_ppm)
        # θ of a sample is responder − requester; the estimate is site − master.
        self._sign = 1.0 if role == "master" else -1.0
        self._window: deque[ClockSample] = deque(maxlen=window)
        self._suspects: deque[ClockSample] = deque(maxlen=step_samples)
        self.delay_samples = delay_samples
        self._recent: list[ClockSample] = []  # newest by t0, for the round trip
        self._outstanding: deque[float] = deque(maxlen=max_outstanding)
        self._rejected: dict[SampleReject, int] = dict.fromkeys(SAMPLE_REJECTS, 0)
        self._samples = 0
        self._steps = 0
        self._estimate: ClockEstimate | None = None

    # ----------------------------------------------------------------- exchange
    def request(self, *, seq: int, now_s: float) -> Event:
        """A ``time.request`` to send now (``now_s`` on this side's clock); remembered."""
        ev = time_request(seq=seq, t0_s=now_s)
        self._outstanding.append(float(ev.data["t0_s"]))
        return ev

    def take_echo(self, echo: Event, received_s: float) -> SampleReject | None:
        """Take a ``time.echo`` received at ``received_s`` (this side's clock); never raises.

        Returns:
            None if the sample was used, else why it was rejected (and counted).
        """
        if not isinstance(echo, Event):
            return self._reject("malformed")
        try:
            t0, t1, t2 = parse_time_echo(echo)
        except LinkError:
            return self._reject("malformed")
        if t0 not in self._outstanding:
            return self._reject("unmatched")
        self._outstanding.remove(t0)  # answered: a duplicate or replayed echo is unmatched
        return self.add_sample(ClockSample(t0, t1, t2, received_s))

    def add_sample(self, sample: ClockSample) -> SampleReject | None:
        """Filter one sample in (no request matching); never raises.

        Returns:
            None if used, else the reason it was rejected (and counted).
        """
        reason = check_sample(sample)
        if reason is not None:
            return self._reject(reason)
        self._samples += 1
        self._recent = newest_sent(self._recent, sample, self.delay_samples)
        est = self._estimate
        if est is None or _agrees(sample, self._sign * est.offset_s, est.error_bound_s):
            self._window.append(sample)
            self._suspects.clear()
        else:
            self._suspects.append(sample)
            while not _mutually_consistent(self._suspects):
                self._suspects.popleft()
            if len(self._suspects) >= self.step_samples:
                self._window.clear()
                self._window.extend(self._suspects)
                self._suspects.clear()
                self._steps += 1
        self._estimate = self._snapshot(sample.t3_s)
        return None

    # ----------------------------------------------------------------- results
    @property
    def estimate(self) -> ClockEstimate | None:
        """The newest estimate, or None before the first accepted sample."""
        return self._estimate

    @property
    def offset_s(self) -> float | None:
        """Site clock − master clock, seconds, or None before the first sample."""
        return None if self._estimate is None else self._estimate.offset_s

    @property
    def one_way_delay_s(self) -> float | None:
        """δ/2 of the recent samples (symmetric paths assumed), seconds, or None."""
        return None if self._estimate is None else self._estimate.one_way_delay_s

    @property
    def error_bound_s(self) -> float | None:
        """Bound on the offset's error, seconds, or None before the first sample."""
        return None if self._estimate is None else self._estimate.error_bound_s

    @property
    def samples(self) -> int:
        """Samples accepted so far."""
        return self._samples

    @property
    def rejected(self) -> dict[SampleReject, int]:
        """Rejected samples by reason (a copy)."""
        return dict(self._rejected)

    def master_minus_site_s(self, prior_s: float = 0.0) -> float:
        """Master − site clock, seconds; ``prior_s`` before the first sample.

        Pass the bound method as ``CommandGuard(master_offset_s=sync.master_minus_site_s)``.
        """
        return prior_s if self._estimate is None else self._estimate.master_minus_site_s

    # ----------------------------------------------------------------- internals
    def _reject(self, reason: SampleReject) -> SampleReject:
        self._rejected[reason] += 1
        return reason

    def _snapshot(self, newest_t3_s: float) -> ClockEstimate:
        best = select_sample(self._window)
        return ClockEstimate(
            offset_s=self._sign * best.offset_s,
            error_bound_s=_bound_s(best, max(newest_t3_s, best.t3_s), self.drift_ppm),
            round_trip_s=statistics.median(s.round_trip_s for s in self._recent),
            min_round_trip_s=best.round_trip_s,
            samples=self._samples,
            window=len(self._window),
            offset_steps=self._steps,
            rejected=MappingProxyType(dict(self._rejected)),
            updated_s=newest_t3_s,
        )


class TimeResponder:
    """The responder's side: echoes ``time.request`` events with its own clock.

    Args:
        clock: this side's clock, read for ``t2`` when the echo is built.

    Attributes:
        echoed: requests echoed.
        rejected: requests that could not be echoed (malformed, or ``received_s`` after
            the clock's now: a caller passing another clock's time), never raised.
    """

    def __init__(self, clock: Clock) -> None:
        self.clock = clock
        self.echoed = 0
        self.rejected = 0

    def respond(
        self, request: Event, received_s: float, *, session_id: int | None = None
    ) -> Event | None:
        """The echo of a request that arrived at ``received_s`` (this clock), or None.

        A master passes its ``session_id``: the site uses only its commander's echoes.
        """
        try:
            echo = time_echo(
                request,
                seq=self.echoed,
                t1_s=received_s,
                t2_s=self.clock.now_s(),
                session_id=session_id,
            )
        except LinkError:
            self.rejected += 1
            return None
        self.echoed += 1
        return echo
