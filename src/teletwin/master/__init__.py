"""The master side: phantom robot, virtual interaction force, hand-controller interface."""

from teletwin.master.change import (
    Capsule,
    ChangeFinding,
    ChangeOptions,
    ChangeReport,
    compare_depth,
    detect_changes,
    robot_capsules,
)
from teletwin.master.contact import (
    Box,
    Cylinder,
    PenaltyContact,
    Shape,
    Sphere,
    penalty_contact,
    penalty_force_n,
    saturate,
)
from teletwin.master.eye import click_features
from teletwin.master.force import (
    BallContact,
    ContactCase,
    VirtualBall,
    ball_contact,
    grasp_threshold_m,
)
from teletwin.master.haptics import ForceRecord, HandController, SimulatedHandController
from teletwin.master.operator import ScriptedOperator, rehearse
from teletwin.master.phantom import PhantomEstimate, PhantomPredictor
from teletwin.master.plans import (
    Plan,
    Waypoint,
    ball_grasp_plan,
    button_press_plan,
    grip_opening_m,
    lever_pull_plan,
)
from teletwin.master.repose import repose_object
from teletwin.master.station import ForceSample, MasterStation
from teletwin.master.tsdf_contact import (
    DEFAULT_MAX_RATE_N_PER_S,
    BlendedTsdfContact,
    blend_alpha,
    tsdf_penalty,
)
from teletwin.master.twin import Twin

__all__ = [
    "DEFAULT_MAX_RATE_N_PER_S",
    "BallContact",
    "BlendedTsdfContact",
    "Box",
    "Capsule",
    "ChangeFinding",
    "ChangeOptions",
    "ChangeReport",
    "ContactCase",
    "Cylinder",
    "ForceRecord",
    "ForceSample",
    "HandController",
    "MasterStation",
    "PenaltyContact",
    "PhantomEstimate",
    "PhantomPredictor",
    "Plan",
    "ScriptedOperator",
    "Shape",
    "SimulatedHandController",
    "Sphere",
    "Twin",
    "VirtualBall",
    "Waypoint",
    "ball_contact",
    "ball_grasp_plan",
    "blend_alpha",
    "button_press_plan",
    "click_features",
    "compare_depth",
    "detect_changes",
    "grasp_threshold_m",
    "grip_opening_m",
    "lever_pull_plan",
    "penalty_contact",
    "penalty_force_n",
    "rehearse",
    "repose_object",
    "robot_capsules",
    "saturate",
    "tsdf_penalty",
]
