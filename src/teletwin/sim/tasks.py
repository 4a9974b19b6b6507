"""Task mechanics of the site: lever detent, fan switch, and the events they raise.

* Lever (Oyama §4): a hinge 0–70° with an over-centre detent: the torque
  ``τ = −τ_d sin(6 θ)`` has stable wells at 0° (open) and 60° (shut) and a ridge at 30°,
  so the lever stays where it is put; it counts as *shut* at θ ≥ 45°.
* Button: a sprung slide (spring in the MJCF); pressing it past 3 mm raises ``fan_on``
  (the paper's beep) once and latches the fan on.
* Fan: a rotor hinge with a speed controller towards ``FAN_SPEED_RAD_S`` once on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from teletwin.sim._mj import MjData, MjModel, mujoco
from teletwin.sim.mjcf import CompiledWorld

__all__ = [
    "BUTTON_TRIGGER_M",
    "FAN_SPEED_RAD_S",
    "LEVER_DETENT_NM",
    "LEVER_SHUT_RAD",
    "SiteEvent",
    "TaskMechanics",
    "TaskState",
    "lever_detent_torque",
]

LEVER_SHUT_RAD = math.radians(45.0)
"""Lever angle at and beyond which the smoke is shut off."""
LEVER_DETENT_NM = 0.6
"""Peak detent torque, N·m (2.4 N at the tip of a 25 cm handle)."""
BUTTON_TRIGGER_M = 0.003
"""Button travel past which the fan switches on."""
FAN_SPEED_RAD_S = 12.0
"""Fan rotor speed once on (about 115 rpm)."""
_FAN_GAIN = 0.5  # N·m per rad/s of speed error


def lever_detent_torque(angle_rad: float) -> float:
    """Detent torque (N·m) at lever angle θ: wells at 0° and 60°, ridge at 30°."""
    return -LEVER_DETENT_NM * math.sin(6.0 * angle_rad)


@dataclass(frozen=True)
class SiteEvent:
    """Something that happened at the site: ``name`` (``fan_on``, ``lever_shut``), time, object."""

    name: str
    stamp_s: float
    object: str


@dataclass(frozen=True)
class TaskState:
    """The task objects' state.

    Attributes:
        lever_angle_rad: object → handle angle.
        lever_shut: object → angle ≥ 45°.
        button_depth_m: object → travel of the cap.
        button_pressed: object → travel ≥ 3 mm.
        fan_on: object → switched on (latched).
        fan_speed_rad_s: object → rotor speed.
    """

    lever_angle_rad: dict[str, float]
    lever_shut: dict[str, bool]
    button_depth_m: dict[str, float]
    button_pressed: dict[str, bool]
    fan_on: dict[str, bool]
    fan_speed_rad_s: dict[str, float]


class TaskMechanics:
    """Applies the detent and fan torques each step and watches for events."""

    def __init__(self, model: MjModel, compiled: CompiledWorld) -> None:
        def adr(jname: str) -> tuple[int, int]:
            j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, jname)
            return int(model.jnt_qposadr[j]), int(model.jnt_dofadr[j])

        A = mujoco.mjtObj.mjOBJ_ACTUATOR
        self._levers = {
            k.split(".")[0]: adr(v) for k, v in compiled.joints.items() if k.endswith(".handle")
        }
        self._buttons = {
            k.split(".")[0]: adr(v) for k, v in compiled.joints.items() if k.endswith(".cap")
        }
        self._fans = {
            k.split(".")[0]: (*adr(v), int(mujoco.mj_name2id(model, A, f"{v}_motor")))
            for k, v in compiled.joints.items()
            if k.endswith(".rotor")
        }
        self._fan_on = dict.fromkeys(self._fans, False)
        self._pressed = dict.fromkeys(self._buttons, False)
        self._shut = dict.fromkeys(self._levers, False)

    def apply(self, data: MjData) -> None:
        """Write the detent torques and fan motor commands for the coming step."""
        for qadr, dadr in self._levers.values():
            data.qfrc_applied[dadr] = lever_detent_torque(float(data.qpos[qadr]))
        for name, (_, dadr, act) in self._fans.items():
            target = FAN_SPEED_RAD_S if self._fan_on[name] else 0.0
            data.ctrl[act] = max(-2.0, min(2.0, _FAN_GAIN * (target - float(data.qvel[dadr]))))

    def update(self, data: MjData, stamp_s: float) -> list[SiteEvent]:
        """Detect state changes after a step; return the events they raise."""
        events: list[SiteEvent] = []
        for name, (qadr, _) in self._buttons.items():
            depth = float(data.qpos[qadr])
            # Hysteresis: a press counts again only after the button came back 1 mm.
            was = self._pressed[name]
            pressed = depth >= BUTTON_TRIGGER_M or (was and depth > BUTTON_TRIGGER_M - 0.001)
            if pressed and not was:
                events.append(SiteEvent("button_pressed", stamp_s, name))
                for fan in self._fans:
                    if not self._fan_on[fan]:
                        self._fan_on[fan] = True
                        events.append(SiteEvent("fan_on", stamp_s, fan))
            self._pressed[name] = pressed
        for name, (qadr, _) in self._levers.items():
            shut = float(data.qpos[qadr]) >= LEVER_SHUT_RAD
            if shut and not self._shut[name]:
                events.append(SiteEvent("lever_shut", stamp_s, name))
            self._shut[name] = shut
        return events

    def state(self, data: MjData) -> TaskState:
        lever = {n: float(data.qpos[a]) for n, (a, _) in self._levers.items()}
        depth = {n: float(data.qpos[a]) for n, (a, _) in self._buttons.items()}
        return TaskState(
            lever_angle_rad=lever,
            lever_shut={n: v >= LEVER_SHUT_RAD for n, v in lever.items()},
            button_depth_m=depth,
            button_pressed={n: v >= BUTTON_TRIGGER_M for n, v in depth.items()},
            fan_on=dict(self._fan_on),
            fan_speed_rad_s={n: float(data.qvel[d]) for n, (_, d, _) in self._fans.items()},
        )
