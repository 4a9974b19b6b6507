"""The phantom (predictive virtual) robot of Zhu §4 and the delayed measured "ghost".

With one-way delay τ, the site at t − τ executes the command sent at t − 2τ, and its
measured state x2(t − τ) reaches the master at t. The phantom is drawn at

    x(t) = x1(t) + (x2(t − τ) − x1(t − 2τ))                                  # Zhu eq. 7

the operator's current command plus the tracking error the site really had. Two details
beyond the paper:

- States arrive at their own rate, so between arrivals eq. 7 is evaluated with t − τ
  replaced by the stamp s of the newest measured state (x2 is paired with the command it
  answered, x1(s − τ̂)); it equals eq. 7 when s = t − τ. τ̂ is estimated from time stamps,
  the median over recent states of (arrival time − site stamp), never assumed; the round
  trip is estimated from the command time the site echoes.
- Optionally the site's tracking is modelled as a first-order lag (``site_lag_s`` = T):
  x1 is replaced by its lag-filtered version in both terms of eq. 7, so the phantom shows
  where the site will actually be rather than where it was told to go. T = 0 is eq. 7.

All times are seconds on the master's clock: commands, arrivals, and site stamps once
shifted by the clock-sync offset (:meth:`PhantomPredictor.record_state`; zero on the embedded
default, where both share one clock — see :mod:`teletwin.link.clock_sync`).
"""

from __future__ import annotations

import math
import statistics
from bisect import bisect_right
from collections import deque
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

from teletwin.errors import GeometryError, MasterError
from teletwin.geometry import SE3, SO3
from teletwin.link import SiteState

__all__ = ["PhantomEstimate", "PhantomPredictor"]

FloatArray = npt.NDArray[np.float64]
_Vec4 = tuple[float, float, float, float]


@dataclass(frozen=True)
class PhantomEstimate:
    """Phantom and ghost at master time ``t_s``.

    Attributes:
        t_s: master time of the estimate, seconds.
        position_m: (3,) phantom end-effector position, world, metres (Zhu eq. 7).
        gripper_m: phantom finger opening, metres.
        correction_m: (3,) x2(s) − x1(s − τ̂), world, metres (zero before the first state).
        ghost_position_m: (3,) newest measured position x2(s), or None before any state.
        ghost_gripper_m: newest measured opening, or None.
        ghost_t_s: site stamp s of the ghost, or None.
        tau_s: the one-way delay estimate used, or None before any state.
    """

    t_s: float
    position_m: FloatArray
    gripper_m: float
    correction_m: FloatArray
    ghost_position_m: FloatArray | None
    ghost_gripper_m: float | None
    ghost_t_s: float | None
    tau_s: float | None


