"""The link over Zenoh: one site, its masters, a key per kind of message.

A :class:`ZenohEndpoint` implements the same :class:`~teletwin.link.delay.Link` protocol as
the in-process :class:`~teletwin.link.delay.Endpoint` (encode on send, decode on receive,
bad bytes dropped and counted by a :class:`~teletwin.link.codec.Decoder`), over a Zenoh
session in peer mode with explicit endpoints and scouting off (:func:`build_zenoh_config`).

Keys live under the site's id (:class:`SiteKeys`)::

    teletwin/<site>/cmd              master → site commands       REAL_TIME,        express
    teletwin/<site>/state            site → master states         INTERACTIVE_HIGH, express
    teletwin/<site>/event            site → master events         INTERACTIVE_LOW,  blocking
    teletwin/<site>/image/<camera>   site → master camera images  DATA_LOW,         droppable
    teletwin/<site>/rgbd             site → master RGB-D frames   DATA_LOW,         droppable
    teletwin/<site>/eval/<name>      site → judge ground truth    (never read by the master)

Commands and states travel on their own keys at a higher priority than frames, and express
(sent at once, not batched): Zenoh keeps one transmission queue per priority, so a command
is never queued behind a multi-megabyte frame. The evaluation keys are outside what a
:class:`ZenohEndpoint` subscribes to: a master's control loop cannot read the ground truth.
"""

from __future__ import annotations

import ipaddress
import json
import math
import re
import threading
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import zenoh

from teletwin.clock import Clock
from teletwin.errors import LinkError
from teletwin.link.codec import Decoder, encode
from teletwin.link.delay import Received
from teletwin.link.messages import CameraImage, Command, Event, Message, RgbdFrame, SiteState

__all__ = [
    "DEFAULT_LEASE_S",
    "QOS",
    "Channel",
    "ChannelQos",
    "Role",
    "SiteKeys",
    "TlsFiles",
    "UserPassword",
    "ZenohEndpoint",
    "build_zenoh_config",
    "check_endpoint",
    "open_zenoh_session",
]

DEFAULT_LEASE_S = 1.0
"""Zenoh lease: a peer silent this long is declared gone (issue 11 asks ≤ 1 s)."""

Role = Literal["site", "master"]
Channel = Literal["cmd", "state", "event", "image", "rgbd", "eval"]

_SITE_ID = re.compile(r"[A-Za-z0-9_-]{1,64}")
_ENDPOINT = re.compile(r"(tcp|tls)/(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9.-]+):([0-9]{1,5})")
_MAX_PENDING = 10_000


@dataclass(frozen=True)
class SiteKeys:
    """The Zenoh key expressions of one site.

    Args:
        site_id: letters, digits, ``_`` or ``-``, 1–64 characters (no ``/``, ``*``, ``$``).

    Raises:
        LinkError: if ``site_id`` is not such a name.
    """

    site_id: str

    def __post_init__(self) -> None:
        if not (isinstance(self.site_id, str) and _SITE_ID.fullmatch(self.site_id)):
            raise LinkError(
                f"site id {self.site_id!r} is not valid; use 1 to 64 letters, digits, '_' or '-'"
            )

    @property
    def prefix(self) -> str:
        """``teletwin/<site>``."""
        return f"teletwin/{self.site_id}"

    @property
    def cmd(self) -> str:
        """Master → site commands."""
        return f"{self.prefix}/cmd"

    @property
    def state(self) -> str:
        """Site → master states."""
        return f"{self.prefix}/state"

    @property
    def event(self) -> str:
        """Site → master events."""
        return f"{self.prefix}/event"

    @property
    def rgbd(self) -> str:
        """Site → master RGB-D frames."""
        return f"{self.prefix}/rgbd"

    @property
    def images(self) -> str:
        """Every camera's images (a wildcard, to subscribe)."""
        return f"{self.prefix}/image/*"

    def image(self, camera: str) -> str:
        """Images of ``camera`` (a name as in the scene file, without ``/`` or wildcards)."""
        return f"{self.prefix}/image/{_chunk('camera', camera)}"

    @property
    def evals(self) -> str:
        """Every ground-truth key (a wildcard, for the judge only)."""
        return f"{self.prefix}/eval/**"

    def eval(self, name: str) -> str:
        """Ground truth ``name`` for the judge; a :class:`ZenohEndpoint` never subscribes."""
        return f"{self.prefix}/eval/{_chunk('eval name', name)}"

    def incoming(self, role: Role) -> tuple[str, ...]:
        """What an endpoint of ``role`` subscribes to (never the evaluation keys)."""
        if role == "site":
            return (self.cmd,)
        return (self.state, self.event, self.images, self.rgbd)


