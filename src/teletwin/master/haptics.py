"""The hand-controller interface (position in, force out) and a simulated device.

A real force-feedback device (the paper's hand controller) implements
:class:`HandController`; :class:`SimulatedHandController` stands in for it in the embedded
default, the bench and tests: its position is scripted or set by the caller, and it records
every force it was sent, after saturating it to its maximum like a real device would.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

from teletwin.clock import Clock
from teletwin.errors import MasterError
from teletwin.master.contact import saturate

__all__ = ["ForceRecord", "HandController", "SimulatedHandController"]

FloatArray = npt.NDArray[np.float64]
Script = Callable[[float], tuple[npt.ArrayLike, float]]
"""t_s -> (position (3,) m, gripper opening m), for a scripted operator."""


@runtime_checkable
class HandController(Protocol):
    """A force-feedback hand controller, in the world frame of the twin."""

    @property
    def max_force_n(self) -> float:
        """Largest force norm the device renders, N."""
        ...

    def read_position(self) -> FloatArray:
        """(3,) commanded end-effector position, world, m."""
        ...

    def read_gripper(self) -> float:
        """Commanded finger opening, m."""
        ...

    def send_force(self, f_xyz_n: npt.ArrayLike, *, grip_force_n: float = 0.0) -> None:
        """Render a force (3,) N on the handle and a squeeze force on the grip, N."""
        ...


@dataclass(frozen=True)
class ForceRecord:
    """One force a :class:`SimulatedHandController` rendered.

    Attributes:
        t_s: clock time it was sent, seconds.
        requested_n: (3,) force asked for, N.
        rendered_n: (3,) force rendered after saturation, N.
        grip_force_n: squeeze force rendered on the grip (clipped to [0, max]), N.
    """

    t_s: float
    requested_n: FloatArray
    rendered_n: FloatArray
    grip_force_n: float

    @property
    def saturated(self) -> bool:
        return bool(np.any(self.requested_n != self.rendered_n))


class SimulatedHandController:
    """A hand controller with no hardware: position set or scripted, forces recorded.

    Args:
        clock: time source, for the script and the force records.
        max_force_n: saturation of the rendered force norm, N (> 0).
        position_m: initial (3,) position, world, m.
        gripper_m: initial opening, m.
        script: optional ``t_s -> (position, gripper)``; if given it drives the reads.
        max_records: keep at most this many force records (oldest dropped).
    """

    def __init__(
        self,
        clock: Clock,
        *,
        max_force_n: float,
        position_m: npt.ArrayLike = (0.0, 0.0, 0.0),
        gripper_m: float = 0.0,
        script: Script | None = None,
        max_records: int = 1_000_000,
    ) -> None:
        if not (math.isfinite(max_force_n) and max_force_n > 0.0):
            raise MasterError(f"SimulatedHandController: max_force_n={max_force_n!r} must be > 0")
        self._clock = clock
        self._max_force_n = float(max_force_n)
        self._script = script
        self._polled_at_s = math.nan
        self._position = np.zeros(3)
        self._gripper = 0.0
        self.set_position(position_m)
        self.set_gripper(gripper_m)
        self.records: deque[ForceRecord] = deque(maxlen=max_records)

    @property
    def max_force_n(self) -> float:
        return self._max_force_n

    def set_position(self, position_m: npt.ArrayLike) -> None:
        """Move the handle (what the operator's hand does).

        Raises:
            MasterError: unless a finite (3,) position.
        """
        try:
            p = saturate(position_m, math.inf)  # validates a finite 3-vector, copies
        except MasterError as exc:
            raise MasterError(f"set_position: {exc}") from exc
        self._position = p

    def set_gripper(self, gripper_m: float) -> None:
        """Open or close the grip, m."""
        if not (math.isfinite(gripper_m) and gripper_m >= 0.0):
            raise MasterError(f"set_gripper: opening {gripper_m!r} must be finite and >= 0")
        self._gripper = float(gripper_m)

    def read_position(self) -> FloatArray:
        self._poll()
        return self._position.copy()

    def read_gripper(self) -> float:
        self._poll()
        return self._gripper

    def _poll(self) -> None:
        # The script is evaluated once per clock time, however many reads there are.
        if self._script is not None:
            now = self._clock.now_s()
            if now != self._polled_at_s:
                position, gripper = self._script(now)
                self.set_position(position)
                self.set_gripper(gripper)
                self._polled_at_s = now

    def send_force(self, f_xyz_n: npt.ArrayLike, *, grip_force_n: float = 0.0) -> None:
        """Saturate to :attr:`max_force_n` and record.

        Raises:
            MasterError: for a non-finite or wrongly shaped force (a real device must
                never be sent NaN).
        """
        if not math.isfinite(grip_force_n):
            raise MasterError(f"send_force: grip_force_n={grip_force_n!r} is not finite")
        try:
            f = saturate(f_xyz_n, math.inf)  # validates a finite 3-vector, copies
        except MasterError as exc:
            raise MasterError(f"send_force: {exc}") from exc
        rendered = saturate(f, self._max_force_n)
        grip = min(max(float(grip_force_n), 0.0), self._max_force_n)
        self.records.append(ForceRecord(self._clock.now_s(), f, rendered, grip))

    @property
    def last_force_n(self) -> FloatArray:
        """(3,) the last rendered force (zero before any)."""
        return self.records[-1].rendered_n.copy() if self.records else np.zeros(3)
