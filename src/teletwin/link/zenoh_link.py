"""The link over Zenoh: one site, its masters, a key per kind of message.

A :class:`ZenohEndpoint` implements the same :class:`~teletwin.link.delay.Link` protocol as
the in-process :class:`~teletwin.link.delay.Endpoint` (encode on send, decode on receive,
bad bytes dropped and counted by a :class:`~teletwin.link.codec.Decoder`), over a Zenoh
session in peer mode with explicit endpoints and scouting off (:func:`build_zenoh_config`).

Keys live under the site's id (:class:`SiteKeys`)::

    teletwin/<site>/cmd              master → site commands       REAL_TIME,        express
    teletwin/<site>/req              master → site requests       INTERACTIVE_HIGH, express
    teletwin/<site>/state            site → master states         INTERACTIVE_HIGH, express
    teletwin/<site>/event            site → master events         INTERACTIVE_LOW,  blocking
    teletwin/<site>/image/<camera>   site → master camera images  DATA_LOW,         chunked
    teletwin/<site>/rgbd             site → master RGB-D frames   DATA_LOW,         chunked
    teletwin/<site>/eval/<name>      site → judge ground truth    DATA (never read by the master)

Commands and states travel on their own keys at a higher priority than frames, and express
(sent at once, not batched): Zenoh keeps one transmission queue per priority, so a command
is never queued behind a multi-megabyte frame. Requests (``request.image``, ``set.smoke``,
``control.request``, clock sync's ``time.request`` and ``time.echo``) are events on their own
key, so that access control can tell them from commands.

The evaluation keys are outside what a :class:`ZenohEndpoint` subscribes to: a master's
control loop cannot read the ground truth. Only an :class:`EvalSubscriber`, a separate
object that the judge holds, reads them (and the site's access control lets no master
subscribe to them unless it is named a judge).
"""

from __future__ import annotations

import logging
import re
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import zenoh

from teletwin.clock import Clock
from teletwin.errors import LinkError
from teletwin.link.bulk_sender import BulkSender
from teletwin.link.chunks import Chunker, Reassembler, TransferProgress
from teletwin.link.codec import Decoder, encode
from teletwin.link.delay import Received
from teletwin.link.messages import CameraImage, Command, Event, Message, RgbdFrame, SiteState
from teletwin.link.zenoh_config import Role

__all__ = [
    "QOS",
    "Channel",
    "ChannelQos",
    "EvalSubscriber",
    "SiteKeys",
    "ZenohEndpoint",
]

Channel = Literal["cmd", "req", "state", "event", "image", "rgbd", "eval"]

_LOG = logging.getLogger("teletwin.link")
_SITE_ID = re.compile(r"[A-Za-z0-9_-]{1,64}")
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
    def req(self) -> str:
        """Master → site requests (events: images, smoke, control, clock sync)."""
        return f"{self.prefix}/req"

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

    @property
    def alive_site(self) -> str:
        """The site's liveliness token."""
        return f"{self.prefix}/alive/site"

    def alive_master(self, name: str) -> str:
        """Liveliness token of master ``name`` (its usrpwd user, or any unique name)."""
        return f"{self.prefix}/alive/master/{_chunk('master name', name)}"

    @property
    def alive_masters(self) -> str:
        """Every master's liveliness token (a wildcard, to watch)."""
        return f"{self.prefix}/alive/master/*"

    def incoming(self, role: Role) -> tuple[str, ...]:
        """What an endpoint of ``role`` subscribes to (never the evaluation keys)."""
        if role == "site":
            return (self.cmd, self.req)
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
    # Requests are rare and each matters (a hand-over, a clock-sync sample): wait, don't drop.
    "req": ChannelQos(zenoh.Priority.INTERACTIVE_HIGH, express=True, block=True),
    "state": ChannelQos(zenoh.Priority.INTERACTIVE_HIGH, express=True, block=False),
    # Events are rare, small and each one matters (a button beeped): wait rather than drop.
    "event": ChannelQos(zenoh.Priority.INTERACTIVE_LOW, express=False, block=True),
    # Images and frames go in chunks from a BulkSender thread, which blocks instead of the
    # site's loop (a dropped chunk would lose the frame); a newer frame supersedes one that
    # has not started.
    "image": ChannelQos(zenoh.Priority.DATA_LOW, express=False, block=True),
    "rgbd": ChannelQos(zenoh.Priority.DATA_LOW, express=False, block=True),
    "eval": ChannelQos(zenoh.Priority.DATA, express=False, block=True),
}


