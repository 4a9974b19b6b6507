"""The master side: phantom robot, virtual interaction force, hand-controller interface."""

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
from teletwin.master.force import (
    BallContact,
    ContactCase,
    VirtualBall,
    ball_contact,
    grasp_threshold_m,
)
from teletwin.master.haptics import ForceRecord, HandController, SimulatedHandController
from teletwin.master.phantom import PhantomEstimate, PhantomPredictor
from teletwin.master.plans import grip_opening_m
from teletwin.master.station import ForceSample, MasterStation

__all__ = [
    "BallContact",
    "Box",
    "ContactCase",
    "Cylinder",
    "ForceRecord",
    "ForceSample",
    "HandController",
    "MasterStation",
    "PenaltyContact",
    "PhantomEstimate",
    "PhantomPredictor",
    "Shape",
    "SimulatedHandController",
    "Sphere",
    "VirtualBall",
    "ball_contact",
    "grasp_threshold_m",
    "grip_opening_m",
    "penalty_contact",
    "penalty_force_n",
    "saturate",
]
