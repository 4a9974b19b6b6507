"""The link between master and site: messages, codec, delay line, command guard, Zenoh."""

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
    "CameraImage",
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
    "SiteKeys",
    "SiteState",
    "TlsFiles",
    "UserPassword",
    "ZenohEndpoint",
    "build_zenoh_config",
    "decode",
    "encode",
    "open_zenoh_session",
]