class ZenohEndpoint:
    """One side (site or master) of the link, over a Zenoh session.

    Args:
        session: an open Zenoh session (see :func:`open_zenoh_session`).
        keys: the site's keys.
        role: ``"site"`` (sends observations, receives commands) or ``"master"``.
        clock: stamps arrivals (a :class:`~teletwin.clock.WallClock` across processes).
        max_pending: arrivals held between two :meth:`receive` calls; older ones beyond it are
            dropped and counted in :attr:`overflowed`.
        owns_session: :meth:`close` closes the session too.

    Attributes:
        decoder: counts accepted and dropped (malformed) incoming messages by reason.
        overflowed: arrivals dropped because :meth:`receive` was not called often enough.
        reassembler: puts the chunks of images and RGB-D frames back together (its
            ``dropped`` counts incomplete or bad transfers by reason); see :meth:`progress`.
    """

    def __init__(
        self,
        session: zenoh.Session,
        keys: SiteKeys,
        *,
        role: Role,
        clock: Clock,
        max_pending: int = _MAX_PENDING,
        owns_session: bool = False,
    ) -> None:
        if role not in ("site", "master"):
            raise LinkError(f"role {role!r} is not valid; valid: 'site', 'master'")
        self.session = session
        self._owns_session = owns_session
        self.keys = keys
        self.role: Role = role
        self._clock = clock
        self.decoder = Decoder(name=f"zenoh {role}")
        self.overflowed = 0
        self._lock = threading.Lock()
        self._pending: deque[tuple[float, str, bytes]] = deque()
        self._max_pending = max_pending
        self._publishers: dict[str, zenoh.Publisher] = {}
        # Transfer ids start at the session's random Zenoh id: a restarted site does not
        # reuse the ids of its previous life while a master may hold a transfer of it.
        self._bulk: BulkSender[Channel] = BulkSender(
            self.put_chunk,
            Chunker(first_transfer_id=int(str(session.zid()), 16)),
            name=f"zenoh {role} bulk",
        )
        self.reassembler = Reassembler(clock)
        self._reassembly_lock = threading.Lock()
        self._subscribers = [
            session.declare_subscriber(key, self._on_sample_of(key)) for key in keys.incoming(role)
        ]

    def _on_sample_of(self, key: str) -> Callable[[zenoh.Sample], None]:
        """The callback for ``key``: Zenoh's thread only stamps and queues (decoding happens
        in the caller's receive()), with as little Python as it can, for it waits for the
        GIL. A key without wildcards is known without asking the sample."""
        now_s, lock, pending = self._clock.now_s, self._lock, self._pending
        exact = "*" not in key

        def on_sample(sample: zenoh.Sample) -> None:
            item = (now_s(), key if exact else str(sample.key_expr), sample.payload.to_bytes())
            with lock:
                if len(pending) >= self._max_pending:
                    pending.popleft()
                    self.overflowed += 1
                pending.append(item)

        return on_sample

    def send(self, msg: Message | bytes) -> None:
        """Encode (unless already bytes) and publish on the message's key.

        Bytes already encoded go on this side's main key (the command key for a master, the
        state key for a site).

        Raises:
            LinkError: if this role does not send that kind of message (a site sends no
                command, a master nothing but commands), or Zenoh refuses the put.
        """
        key, channel = self.route(msg)
        data = msg if isinstance(msg, bytes) else encode(msg)
        if channel in ("image", "rgbd"):
            self._bulk.submit(key, channel, data)
            return
        try:  # a state or a command, every tick: the put without further calls
            self._publisher(key, channel).put(data)
        except zenoh.ZError as exc:
            raise LinkError(f"zenoh {self.role}: put on {key!r} failed: {exc}") from exc

    def put(self, key: str, channel: Channel, data: bytes) -> None:
        """Publish encoded ``data`` on ``key`` with ``channel``'s QoS (see :meth:`route`).

        On the bulk channels (``image``, ``rgbd``) this returns at once: a
        :class:`~teletwin.link.bulk_sender.BulkSender` thread cuts the message into chunks of
        at most 60 KiB (:mod:`teletwin.link.chunks`) and puts them one by one, waiting for
        Zenoh's queue rather than losing a chunk; a newer message on the same key replaces
        one that has not started. The receiver puts the chunks back together.

        Raises:
            LinkError: if Zenoh refuses the put (on the bulk channels: if the endpoint is
                closed; a failed chunk put is counted in the sender's ``failed``).
        """
        if channel in ("image", "rgbd"):
            self._bulk.submit(key, channel, data)
        else:
            self.put_chunk(key, channel, data)

    def wait_sent(self, timeout_s: float) -> bool:
        """Block until every image and frame handed to :meth:`put` has been put, at most
        ``timeout_s``; True if so."""
        return self._bulk.wait_idle(timeout_s)

    def put_chunk(self, key: str, channel: Channel, data: bytes) -> None:
        """Publish ``data`` as it is: a whole message, or one chunk of a bulk one.

        The emulated link calls this with the chunks it carried through its bulk line.

        Raises:
            LinkError: if Zenoh refuses the put.
        """
        try:
            self._publisher(key, channel).put(data)
        except zenoh.ZError as exc:
            raise LinkError(f"zenoh {self.role}: put on {key!r} failed: {exc}") from exc

    def is_bulk(self, key: str) -> bool:
        """Whether messages on ``key`` arrive in chunks (camera images, RGB-D frames)."""
        return key == self.keys.rgbd or key.startswith(f"{self.keys.prefix}/image/")

    def progress(self) -> tuple[TransferProgress, ...]:
        """Images and frames partly received, oldest first, as of the last :meth:`receive`."""
        with self._reassembly_lock:
            return self.reassembler.progress()

    def receive(self) -> list[Received]:
        """Decoded messages arrived since the last call; malformed ones dropped and counted."""
        out: list[Received] = []
        for arrival_s, key, data in self.receive_raw():
            if self.is_bulk(key):
                with self._reassembly_lock:
                    whole = self.reassembler.add(key, data, arrival_s)
                if whole is None:
                    continue
                data = whole
            msg = self.decoder(data)
            if msg is not None:
                out.append(Received(arrival_s, msg))
        return out

    def receive_raw(self) -> list[tuple[float, str, bytes]]:
        """``(arrival_s, key, bytes)`` arrived since the last call, not decoded.

        For a wrapper that decodes later (the emulated link); decode with :attr:`decoder`
        so that drops are still counted here. On bulk keys (:meth:`is_bulk`) the bytes are
        chunks, to reassemble with a :class:`~teletwin.link.chunks.Reassembler`.
        """
        with self._lock:
            batch = list(self._pending)
            self._pending.clear()  # the same deque: the callbacks hold it
        return batch

    def peers(self) -> int:
        """Number of Zenoh peers this session is connected to now."""
        return len(self.session.info.peers_zid())

    def wait_for_peer(
        self,
        timeout_s: float,
        *,
        what: str = "the site",
        check: str = "the endpoint, that it is running, the password and the certificates",
    ) -> None:
        """Block until at least one peer is connected, at most ``timeout_s`` wall seconds.

        A peer refused at connect (wrong password, certificate of another CA) never appears:
        Zenoh keeps retrying without reporting why, so the message names the likely causes.

        Raises:
            LinkError: ``not connected to <what> within N s: check <check>`` when none came.
        """
        deadline = time.monotonic() + timeout_s
        while self.peers() == 0:
            if time.monotonic() >= deadline:
                raise LinkError(f"not connected to {what} within {timeout_s:g} s: check {check}")
            time.sleep(0.02)

    def close(self) -> None:
        """Undeclare this endpoint's publishers and subscribers; close the session if owned.

        Never raises: a peer that froze (its process stopped, not killed) makes Zenoh's close
        time out after 10 s with an error; that is logged, and the endpoint is closed.
        """
        self._bulk.close(timeout_s=1.0)
        try:
            for sub in self._subscribers:
                sub.undeclare()
            for pub in self._publishers.values():
                pub.undeclare()
            if self._owns_session and not self.session.is_closed():
                self.session.close()
        except zenoh.ZError as exc:
            _LOG.warning("zenoh %s: closing did not complete cleanly: %s", self.role, exc)
        finally:
            self._subscribers = []
            self._publishers = {}

    def __enter__(self) -> ZenohEndpoint:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def route(self, msg: Message | bytes) -> tuple[str, Channel]:
        """The key and channel ``msg`` is published on by this side.

        Raises:
            LinkError: if this role does not send that kind of message.
        """
        k = self.keys
        if isinstance(msg, bytes):
            return (k.cmd, "cmd") if self.role == "master" else (k.state, "state")
        if self.role == "master":
            if isinstance(msg, Command):
                return k.cmd, "cmd"
            if isinstance(msg, Event):
                return k.req, "req"
        elif isinstance(msg, SiteState):
            return k.state, "state"
        elif isinstance(msg, Event):
            return k.event, "event"
        elif isinstance(msg, CameraImage):
            return k.image(msg.camera), "image"
        elif isinstance(msg, RgbdFrame):
            return k.rgbd, "rgbd"
        raise LinkError(f"zenoh {self.role}: a {self.role} does not send {type(msg).__name__}")

    def publish_eval(self, name: str, event: Event) -> None:
        """Site only: publish ground truth ``event`` on the evaluation key ``name``.

        Raises:
            LinkError: on a master's endpoint, a bad name, or if Zenoh refuses the put.
        """
        if self.role != "site":
            raise LinkError("zenoh master: only the site publishes ground truth")
        self.put(self.keys.eval(name), "eval", encode(event))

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


