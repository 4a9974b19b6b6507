"""The link between master and site: messages, codec, delay line, command guard, Zenoh."""

from teletwin.link.clock_sync import (
    TIME_ECHO,
    TIME_REQUEST,
    ClockEstimate,
    ClockSample,
    ClockSync,
    SampleReject,
    TimeResponder,
)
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
from teletwin.link.zenoh_link import (
    SiteKeys,
    TlsFiles,
    UserPassword,
    ZenohEndpoint,
    build_zenoh_config,
    open_zenoh_session,
)

__all__ = [
    "TIME_ECHO",
    "TIME_REQUEST",
    "CameraImage",
    "ClockEstimate",
    "ClockSample",
    "ClockSync",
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
    "SampleReject",
    "Scalar",
    "SiteKeys",
    "SiteState",
    "TimeResponder",
    "TlsFiles",
    "UserPassword",
    "ZenohEndpoint",
    "build_zenoh_config",
    "decode",
    "encode",
    "open_zenoh_session",
]
