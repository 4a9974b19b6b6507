"""Pacing a simulated session to the wall clock: never faster, and say when it falls behind.

The embedded session runs about three times faster than real time; in the console a person
works it, so the simulation may only advance as far as wall time has progressed. When the
machine cannot keep up, the pacer does not try to catch up without bound (that would freeze
the page): it runs at most ``max_behind_s`` of backlog and drops the rest, counting what it
dropped so the page can say so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from teletwin.errors import ConsoleError

__all__ = ["PaceReport", "RealtimePacer"]


@dataclass(frozen=True)
class PaceReport:
    """How the simulation keeps up with the wall clock.

    Attributes:
        steps: simulation steps to run now.
        behind_s: how far the simulation is behind the wall clock after those steps, s.
        dropped_s: total wall time skipped so far because the simulation fell too far behind, s.
        wall_s: the wall time the report was made for, s (NaN before the first plan).

    Once the steps have run, the simulated time plus ``behind_s`` plus ``dropped_s`` is the
    wall time ``wall_s`` less a constant (the pacer's start): every wall second is simulated,
    still owed, or dropped and counted.
    """

    steps: int
    behind_s: float
    dropped_s: float
    wall_s: float = math.nan

    @property
    def falling_behind(self) -> bool:
        """True when the simulation lags the wall clock by more than a few steps."""
        return self.behind_s > 0.02 or self.dropped_s > 0.0


class RealtimePacer:
    """Decides how many fixed simulation steps may run at a given wall time.

    Args:
        step_s: simulated time per step, s (the session's 1 ms).
        start_wall_s: wall time that corresponds to simulated time ``start_sim_s``.
        start_sim_s: simulated time at ``start_wall_s``.
        max_steps: most steps granted per call (keeps the lock short).
        max_behind_s: largest backlog kept; older backlog is dropped and counted.

    Raises:
        ConsoleError: non-positive or non-finite settings.
    """

    def __init__(
        self,
        *,
        step_s: float,
        start_wall_s: float,
        start_sim_s: float = 0.0,
        max_steps: int = 20,
        max_behind_s: float = 0.25,
    ) -> None:
        for name, v in (("step_s", step_s), ("max_behind_s", max_behind_s)):
            if not (math.isfinite(v) and v > 0):
                raise ConsoleError(f"RealtimePacer: {name} must be a positive number, got {v}")
        if max_steps < 1:
            raise ConsoleError(f"RealtimePacer: max_steps must be >= 1, got {max_steps}")
        self.step_s = step_s
        self.max_steps = max_steps
        self.max_behind_s = max_behind_s
        # sim time the wall clock maps to = wall - offset
        self._offset_s = start_wall_s - start_sim_s
        self._dropped_s = 0.0

    def target_sim_s(self, wall_s: float) -> float:
        """Simulated time the wall clock ``wall_s`` stands for."""
        return wall_s - self._offset_s

    def plan(self, wall_s: float, sim_s: float) -> PaceReport:
        """Steps to run at wall time ``wall_s`` when the simulation stands at ``sim_s``."""
        behind = self.target_sim_s(wall_s) - sim_s
        if behind > self.max_behind_s:
            # Drop the backlog beyond max_behind_s: shift the mapping, count the loss.
            excess = behind - self.max_behind_s
            self._offset_s += excess
            self._dropped_s += excess
            behind = self.max_behind_s
        # A small tolerance so floating sums of 1 ms steps do not starve a step.
        n = math.floor(behind / self.step_s + 1e-6) if behind > 0 else 0
        n = min(n, self.max_steps)
        return PaceReport(n, max(0.0, behind - n * self.step_s), self._dropped_s, wall_s)