class EvalSubscriber:
    """The judge's view of the site's ground truth (the ``eval/**`` keys), apart from the link.

    A mission runner gives this object to its evaluation record only; the master station and
    the console never hold it, and a :class:`ZenohEndpoint` never subscribes to these keys.

    Args:
        session: the master's open Zenoh session.
        keys: the site's keys.
        max_pending: events held between two :meth:`receive` calls (oldest dropped beyond).
    """

    def __init__(
        self, session: zenoh.Session, keys: SiteKeys, *, max_pending: int = _MAX_PENDING
    ) -> None:
        self.decoder = Decoder(name="zenoh eval")
        self._lock = threading.Lock()
        self._pending: deque[tuple[str, bytes]] = deque(maxlen=max_pending)
        self._prefix = keys.prefix + "/eval/"
        self._sub = session.declare_subscriber(keys.evals, self._on_sample)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        with self._lock:
            self._pending.append((str(sample.key_expr), sample.payload.to_bytes()))

    def receive(self) -> list[tuple[str, Event]]:
        """``(name, event)`` arrived since the last call; anything but an event is dropped."""
        with self._lock:
            batch = list(self._pending)
            self._pending.clear()
        out: list[tuple[str, Event]] = []
        for key, data in batch:
            msg = self.decoder(data)
            if isinstance(msg, Event):
                out.append((key.removeprefix(self._prefix), msg))
        return out

    def close(self) -> None:
        self._sub.undeclare()
