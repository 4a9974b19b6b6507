"""One side of a latency flow: the site sends states at 1 kHz, the master commands at 100 Hz.

``python -m bench.link.flow --impl raw|ours|emulated --role site|master --endpoint EP …``

Both flows run at once, as in a session. Each process stamps what it sends (just before
``send``/``put``, after the message is built) and what it receives, on
:class:`~bench.link.common.MonotonicClock` — the one clock both processes read — and writes
``--out`` (``.npz``); the parent pairs the stamps by sequence number.

* ``raw``: Zenoh pub/sub with the zenoh Python API, teletwin's Zenoh configuration and QoS,
  payloads of the encoded messages' sizes (the seq in the first 8 bytes). Ready = the
  subscriber callback's stamp, after ``payload.to_bytes()``.
* ``ours``: :class:`~teletwin.link.ZenohEndpoint` opened with ``listen_site`` /
  ``connect_master``; the real SiteState and Command, re-stamped per message. Ready = the
  endpoint's arrival stamp (its subscriber callback) + the time ``decoder`` took on that
  message (what ``receive()`` does), so a loop's poll period is not counted.
* ``emulated``: the site wraps its endpoint in :class:`~teletwin.link.EmulatedEndpoint` with
  ``--delay-s`` in both directions (one side emulates the link); the master is ``ours``.
  The site's ready = the stamp after its ``receive()`` returned the command (the line only
  releases when polled: the site's 1 kHz loop is part of the number).

Every wait is bounded; the process ends by itself after warm-up + measure + tail seconds.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from bench.link.common import MonotonicClock, load_templates
from teletwin.link import EmulatedEndpoint, LinkConfig, encode
from teletwin.link.zenoh_config import build_zenoh_config, open_zenoh_session
from teletwin.link.zenoh_link import QOS
from teletwin.link.zenoh_session import connect_master, listen_site

STATE_PERIOD_S = 0.001
COMMAND_PERIOD_S = 0.01
TICK_S = 0.001
PEER_TIMEOUT_S = 20.0
SETTLE_S = 0.5  # subscriptions are declared asynchronously


class Recorder:
    def __init__(self) -> None:
        self.sent_seq: list[int] = []
        self.sent_s: list[float] = []
        self.send_call_s: list[float] = []
        self.got_seq: list[int] = []
        self.got_ready_s: list[float] = []
        self.got_arrival_s: list[float] = []


class RawSide:
    """Zenoh alone: bytes of the encoded message's size."""

    def __init__(self, args: argparse.Namespace, size: int) -> None:
        ep = [args.endpoint]
        site = args.role == "site"
        cfg = build_zenoh_config(listen=ep) if site else build_zenoh_config(connect=ep)
        self.session = open_zenoh_session(cfg)
        out, into = ("state", "cmd") if args.role == "site" else ("cmd", "state")
        q = QOS[out]
        self.pub = self.session.declare_publisher(
            f"bench/{args.site_id}/{out}",
            priority=q.priority,
            express=q.express,
            congestion_control=zenoh.CongestionControl.DROP,
            reliability=zenoh.Reliability.RELIABLE,
        )
        self._lock = threading.Lock()
        self._got: list[tuple[int, float]] = []
        self.sub = self.session.declare_subscriber(f"bench/{args.site_id}/{into}", self._on)
        self.pad = bytes(size - 8)

    def _on(self, sample: zenoh.Sample) -> None:
        data = sample.payload.to_bytes()
        t = time.monotonic()
        with self._lock:
            self._got.append((int.from_bytes(data[:8], "little"), t))

    def wait_peer(self) -> None:
        deadline = time.monotonic() + PEER_TIMEOUT_S
        while not self.session.info.peers_zid():
            if time.monotonic() > deadline:
                raise SystemExit("raw: no peer")
            time.sleep(0.01)

    def build(self, seq: int, now_s: float) -> bytes:
        return seq.to_bytes(8, "little") + self.pad

    def send(self, payload: Any) -> None:
        self.pub.put(payload)

    def poll(self, rec: Recorder) -> None:
        with self._lock:
            got, self._got = self._got, []
        for seq, t in got:
            rec.got_seq.append(seq)
            rec.got_ready_s.append(t)
            rec.got_arrival_s.append(t)

    def stats(self) -> dict[str, Any]:
        return {}

    def close(self) -> None:
        self.sub.undeclare()
        self.pub.undeclare()
        self.session.close()