@dataclass(frozen=True)
class ChannelQos:
    """How one channel's messages are published.

    Attributes:
        priority: Zenoh priority (one transmission queue per priority).
        express: send at once instead of batching with others.
        block: when the queue is full, wait (True) or drop the message (False).
    """

    priority: zenoh.Priority
    express: bool
    block: bool


QOS: dict[Channel, ChannelQos] = {
    "cmd": ChannelQos(zenoh.Priority.REAL_TIME, express=True, block=False),
    "state": ChannelQos(zenoh.Priority.INTERACTIVE_HIGH, express=True, block=False),
    # Events are rare, small and each one matters (a button beeped): wait rather than drop.
    "event": ChannelQos(zenoh.Priority.INTERACTIVE_LOW, express=False, block=True),
    # A frame superseded by the next one is worth less than a stalled site loop.
    "image": ChannelQos(zenoh.Priority.DATA_LOW, express=False, block=False),
    "rgbd": ChannelQos(zenoh.Priority.DATA_LOW, express=False, block=False),
    "eval": ChannelQos(zenoh.Priority.DATA, express=False, block=True),
}


@dataclass(frozen=True)
class UserPassword:
    """Zenoh ``usrpwd`` credentials this side presents (``user:password``)."""

    user: str
    password: str

    def __post_init__(self) -> None:
        for name in ("user", "password"):
            value = getattr(self, name)
            if not isinstance(value, str) or not value or ":" in value or "\n" in value:
                raise LinkError(f"usrpwd {name} must be a non-empty string without ':' or newline")

    @staticmethod
    def from_file(path: Path) -> UserPassword:
        """Read one ``user:password`` line (as ``teletwin keys init`` writes ``master.auth``).

        Raises:
            LinkError: naming the file if it is unreadable or not one such line.
        """
        try:
            lines = [ln for ln in Path(path).read_text().splitlines() if ln.strip()]
        except (OSError, UnicodeDecodeError) as exc:
            raise LinkError(f"{path}: cannot read the credentials file ({exc})") from exc
        if len(lines) != 1 or lines[0].count(":") != 1:
            raise LinkError(f"{path}: expected one line 'user:password', got {len(lines)} line(s)")
        user, password = lines[0].strip().split(":")
        return UserPassword(user, password)


@dataclass(frozen=True)
class TlsFiles:
    """PEM files for Zenoh TLS; both sides verify the other against ``root_ca`` (mTLS).

    Attributes:
        root_ca: the CA certificate peers must be signed by.
        certificate: this side's certificate, signed by that CA.
        private_key: this side's private key (PKCS#8 PEM).
    """

    root_ca: Path
    certificate: Path
    private_key: Path

    @staticmethod
    def in_dir(directory: Path, role: Role) -> TlsFiles:
        """The files ``teletwin keys init DIR`` writes for ``role``."""
        d = Path(directory)
        return TlsFiles(d / "ca.pem", d / f"{role}.pem", d / f"{role}.key")


def check_endpoint(endpoint: str, *, where: str = "endpoint") -> tuple[str, str, int]:
    """Split a Zenoh endpoint ``tcp/HOST:PORT`` or ``tls/HOST:PORT`` into its parts.

    Raises:
        LinkError: naming ``where`` if ``endpoint`` is not of that form with a port 0–65535.
    """
    m = _ENDPOINT.fullmatch(endpoint) if isinstance(endpoint, str) else None
    if m is None or int(m.group(3)) > 65535:
        raise LinkError(
            f"{where} {endpoint!r} is not valid; expected tcp/HOST:PORT or tls/HOST:PORT "
            "(e.g. tcp/127.0.0.1:7447)"
        )
    return m.group(1), m.group(2).strip("[]"), int(m.group(3))


