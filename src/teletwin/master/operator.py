"""The scripted operator: performs a plan through the master station, as a person would
with the hand controller — in ``stream`` mode commands leave as the hand moves; in
``rehearse`` mode (Zhu §6) the plan is first run in the twin alone, checked, and only the
accepted trajectory is sent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from teletwin.master.force import ContactCase, VirtualBall
from teletwin.master.plans import Plan
from teletwin.master.station import MasterStation, compliant_pads
from teletwin.scene import inverse_kinematics

__all__ = ["Mode", "Rehearsal", "ScriptedOperator", "rehearse"]

Mode = Literal["stream", "rehearse"]


@dataclass(frozen=True)
class Rehearsal:
    """What a rehearsal in the twin showed: the deepest contact case, how far the virtual
    ball was lifted, the peak virtual finger force, and whether every target was reachable."""

    accepted: bool
    best_case: int
    ball_lift_m: float
    peak_finger_force_n: float
    reachable: bool


def rehearse(
    station: MasterStation, plan: Plan, *, dt_s: float = 0.002, lift_min_m: float = 0.03
) -> Rehearsal:
    """Run ``plan`` in the twin alone — no link, no site — and judge it.

    Every target must be reachable by the arm (inverse kinematics); with a ball in the
    twin, the virtual ball must end up grasped (Zhu case 4) and lifted by ``lift_min_m``.
    """
    twin = station.twin
    spec = twin.scene.robot
    reachable = True
    ball: VirtualBall | None = None
    k_ball = 1.0
    if twin.ball is not None and twin.ball_name is not None:
        o = twin.scene.objects[twin.ball_name]
        k_ball = o.stiffness_n_per_m
        ball = VirtualBall(
            twin.ball.centre_m,
            twin.ball.radius_m,
            stiffness_n_per_m=o.stiffness_n_per_m,
            mass_kg=o.mass_kg,
            mu=o.friction,
            dl_max_m=twin.dl_max_m,
        )
    z0 = float(ball.centre_m[2]) if ball is not None else 0.0
    best, peak = ContactCase.NO_CONTACT, 0.0
    t = 0.0
    while t <= plan.duration_s:
        p, pitch, g, _, _ = plan.at(t)
        reachable = reachable and inverse_kinematics(spec, p, pitch) is not None
        if ball is not None:
            p1, p2 = station.finger_points(p, g, pitch)
            q1, q2 = compliant_pads(
                p1, p2, ball.centre_m, ball.radius_m, k_ball, spec.finger_stiffness_n_per_m
            )
            contact = ball.update(q1, q2)
            best = max(best, contact.case)
            peak = max(peak, float(contact.finger_force_norm_n.max()))
        t += dt_s
    if ball is None:
        return Rehearsal(reachable, 0, 0.0, 0.0, reachable)
    lift = float(ball.centre_m[2]) - z0
    ok = reachable and best == ContactCase.GRASPED and lift >= lift_min_m
    return Rehearsal(bool(ok), int(best), lift, peak, reachable)


class ScriptedOperator:
    """Streams a plan's targets to the station at ``rate_hz`` from ``start_s``."""

    def __init__(
        self, station: MasterStation, plan: Plan, *, start_s: float, rate_hz: float = 100.0
    ) -> None:
        self.station = station
        self.plan = plan
        self.start_s = start_s
        self.period_s = 1.0 / rate_hz
        self._next_s = -math.inf
        self.label = "start"

    @property
    def end_s(self) -> float:
        return self.start_s + self.plan.duration_s

    def done(self, now_s: float) -> bool:
        return now_s >= self.end_s

    def tick(self) -> None:
        now = self.station.clock.now_s()
        if now < self._next_s or now < self.start_s:
            return
        self._next_s = now + self.period_s
        p, pitch, g, f, label = self.plan.at(now - self.start_s)
        self.label = label
        self.station.command(p, pitch, gripper_m=g, gripper_force_n=f)
