"""The options every two-machine command shares: where, who, and the emulated link.

``--auth``, ``--tls``, ``--site-id`` and ``--emulate-delay/-jitter/-loss/-bandwidth`` mean the
same on ``teletwin site serve``, ``teletwin demo --site`` and ``teletwin console --site``.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from teletwin.cli.argtypes import bounded

if TYPE_CHECKING:  # the link (Zenoh, OpenCV) loads when a command runs, not for --help
    from teletwin.link import LinkConfig

__all__ = ["add_emulation", "add_identity", "emulation", "site_endpoint"]

_seconds = bounded(float, expected="seconds", name="time", low=0.0, high=30.0, unit=" s")
_jitter = bounded(float, expected="seconds", name="jitter", low=0.0, high=5.0, unit=" s")
_loss = bounded(float, expected="a probability", name="loss", low=0.0, high=0.99)
_bandwidth = bounded(
    float, expected="bytes per second", name="bandwidth", low=1000.0, high=1e10, unit=" B/s"
)


def site_endpoint(text: str) -> str:
    """A Zenoh endpoint ``tcp/HOST:PORT`` or ``tls/HOST:PORT`` (checked again by Zenoh)."""
    proto, _, rest = text.partition("/")
    host, _, port = rest.rpartition(":")
    if proto not in ("tcp", "tls") or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not an endpoint; use tcp/HOST:PORT or tls/HOST:PORT, "
            "e.g. tcp/127.0.0.1:7447"
        )
    return text


def add_identity(p: argparse._ActionsContainer, *, side: str) -> None:
    """``--auth FILE``, ``--tls DIR``, ``--site-id NAME``."""
    auth_help = (
        "site.auth: the masters allowed (user:password lines, from `teletwin keys init`; "
        "default: none, any master that reaches the endpoint)"
        if side == "site"
        else "master.auth: this master's user:password line (from `teletwin keys init`; "
        "default: none)"
    )
    p.add_argument("--auth", type=Path, default=None, metavar="FILE", help=auth_help)
    p.add_argument(
        "--tls",
        type=Path,
        default=None,
        metavar="DIR",
        help="a `teletwin keys init` folder: TLS with its CA and certificates (use tls/ "
        "endpoints; default: no TLS)",
    )
    p.add_argument(
        "--site-id",
        default="site",
        metavar="NAME",
        help="the site's id, the prefix of its keys (default: site)",
    )


def add_emulation(p: argparse._ActionsContainer, *, delay_default: str) -> None:
    """``--emulate-delay/-jitter/-loss/-bandwidth``: impairments applied on this side."""
    g = (
        p.add_argument_group(
            "emulated link (applied on this side, to both directions, over the real transport)"
        )
        if isinstance(p, argparse.ArgumentParser)
        else p
    )
    g.add_argument(
        "--emulate-delay",
        type=_seconds,
        default=None,
        metavar="S",
        help=f"one-way delay added each way, s (default: {delay_default})",
    )
    g.add_argument(
        "--emulate-jitter",
        type=_jitter,
        default=0.0,
        metavar="S",
        help="delay jitter σ, s (default 0)",
    )
    g.add_argument(
        "--emulate-loss",
        type=_loss,
        default=0.0,
        metavar="P",
        help="loss probability each way (default 0)",
    )
    g.add_argument(
        "--emulate-bandwidth",
        type=_bandwidth,
        default=None,
        metavar="BYTES_PER_S",
        help="link rate each way (default: unlimited; 125000 is 1 Mbit/s)",
    )


def emulation(args: argparse.Namespace, *, delay_s: float | None) -> LinkConfig | None:
    """The emulated link the options ask for (``delay_s`` when no ``--emulate-delay``), or
    None when nothing is emulated."""
    from teletwin.link import LinkConfig

    delay = args.emulate_delay if args.emulate_delay is not None else (delay_s or 0.0)
    if (
        delay == 0.0
        and args.emulate_jitter == 0.0
        and args.emulate_loss == 0.0
        and args.emulate_bandwidth is None
    ):
        return None
    return LinkConfig(
        delay_s=delay,
        jitter_s=args.emulate_jitter,
        loss_prob=args.emulate_loss,
        allow_reorder=False,
        bandwidth_bytes_per_s=args.emulate_bandwidth,
    )