def build_zenoh_config(
    *,
    listen: Sequence[str] = (),
    connect: Sequence[str] = (),
    lease_s: float = DEFAULT_LEASE_S,
    credentials: UserPassword | None = None,
    allowed_users: Path | None = None,
    tls: TlsFiles | None = None,
    insecure: bool = False,
) -> dict[str, Any]:
    """The Zenoh configuration (as a JSON-able dict) of one teletwin side.

    Peer mode, only the endpoints given (no default listener), multicast and gossip scouting
    off, lease ``lease_s``; connecting retries every 0.1–0.5 s, so a master started before
    its site connects once the site is up.

    Args:
        listen: endpoints to accept peers on.
        connect: endpoints to connect to.
        lease_s: Zenoh lease, seconds, in [0.1, 1]; keep-alives are sent 4 times per lease.
        credentials: ``user:password`` this side presents (usrpwd authentication).
        allowed_users: Zenoh's dictionary file (``user:password`` lines) of peers this side
            accepts; with it, a peer presenting other credentials is refused at connect.
        tls: certificates for ``tls/`` endpoints; peers must present one signed by its CA.
        insecure: allow listening on a non-loopback address without both TLS and
            ``allowed_users``.

    Raises:
        LinkError: on a malformed endpoint, a ``tls/`` endpoint without ``tls``, an
            insecure non-loopback listener, or a ``lease_s`` out of range.
    """
    if not (isinstance(lease_s, int | float) and math.isfinite(lease_s) and 0.1 <= lease_s <= 1.0):
        raise LinkError(f"lease_s={lease_s!r} must be a number of seconds in [0.1, 1]")
    if not listen and not connect:
        raise LinkError("a Zenoh side needs at least one listen or connect endpoint")
    for kind, endpoints in (("listen", listen), ("connect", connect)):
        for ep in endpoints:
            proto, host, _ = check_endpoint(ep, where=f"{kind} endpoint")
            if proto == "tls" and tls is None:
                raise LinkError(f"{kind} endpoint {ep!r} is tls/ but no certificates were given")
            if (
                kind == "listen"
                and not _is_loopback(host)
                and not (proto == "tls" and allowed_users is not None)
                and not insecure
            ):
                raise LinkError(
                    f"listen endpoint {ep!r} is not loopback; listening on it needs tls/ with "
                    "certificates and an allowed-users file (or --insecure)"
                )
    lease_ms = round(lease_s * 1000)
    config: dict[str, Any] = {
        "mode": "peer",
        "listen": {"endpoints": list(listen)},
        "connect": {
            "endpoints": list(connect),
            "exit_on_failure": False,
            "timeout_ms": -1,
            "retry": {"period_init_ms": 100, "period_max_ms": 500, "period_increase_factor": 2},
        },
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {"link": {"tx": {"lease": lease_ms, "keep_alive": 4}}},
    }
    usrpwd: dict[str, str] = {}
    if credentials is not None:
        usrpwd |= {"user": credentials.user, "password": credentials.password}
    if allowed_users is not None:
        usrpwd["dictionary_file"] = str(allowed_users)
    if usrpwd:
        config["transport"]["auth"] = {"usrpwd": usrpwd}
    if tls is not None:
        config["transport"]["link"]["tls"] = {
            "root_ca_certificate": str(tls.root_ca),
            "listen_certificate": str(tls.certificate),
            "listen_private_key": str(tls.private_key),
            "connect_certificate": str(tls.certificate),
            "connect_private_key": str(tls.private_key),
            "enable_mtls": True,
            "verify_name_on_connect": True,
        }
    return config


def open_zenoh_session(config: dict[str, Any]) -> zenoh.Session:
    """Open a Zenoh session from a :func:`build_zenoh_config` dict.

    Raises:
        LinkError: with Zenoh's reason, if the session cannot open (port in use, unreadable
            certificate, bad configuration).
    """
    try:
        return zenoh.open(zenoh.Config.from_json5(json.dumps(config)))
    except zenoh.ZError as exc:
        listen = config.get("listen", {}).get("endpoints", [])
        raise LinkError(f"cannot open the Zenoh session (listen {listen}): {exc}") from exc