class OurSide:
    """:class:`ZenohEndpoint` (and on the site, with ``emulated``, an EmulatedEndpoint)."""

    def __init__(self, args: argparse.Namespace, clock: MonotonicClock) -> None:
        state, command = load_templates(Path(args.templates))
        self.template = state if args.role == "site" else command
        if args.role == "site":
            self.ep = listen_site([args.endpoint], site_id=args.site_id, clock=clock)
        else:
            self.ep = connect_master(
                args.endpoint, site_id=args.site_id, clock=clock, timeout_s=PEER_TIMEOUT_S
            )
        self.emulated: EmulatedEndpoint | None = None
        if args.impl == "emulated" and args.role == "site":
            line = LinkConfig(delay_s=args.delay_s, allow_reorder=False)
            self.emulated = EmulatedEndpoint(
                self.ep, clock, np.random.default_rng(0), outgoing=line, incoming=line
            )
        self.lifetime_s = args.delay_s + 2.0  # as MasterStation: τ + 2 s

    def wait_peer(self) -> None:
        self.ep.wait_for_peer(PEER_TIMEOUT_S, what="the other side")

    def build(self, seq: int, now_s: float) -> Any:
        if self.ep.role == "site":
            return dataclasses.replace(self.template, seq=seq, t_s=now_s)
        return dataclasses.replace(
            self.template, seq=seq, t_s=now_s, expires_s=now_s + self.lifetime_s
        )

    def send(self, msg: Any) -> None:
        (self.emulated or self.ep).send(msg)

    def poll(self, rec: Recorder) -> None:
        if self.emulated is not None:
            got = self.emulated.receive()
            t = time.monotonic()
            for r in got:
                rec.got_seq.append(r.message.seq)
                rec.got_ready_s.append(t)
                rec.got_arrival_s.append(r.arrival_s)
            return
        for arrival_s, _key, data in self.ep.receive_raw():
            t0 = time.perf_counter()
            msg = self.ep.decoder(data)
            decode_s = time.perf_counter() - t0
            if msg is None:
                continue
            rec.got_seq.append(msg.seq)  # type: ignore[union-attr]
            rec.got_ready_s.append(arrival_s + decode_s)
            rec.got_arrival_s.append(arrival_s)

    def stats(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "overflowed": self.ep.overflowed,
            "decoder_dropped": dict(self.ep.decoder.dropped),
        }
        if self.emulated is not None:
            out["lines"] = {k: dataclasses.asdict(v) for k, v in self.emulated.stats().items()}
        return out

    def close(self) -> None:
        self.ep.close()


def run(args: argparse.Namespace) -> None:
    clock = MonotonicClock()
    if args.impl == "raw":
        state, command = load_templates(Path(args.templates))
        size = len(encode(state if args.role == "site" else command))
        side: RawSide | OurSide = RawSide(args, size)
    else:
        side = OurSide(args, clock)
    rec = Recorder()
    period = STATE_PERIOD_S if args.role == "site" else COMMAND_PERIOD_S
    late_ticks = 0
    try:
        side.wait_peer()
        print("connected", flush=True)
        time.sleep(SETTLE_S)
        cpu_start = os.times()
        t0 = time.monotonic()
        end_send = t0 + args.warmup_s + args.measure_s
        end = end_send + args.tail_s
        next_send = next_tick = t0
        while (now := time.monotonic()) < end:
            if now < end_send and now >= next_send:
                msg = side.build(len(rec.sent_seq), now)
                t_before = time.monotonic()
                side.send(msg)
                rec.send_call_s.append(time.monotonic() - t_before)
                rec.sent_seq.append(len(rec.sent_seq))
                rec.sent_s.append(t_before)
                next_send += period
                if next_send < now - 0.05:  # starved for 50 ms: resume, do not burst
                    next_send = now + period
            if now >= next_tick:
                side.poll(rec)
                next_tick += TICK_S
                if next_tick < now - 0.005:
                    late_ticks += 1
                    next_tick = now + TICK_S
            time.sleep(max(0.0, min(next_tick, next_send) - time.monotonic()))
        side.poll(rec)
        t_end = time.monotonic()
        cpu_end = os.times()
        stats = side.stats()
    finally:
        side.close()
    # This process's CPU time (every thread: Zenoh's too) over the run, per wall second.
    cpu_s = (cpu_end.user + cpu_end.system) - (cpu_start.user + cpu_start.system)
    stats["cpu_per_wall_s"] = round(cpu_s / (t_end - t0), 4)
    np.savez(
        args.out,
        sent_seq=np.asarray(rec.sent_seq, dtype=np.int64),
        sent_s=np.asarray(rec.sent_s),
        send_call_s=np.asarray(rec.send_call_s),
        got_seq=np.asarray(rec.got_seq, dtype=np.int64),
        got_ready_s=np.asarray(rec.got_ready_s),
        got_arrival_s=np.asarray(rec.got_arrival_s),
        measure_from_s=np.float64(t0 + args.warmup_s),
        late_ticks=np.int64(late_ticks),
        stats=np.asarray(repr(stats)),
    )


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.link.flow")
    p.add_argument("--impl", choices=["raw", "ours", "emulated"], required=True)
    p.add_argument("--role", choices=["site", "master"], required=True)
    p.add_argument("--endpoint", required=True)
    p.add_argument("--site-id", default="bench")
    p.add_argument("--templates", required=True)
    p.add_argument("--delay-s", type=float, default=0.0)
    p.add_argument("--warmup-s", type=float, default=2.0)
    p.add_argument("--measure-s", type=float, default=55.0)
    p.add_argument("--tail-s", type=float, default=1.5)
    p.add_argument("--out", required=True)
    run(p.parse_args(argv))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
