"""The link between master and site: clocks, messages, codec, delay line, command guard."""

from teletwin.link.clock import Clock, SimClock, WallClock
from teletwin.link.codec import Decoder, decode, encode
from teletwin.link.delay import (
    DelayLine,
    DelayLineStats,
    Endpoint,
    InProcessLink,
    Link,
    LinkConfig,
    Received,
)
from teletwin.link.guard import CommandGuard, DropReason, GuardStats
from teletwin.link.messages import (
    CameraImage,
    Command,
    Event,
    Message,
    RgbdFrame,
    Scalar,
    SiteState,
)

__all__ = [
    "CameraImage",
    "Clock",
    "Command",
    "CommandGuard",
    "Decoder",
    "DelayLine",
    "DelayLineStats",
    "DropReason",
    "Endpoint",
    "Event",
    "GuardStats",
    "InProcessLink",
    "Link",
    "LinkConfig",
    "Message",
    "Received",
    "RgbdFrame",
    "Scalar",
    "SimClock",
    "SiteState",
    "WallClock",
    "decode",
    "encode",
]