class ZenohEndpoint:
    """One side (site or master) of the link, over a Zenoh session.

    Args:
        session: an open Zenoh session (see :func:`open_zenoh_session`); the endpoint does not
            close it.
        keys: the site's keys.
        role: ``"site"`` (sends observations, receives commands) or ``"master"``.
        clock: stamps arrivals (a :class:`~teletwin.clock.WallClock` across processes).
        max_pending: arrivals held between two :meth:`receive` calls; older ones beyond it are
            dropped and counted in :attr:`overflowed`.

    Attributes:
        decoder: counts accepted and dropped (malformed) incoming messages by reason.
        overflowed: arrivals dropped because :meth:`receive` was not called often enough.
    """

    def __init__(
        self,
        session: zenoh.Session,
        keys: SiteKeys,
        *,
        role: Role,
        clock: Clock,
        max_pending: int = _MAX_PENDING,
    ) -> None:
        if role not in ("site", "master"):
            raise LinkError(f"role {role!r} is not valid; valid: 'site', 'master'")
        self.session = session
        self.keys = keys
        self.role: Role = role
        self._clock = clock
        self.decoder = Decoder(name=f"zenoh {role}")
        self.overflowed = 0
        self._lock = threading.Lock()
        self._pending: deque[tuple[float, bytes]] = deque()
        self._max_pending = max_pending
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._subscribers = [
            session.declare_subscriber(key, self._on_sample) for key in keys.incoming(role)
        ]

    def _on_sample(self, sample: zenoh.Sample) -> None:
        # Zenoh's thread: stamp and queue only; decoding happens in the caller's receive().
        item = (self._clock.now_s(), sample.payload.to_bytes())
        with self._lock:
            if len(self._pending) >= self._max_pending:
                self._pending.popleft()
                self.overflowed += 1
            self._pending.append(item)

    def send(self, msg: Message | bytes) -> None:
        """Encode (unless already bytes) and publish on the message's key.

        Bytes already encoded go on this side's main key (the command key for a master, the
        state key for a site).

        Raises:
            LinkError: if this role does not send that kind of message (a site sends no
                command, a master nothing but commands), or Zenoh refuses the put.
        """
        key, channel = self._route(msg)
        data = msg if isinstance(msg, bytes) else encode(msg)
        try:
            self._publisher(key, channel).put(data)
        except zenoh.ZError as exc:
            raise LinkError(f"zenoh {self.role}: put on {key!r} failed: {exc}") from exc

    def receive(self) -> list[Received]:
        """Decoded messages arrived since the last call; malformed ones dropped and counted."""
        with self._lock:
            batch = list(self._pending)
            self._pending.clear()
        out: list[Received] = []
        for arrival_s, data in batch:
            msg = self.decoder(data)
            if msg is not None:
                out.append(Received(arrival_s, msg))
        return out

    def peers(self) -> int:
        """Number of Zenoh peers this session is connected to now."""
        return len(self.session.info.peers_zid())

    def wait_for_peer(self, timeout_s: float, *, what: str = "the site") -> None:
        """Block until at least one peer is connected, at most ``timeout_s`` wall seconds.

        A peer refused at connect (wrong password, certificate of another CA) never appears:
        Zenoh keeps retrying without reporting why, so the message names the likely causes.

        Raises:
            LinkError: ``not connected to <what> within N s: …`` when none came.
        """
        deadline = time.monotonic() + timeout_s
        while self.peers() == 0:
            if time.monotonic() >= deadline:
                raise LinkError(
                    f"zenoh {self.role}: not connected to {what} within {timeout_s:g} s: check "
                    "the endpoint, that it is running, the password and the certificates"
                )
            time.sleep(0.02)

    def close(self) -> None:
        """Undeclare this endpoint's publishers and subscribers (the session stays open)."""
        for sub in self._subscribers:
            sub.undeclare()
        for pub in self._publishers.values():
            pub.undeclare()
        self._subscribers = []
        self._publishers = {}

    def _route(self, msg: Message | bytes) -> tuple[str, Channel]:
        k = self.keys
        if isinstance(msg, bytes):
            return (k.cmd, "cmd") if self.role == "master" else (k.state, "state")
        if self.role == "master":
            if isinstance(msg, Command):
                return k.cmd, "cmd"
        elif isinstance(msg, SiteState):
            return k.state, "state"
        elif isinstance(msg, Event):
            return k.event, "event"
        elif isinstance(msg, CameraImage):
            return k.image(msg.camera), "image"
        elif isinstance(msg, RgbdFrame):
            return k.rgbd, "rgbd"
        raise LinkError(f"zenoh {self.role}: a {self.role} does not send {type(msg).__name__}")

    def _publisher(self, key: str, channel: Channel) -> zenoh.Publisher:
        pub = self._publishers.get(key)
        if pub is None:
            qos = QOS[channel]
            pub = self.session.declare_publisher(
                key,
                priority=qos.priority,
                express=qos.express,
                congestion_control=(
                    zenoh.CongestionControl.BLOCK if qos.block else zenoh.CongestionControl.DROP
                ),
                reliability=zenoh.Reliability.RELIABLE,
            )
            self._publishers[key] = pub
        return pub


def _chunk(what: str, name: str) -> str:
    if not (isinstance(name, str) and name and not set(name) & set("/*$?#") and name.strip()):
        raise LinkError(f"{what} {name!r} cannot be a key chunk: non-empty, no / * $ ? #")
    return name


def _is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False
