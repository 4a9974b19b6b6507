"""The link between master and site: messages, codec, delay line, command guard, Zenoh."""

from teletwin.link.chunks import Chunker, Reassembler, TransferProgress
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
from teletwin.link.control import (
    CONTROL_COMMANDER,
    CONTROL_RELEASE,
    CONTROL_REQUEST,
    NO_SESSION,
    Commander,
    ControlArbiter,
    ControlView,
    parse_commander,
)
from teletwin.link.delay import (
    DelayLine,
    DelayLineStats,
    Endpoint,
    InProcessLink,
    Link,
    LinkConfig,
    Received,
)
from teletwin.link.emulated import EmulatedEndpoint, RawEndpoint
from teletwin.link.guard import CommandGuard, DropReason, GuardStats
from teletwin.link.keys import DEPLOYMENT_FILES, Deployment, write_deployment
from teletwin.link.messages import (
    CameraImage,
    Command,
    Event,
    Message,
    RgbdFrame,
    Scalar,
    SiteState,
)
from teletwin.link.presence import Presence, PresenceState
from teletwin.link.zenoh_config import (
    TlsFiles,
    UserPassword,
    build_zenoh_config,
    open_zenoh_session,
    read_users,
)
from teletwin.link.zenoh_link import EvalSubscriber, SiteKeys, ZenohEndpoint
from teletwin.link.zenoh_session import connect_master, listen_site, site_access_control

__all__ = [
    "CONTROL_COMMANDER",
    "CONTROL_RELEASE",
    "CONTROL_REQUEST",
    "DEPLOYMENT_FILES",
    "NO_SESSION",
    "TIME_ECHO",
    "TIME_REQUEST",
    "CameraImage",
    "Chunker",
    "ClockEstimate",
    "ClockSample",
    "ClockSync",
    "Command",
    "CommandGuard",
    "Commander",
    "ControlArbiter",
    "ControlView",
    "Decoder",
    "DelayLine",
    "DelayLineStats",
    "Deployment",
    "DropReason",
    "EmulatedEndpoint",
    "Endpoint",
    "EvalSubscriber",
    "Event",
    "GuardStats",
    "InProcessLink",
    "Link",
    "LinkConfig",
    "Message",
    "Presence",
    "PresenceState",
    "RawEndpoint",
    "Reassembler",
    "Received",
    "RgbdFrame",
    "SampleReject",
    "Scalar",
    "SiteKeys",
    "SiteState",
    "TimeResponder",
    "TlsFiles",
    "TransferProgress",
    "UserPassword",
    "ZenohEndpoint",
    "build_zenoh_config",
    "connect_master",
    "decode",
    "encode",
    "listen_site",
    "open_zenoh_session",
    "parse_commander",
    "read_users",
    "site_access_control",
    "write_deployment",
]
