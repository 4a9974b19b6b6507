"""The master's twin: the nominal scene, improved by calibration and perception.

The twin never sees the true world. It starts from the design data and is updated by what
the site's sensors let the master estimate: a calibration result (smoke-lever) and a ball
fitted to an RGB-D frame (space-ball). It also holds the interaction state the virtual
force needs: the virtual ball (which follows the gripper only when grasped, Zhu §5) and the
penalty shapes of the fixed objects.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from teletwin.calibrate import CalibrationResult
from teletwin.master.contact import Box, Cylinder, Shape, Sphere
from teletwin.master.force import VirtualBall
from teletwin.perception import BallEstimate, parameter_updates
from teletwin.scene import Scene

__all__ = ["Twin", "TwinUpdate"]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class TwinUpdate:
    """One change applied to the twin: its source, time and the new parameter values."""

    source: str
    t_s: float
    values: Mapping[str, float]
    sigma: Mapping[str, float]


class Twin:
    """The operator's model of the site.

    Args:
        scene: the nominal design data.
        ball: name of the free ball object (if the scene has one).
        dl_max_m: Δlmax of the virtual ball (Zhu §5), metres.
    """

    def __init__(self, scene: Scene, *, ball: str | None = "ball", dl_max_m: float = 0.01) -> None:
        self.scene = scene
        self.history: list[TwinUpdate] = []
        self.ball_name = ball if ball is not None and ball in scene.objects else None
        self.dl_max_m = dl_max_m
        self.ball: VirtualBall | None = None
        self._reset_ball()

    def _reset_ball(self) -> None:
        if self.ball_name is None:
            self.ball = None
            return
        o = self.scene.objects[self.ball_name]
        self.ball = VirtualBall(
            self.scene.T_world_object(self.ball_name).translation(),
            o.values["radius"],
            stiffness_n_per_m=o.stiffness_n_per_m,
            mass_kg=o.mass_kg,
            mu=o.friction,
            dl_max_m=self.dl_max_m,
        )

    # ----------------------------------------------------------------- updates
    def apply_calibration(self, result: CalibrationResult, *, t_s: float) -> None:
        self.scene = result.apply(self.scene)
        self.history.append(TwinUpdate("calibration", t_s, result.estimate, result.sigma))
        self._reset_ball()

    def apply_ball(self, estimate: BallEstimate, *, t_s: float) -> None:
        """The ball fitted to an RGB-D frame becomes the twin's ball."""
        if self.ball_name is None:
            return
        updates = parameter_updates(estimate, name=self.ball_name)
        values = {k: v["value"] for k, v in updates.items()}
        self.scene = self.scene.with_values(values, where="perception")
        self.history.append(
            TwinUpdate("perception", t_s, values, {k: v["sigma"] for k, v in updates.items()})
        )
        self._reset_ball()

    # ----------------------------------------------------------------- geometry
    def object_position(self, name: str) -> FloatArray:
        return self.scene.T_world_object(name).translation()

    def penalty_shapes(self, *, exclude: tuple[str, ...] = ()) -> list[tuple[Shape, float]]:
        """Contact shapes of the fixed solids with their contact stiffness K, N/m (the
        penalty contact F = K·depth of DESIGN §7, the same form as Zhu eq. 8)."""
        shapes: list[tuple[Shape, float]] = []
        for g in self.scene.geoms():
            obj = self.scene.objects[g.object]
            if g.object in exclude or not obj.fixed or g.shape == "mesh":
                continue  # a mesh solid's contact is not one of these primitives
            shape: Shape
            if g.shape == "box":
                h = 0.5 * np.asarray(g.size)
                shape = Box(g.T_world_geom, (float(h[0]), float(h[1]), float(h[2])))
            elif g.shape == "cylinder":
                shape = Cylinder(g.T_world_geom, g.size[0], 0.5 * g.size[2])
            else:
                c = g.T_world_geom.translation()
                shape = Sphere((float(c[0]), float(c[1]), float(c[2])), g.size[0])
            shapes.append((shape, obj.stiffness_n_per_m))
        return shapes
