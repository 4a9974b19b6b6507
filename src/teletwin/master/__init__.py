"""The master side: phantom robot, virtual interaction force, hand-controller interface."""

from teletwin.master.phantom import PhantomEstimate, PhantomPredictor

__all__ = ["PhantomEstimate", "PhantomPredictor"]