class PhantomPredictor:
    """Keeps the operator's command history and the delayed measured state; predicts.

    Args:
        history_s: how much command history to keep, seconds (must exceed 2τ).
        tau_window: number of recent states the delay estimate is the median of.
        site_lag_s: first-order time constant T of the site's tracking model, seconds;
            0 is Zhu eq. 7 exactly.
        pairing: ``"delay"`` pairs x2(s) with x1(s − τ̂) (the paper); ``"echo"`` pairs it
            with the command time the site says it was executing, when the state has one.
    """

    def __init__(
        self,
        *,
        history_s: float = 30.0,
        tau_window: int = 101,
        site_lag_s: float = 0.0,
        pairing: Literal["delay", "echo"] = "delay",
    ) -> None:
        if not (math.isfinite(history_s) and history_s > 0.0):
            raise MasterError(f"PhantomPredictor: history_s={history_s!r} must be > 0")
        if tau_window < 1:
            raise MasterError(f"PhantomPredictor: tau_window={tau_window!r} must be >= 1")
        if not (math.isfinite(site_lag_s) and site_lag_s >= 0.0):
            raise MasterError(f"PhantomPredictor: site_lag_s={site_lag_s!r} must be >= 0")
        if pairing not in ("delay", "echo"):
            raise MasterError(f"PhantomPredictor: pairing={pairing!r}; valid: delay, echo")
        self.history_s = float(history_s)
        self.tau_window = int(tau_window)
        self.site_lag_s = float(site_lag_s)
        self.pairing: Literal["delay", "echo"] = pairing
        # Command history: times and model values (x, y, z, gripper), lag-filtered if T > 0.
        self._t: list[float] = []
        self._x: list[_Vec4] = []
        self._q: list[SO3] = []  # orientation per command (identity if not given)
        self._raw_last: _Vec4 | None = None  # last raw command, the lag model's input
        self._delays: deque[float] = deque(maxlen=tau_window)
        self._round_trips: deque[float] = deque(maxlen=tau_window)
        self._tau_s: float | None = None
        self._ghost: tuple[float, _Vec4, SO3, float | None] | None = None
        self._correction: _Vec4 = (0.0, 0.0, 0.0, 0.0)

    def fresh(self) -> PhantomPredictor:
        """A predictor with these settings and no history (a new session with the site)."""
        return PhantomPredictor(
            history_s=self.history_s,
            tau_window=self.tau_window,
            site_lag_s=self.site_lag_s,
            pairing=self.pairing,
        )

    # ----------------------------------------------------------------- inputs
    def record_command(
        self,
        t_s: float,
        position_m: npt.ArrayLike,
        gripper_m: float,
        wxyz: npt.ArrayLike | None = None,
    ) -> None:
        """Append the operator's command x1(t_s) (hand controller → twin and site).

        Raises:
            MasterError: if ``t_s`` is before the previous command or a value is not finite.
        """
        px, py, pz = _xyz(position_m)
        raw = (px, py, pz, float(gripper_m))
        q = _rotation(wxyz)
        if not all(math.isfinite(v) for v in raw):
            raise MasterError(f"record_command: non-finite command {raw} at t_s={t_s!r}")
        if self._t and t_s < self._t[-1]:
            raise MasterError(
                f"record_command: t_s={t_s!r} is before the previous command {self._t[-1]!r}"
            )
        if self._raw_last is None or self.site_lag_s == 0.0:
            model = raw
        else:
            model = self._lagged(self._x[-1], self._raw_last, t_s - self._t[-1])
        self._t.append(float(t_s))
        self._x.append(model)
        self._q.append(q)
        self._raw_last = raw
        self._trim()

    def record_state(
        self, state: SiteState, arrival_s: float, *, site_minus_master_s: float = 0.0
    ) -> None:
        """Take a measured site state that arrived at master time ``arrival_s``.

        Args:
            state: the state, stamped ``t_s`` on the site's clock.
            arrival_s: master time of its arrival.
            site_minus_master_s: the clock-sync offset site − master, seconds: the stamp
                becomes ``t_s − site_minus_master_s`` on the master's clock before eq. 7
                and the delay estimate use it (0 when both share one clock).
        """
        p = state.T_world_ee.translation()
        self.record_measurement(
            state.t_s - site_minus_master_s,
            arrival_s,
            (float(p[0]), float(p[1]), float(p[2])),
            state.gripper_opening_m,
            wxyz=state.T_world_ee.rotation().wxyz,
            executed_command_t_s=state.executed_command_t_s,
        )

    def record_measurement(
        self,
        site_t_s: float,
        arrival_s: float,
        position_m: npt.ArrayLike,
        gripper_m: float,
        *,
        wxyz: npt.ArrayLike | None = None,
        executed_command_t_s: float | None = None,
    ) -> None:
        """Take a measured state x2(site_t_s) that arrived at ``arrival_s``.

        A state older than the newest one updates the delay estimate but not the ghost.
        """
        delay = arrival_s - site_t_s
        if -1e-9 < delay < 0.0:
            delay = 0.0  # a stamp shifted by an offset taken from this very arrival (rounding)
        if not (math.isfinite(delay) and delay >= 0.0):
            raise MasterError(
                f"record_measurement: arrival_s={arrival_s!r} before site_t_s={site_t_s!r}"
            )
        self._delays.append(delay)
        self._tau_s = statistics.median(self._delays)
        if executed_command_t_s is not None:
            self._round_trips.append(arrival_s - executed_command_t_s)
        if self._ghost is not None and site_t_s < self._ghost[0]:
            return
        px, py, pz = _xyz(position_m)
        x2 = (px, py, pz, float(gripper_m))
        q2 = _rotation(wxyz)
        self._ghost = (float(site_t_s), x2, q2, executed_command_t_s)
        if self._t:
            x1 = self._history_at(self._pair_time())
            self._correction = (x2[0] - x1[0], x2[1] - x1[1], x2[2] - x1[2], x2[3] - x1[3])

    # ----------------------------------------------------------------- estimates
    @property
    def tau_s(self) -> float | None:
        """One-way delay estimate τ̂ (median of arrival − site stamp), or None."""
        return self._tau_s

    @property
    def round_trip_s(self) -> float | None:
        """Round-trip estimate (median of arrival − echoed command time), or None."""
        return statistics.median(self._round_trips) if self._round_trips else None

    def predict(self, t_s: float) -> PhantomEstimate:
        """Phantom and ghost at master time ``t_s`` (Zhu eq. 7).

        Raises:
            MasterError: before the first command.
        """
        if not self._t:
            raise MasterError("PhantomPredictor.predict: no command recorded yet")
        x1 = self._model_at(t_s)
        c = self._correction
        # Zhu eq. 7: x(t) = x1(t) + (x2(t − τ) − x1(t − 2τ))
        position = np.array((x1[0] + c[0], x1[1] + c[1], x1[2] + c[2]))
        correction = np.array(c[:3])
        ghost = self._ghost
        return PhantomEstimate(
            t_s=float(t_s),
            position_m=position,
            gripper_m=max(0.0, x1[3] + c[3]),
            correction_m=correction,
            ghost_position_m=None if ghost is None else np.array(ghost[1][:3]),
            ghost_gripper_m=None if ghost is None else ghost[1][3],
            ghost_t_s=None if ghost is None else ghost[0],
            tau_s=self._tau_s,
        )

    def predict_pose(self, t_s: float) -> tuple[SE3, SE3 | None]:
        """Phantom and ghost poses; orientation corrected like eq. 7 with the world-frame
        rotation error, R = (R2(s) R1(s − τ̂)⁻¹) R1(t)."""
        est = self.predict(t_s)
        q1_now = self._q[-1] if t_s >= self._t[-1] else self._q_at(t_s)
        ghost = self._ghost
        if ghost is None:
            return SE3.from_rotation_and_translation(q1_now, est.position_m), None
        q1_then = self._q_at(self._pair_time())
        err = ghost[2] @ q1_then.inverse()
        phantom = SE3.from_rotation_and_translation(err @ q1_now, est.position_m)
        ghost_pose = SE3.from_rotation_and_translation(ghost[2], ghost[1][:3])
        return phantom, ghost_pose

    # ----------------------------------------------------------------- internals
    def _pair_time(self) -> float:
        assert self._ghost is not None and self._tau_s is not None
        site_t, _, _, echo_t = self._ghost
        if self.pairing == "echo" and echo_t is not None:
            return echo_t
        return site_t - self._tau_s

    def _model_at(self, t_s: float) -> _Vec4:
        """x1(t) (or its lag model), extrapolating the lag past the newest command."""
        if t_s >= self._t[-1]:
            if self.site_lag_s == 0.0 or self._raw_last is None:
                return self._x[-1]
            return self._lagged(self._x[-1], self._raw_last, t_s - self._t[-1])
        return self._history_at(t_s)

    def _history_at(self, t_s: float) -> _Vec4:
        """Linear interpolation of the stored history, clamped at both ends."""
        t, x = self._t, self._x
        i = bisect_right(t, t_s)
        if i == 0:
            return x[0]
        if i == len(t):
            return x[-1]
        t0, t1 = t[i - 1], t[i]
        a, b = x[i - 1], x[i]
        w = (t_s - t0) / (t1 - t0) if t1 > t0 else 1.0
        return (
            a[0] + w * (b[0] - a[0]),
            a[1] + w * (b[1] - a[1]),
            a[2] + w * (b[2] - a[2]),
            a[3] + w * (b[3] - a[3]),
        )

    def _q_at(self, t_s: float) -> SO3:
        t, q = self._t, self._q
        i = bisect_right(t, t_s)
        if i == 0:
            return q[0]
        if i == len(t):
            return q[-1]
        w = (t_s - t[i - 1]) / (t[i] - t[i - 1]) if t[i] > t[i - 1] else 1.0
        # Normalised linear interpolation on the shorter arc (SO3 normalises its quaternion).
        a, b = q[i - 1].wxyz, q[i].wxyz
        sign = -1.0 if float(a @ b) < 0.0 else 1.0
        return SO3(a + w * (sign * b - a))

    def _lagged(self, y: _Vec4, u: _Vec4, dt_s: float) -> _Vec4:
        # Exact first-order lag T ẏ = u − y over dt with u held constant (zero-order hold).
        k = math.exp(-max(dt_s, 0.0) / self.site_lag_s)
        return (
            u[0] + (y[0] - u[0]) * k,
            u[1] + (y[1] - u[1]) * k,
            u[2] + (y[2] - u[2]) * k,
            u[3] + (y[3] - u[3]) * k,
        )

    def _trim(self) -> None:
        # Drop history older than history_s in chunks so appends stay amortised O(1).
        cut = bisect_right(self._t, self._t[-1] - self.history_s) - 1
        if cut > 1024:
            del self._t[:cut], self._x[:cut], self._q[:cut]


def _xyz(value: npt.ArrayLike) -> tuple[float, float, float]:
    a = value.tolist() if type(value) is np.ndarray else np.asarray(value, np.float64).tolist()
    if len(a) != 3 or isinstance(a[0], list):
        raise MasterError(f"phantom: a position must be a 3-vector, got {value!r}")
    return float(a[0]), float(a[1]), float(a[2])


def _rotation(wxyz: npt.ArrayLike | None) -> SO3:
    if wxyz is None:
        return SO3.identity()
    try:
        q = SO3(np.asarray(wxyz, dtype=np.float64))
    except (GeometryError, TypeError, ValueError) as exc:
        raise MasterError(
            f"phantom: orientation {wxyz!r} is not a valid quaternion: {exc}"
        ) from exc
    if q.batch_shape != ():
        raise MasterError(f"phantom: orientation must be one quaternion wxyz, got {wxyz!r}")
    return q
